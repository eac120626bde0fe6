"""Every script in scripts/ runs: its --help prints its usage and exits 0 without doing its work, and the
cheapest real mode of each script that has one of a few seconds runs to its end."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from subprocess_env import python_env

REPO = Path(__file__).resolve().parents[1]
SCRIPTS = sorted(p for p in (REPO / "scripts").iterdir() if p.suffix in (".py", ".sh"))


def _run(script: Path, *args: str, cwd: Path = REPO, env: dict | None = None, stdin: str | None = None,
         timeout: float = 300) -> subprocess.CompletedProcess:
    command = ["bash", str(script)] if script.suffix == ".sh" else [sys.executable, str(script)]
    return subprocess.run([*command, *args], cwd=cwd, env=env or {**python_env(), "PYTHON": sys.executable},
                          input=stdin, capture_output=True, text=True, timeout=timeout)


def _digest(folder: Path) -> str:
    return hashlib.sha256(b"".join(p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file())).hexdigest()


def test_every_script_is_covered():
    assert {p.name for p in SCRIPTS} == {
        "bench_collision.py", "bench_panda_gym.py", "bench_panda_gym_worker.py", "bench_reference.py",
        "bench_training.py", "certify.py", "contact_pairs.py", "go_no_go.py", "guidance_probe.py", "make_golden.py", "random_policy_episodes.py",
        "reference_suite.sh", "reproduce_study_runs.py", "residual_go_no_go.py", "residual_levers.py",
        "stall_gate_probe.py", "study_report.py", "suite_table.py", "tune_inner_loop.py"}, "a new script needs its --help and real-mode checks here"


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_help_prints_the_usage_and_does_nothing_else(script):
    golden, results = _digest(REPO / "tests" / "golden"), _digest(REPO / "results")
    result = _run(script, "--help", timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "usage" in result.stdout.lower() or script.stem in result.stdout, result.stdout[:500]
    assert _digest(REPO / "tests" / "golden") == golden and _digest(REPO / "results") == results


def test_reference_suite_refuses_a_count_that_is_no_number():
    result = _run(REPO / "scripts" / "reference_suite.sh", "many")
    assert result.returncode == 2 and "episodes and workers must be integers >= 1, got 'many'" in result.stderr


@pytest.mark.parametrize("args", [
    ("bench", "--observations", "5", "--calls", "20", "--repeats", "1", "--top", "3"),
    ("sweep", "--episodes", "1", "--robots", "kuka_iiwa", "--scenarios", "empty"),
], ids=["bench", "sweep"])
def test_bench_reference_runs(args):
    result = _run(REPO / "scripts" / "bench_reference.py", *args)
    assert result.returncode == 0, result.stderr[-3000:]
    assert ("us of CPU per call" if args[0] == "bench" else "success 1/1") in result.stdout, result.stdout[-2000:]


def test_bench_training_runs():
    result = _run(REPO / "scripts" / "bench_training.py", "--processes", "1", "--warmup", "20", "--steps", "20",
                  "--train-args=--batch-size 16 --net-arch 16 16")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "steps/s" in result.stdout, result.stdout[-2000:]


def test_random_policy_episodes_runs():
    result = _run(REPO / "scripts" / "random_policy_episodes.py", "--episodes", "1", "--steps", "5", "--robots",
                  "kuka_iiwa")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "kuka_iiwa" in result.stdout, result.stdout[-2000:]


def test_stall_gate_probe_runs():
    result = _run(REPO / "scripts" / "stall_gate_probe.py", "--scenarios", "empty", "--episodes", "1", "--windows", "5",
                  "--min-progress", "0.01")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "empty: reference 1/1 successes, 0 collisions" in result.stdout, result.stdout[-2000:]


def test_residual_levers_summary_tabulates_the_committed_screening():
    result = _run(REPO / "scripts" / "residual_levers.py", "summary")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "l2_slow" in result.stdout and "cluttered" in result.stdout, result.stdout[-2000:]


def test_contact_pairs_runs_and_refuses_an_id_without_contact_checks():
    result = _run(REPO / "scripts" / "contact_pairs.py", "--scenario", "empty", "--episodes", "1")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "kuka_iiwa empty, seeds 100000-100000: success 1" in result.stdout, result.stdout[-2000:]
    result = _run(REPO / "scripts" / "contact_pairs.py", "--env-id", "NavGym/RedundantArmNav-v1", "--episodes", "1")
    assert result.returncode != 0 and "checks neither floor nor self contact" in result.stderr, result.stderr[-2000:]


def test_study_report_reports_the_committed_study_and_refuses_a_folder_without_one(tmp_path):
    study = tmp_path / "comparison"
    shutil.copytree(REPO / "results" / "comparison", study)
    for name in ("summary.json", "table.md"):
        (study / name).unlink(missing_ok=True)
    result = _run(REPO / "scripts" / "study_report.py", "--out", str(study))
    assert result.returncode == 0, result.stderr[-3000:]
    assert "| sparse | reference |" in result.stdout and "oracle_row:" in result.stdout, result.stdout[-2000:]
    assert (study / "summary.json").is_file() and (study / "table.md").is_file()
    # every residual record carries its stability check, and the table shows it (sparse default seed 2: 56 % at 3e4)
    records = json.loads((study / "summary.json").read_text())["records"]
    assert all(r["stability"] for r in records if r["method"].startswith("residual_"))
    assert "| sparse | residual_sac | 0 1 2 | 72 | 70 at 40000, 66 at 40000, 56 at 30000 | 16 pp | fails |" in (
        study / "table.md").read_text()
    result = _run(REPO / "scripts" / "study_report.py", "--out", str(tmp_path / "empty"))
    assert result.returncode != 0 and "holds no study log" in result.stderr, result.stderr[-2000:]
    # a folder stopped before its first report: the study is the one its recorded command names, not the default
    for name in ("summary.json", "table.md"):
        (study / name).unlink()
    log = study / "log.jsonl"
    log.write_text(log.read_text() + json.dumps({"event": "start", "command": [
        "nav-gym", "compare", "--settings", "cluttered", "--methods", "reference", "oracle", "residual_sac",
        "--no-video", "--cpus", "1"]}) + "\n")
    result = _run(REPO / "scripts" / "study_report.py", "--out", str(study), "--quiet")
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads((study / "summary.json").read_text())
    assert summary["study"]["settings"] == ["cluttered"] and summary["missing_tasks"] == []
    assert summary["videos"] == {} and summary["missing_videos"] == []  # --no-video: the folder's videos are not its
    assert {(r["setting"], r["method"]) for r in summary["records"]} == {
        ("cluttered", "reference"), ("cluttered", "oracle"), ("cluttered", "residual_sac")}


def test_tune_inner_loop_runs():
    result = _run(REPO / "scripts" / "tune_inner_loop.py", "--robots", "panda", "--seeds", "1", "--tasks", "hold",
                  "--margin-samples", "10", "--physics-frequency", "500", "--armature", "0.1")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "hold" in result.stdout, result.stdout[-2000:]


def test_bench_collision_runs():
    result = _run(REPO / "scripts" / "bench_collision.py", "--robots", "kuka_iiwa", "--rounds", "1", "--steps", "5")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "env.step v1" in result.stdout and "solid_contacts" in result.stdout, result.stdout[-2000:]


def test_certify_certifies_resumes_and_tabulates(tmp_path):
    pytest.importorskip("ompl", reason='the oracle plans with OMPL: pip install ".[oracle]"')
    args = ("--scenarios", "empty", "--episodes", "1", "--root", str(tmp_path))
    result = _run(REPO / "scripts" / "certify.py", *args)
    assert result.returncode == 0, result.stderr[-3000:]
    path = tmp_path / "results" / "certified" / "RedundantArmNav-v2" / "kuka_iiwa" / "empty.json"
    first = path.read_text()
    assert '"solvable": true' in first and '"complete": true' in first
    assert _run(REPO / "scripts" / "certify.py", *args).returncode == 0 and path.read_text() == first  # resumed
    refused = _run(REPO / "scripts" / "certify.py", *args, "--oracle", "seed=3")
    assert refused.returncode != 0 and "other settings" in refused.stderr
    table = _run(REPO / "scripts" / "certify.py", "--table", "--root", str(tmp_path))
    assert table.returncode == 0 and "| kuka_iiwa | empty | 1/1 |" in table.stdout, table.stdout
    again = _run(REPO / "scripts" / "certify.py", "--scenarios", "empty", "--verify", "1", "--root", str(tmp_path))
    assert again.returncode == 0 and "1/1 plans identical" in again.stdout, again.stdout[-2000:]


def test_bench_panda_gym_worker_steps_nav_gym():
    job = '{"kind": "nav_gym", "env_id": "NavGym/RedundantArmNav-v1", "env": {"scenario": "empty"}}\n5\nquit\n'
    result = _run(REPO / "scripts" / "bench_panda_gym_worker.py", stdin=job)
    assert result.returncode == 0, result.stderr[-3000:]
    (line,) = [line for line in result.stdout.splitlines() if line.startswith("RESULT")]
    wall, cpu = map(float, line.split()[1:])
    assert wall > 0 and cpu > 0


def test_suite_table_collects_a_suite(tmp_path):
    suite = tmp_path / "v1"
    shutil.copytree(REPO / "results" / "reference_suite" / "v1", suite)
    (suite / "table.md").unlink(missing_ok=True)
    result = _run(REPO / "scripts" / "suite_table.py", str(suite))
    assert result.returncode == 0, result.stderr[-3000:]
    assert (suite / "table.md").read_text().strip() and "reference" in result.stdout


def test_reference_suite_runs_one_episode_per_robot(tmp_path):
    """In a scratch folder, with `nav-gym` on PATH the way an install puts it (the checkout's entry point)."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    shim = bin_dir / "nav-gym"
    shim.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m agents.cli "$@"\n')
    shim.chmod(0o755)
    env = {**python_env(), "PYTHON": sys.executable, "PATH": f"{bin_dir}{os.pathsep}{os.environ['PATH']}",
           "SCENARIOS": "empty"}
    result = _run(REPO / "scripts" / "reference_suite.sh", "1", "1", "no_obstacles", cwd=tmp_path, env=env)
    assert result.returncode == 0, result.stderr[-3000:]
    runs = sorted((tmp_path / "results" / "reference_suite").glob("*/*/no_obstacles/run.json"))
    assert len(runs) == 2 and all((run.parent / "episodes.csv").is_file() for run in runs)


def _guidance_probe():
    import importlib.util
    spec = importlib.util.spec_from_file_location("guidance_probe", REPO / "scripts" / "guidance_probe.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclass looks its module up there
    spec.loader.exec_module(module)
    return module


def test_the_guidance_resamples_the_oracle_path_by_arc_length():
    import numpy as np
    from nav_gym.kinematics.model import KinematicModel
    from nav_gym.robots import ROBOTS
    model = KinematicModel(ROBOTS["kuka_iiwa"], n_sensors=8)
    path = np.array([np.zeros(7), np.r_[0.8, 0.4, 0.0, -0.6, 0.0, 0.5, 0.0], np.r_[1.2, 0.2, 0.3, -1.0, 0.2, 0.3, 0.0]])
    from baselines.oracle.guidance import end_effector_path
    stations = end_effector_path(model, path, 0.05)
    steps = np.linalg.norm(np.diff(stations, axis=0), axis=1)
    assert np.all(steps <= 0.05 + 1e-9) and np.all(steps[:-1] > 0.04)  # chords of 5 cm arcs on a smooth curve
    assert np.allclose(stations[-1], model.end_effector(path[-1]))  # ends where the path ends
    assert np.linalg.norm(stations[0] - model.end_effector(path[0])) == pytest.approx(0.05, abs=0.005)


def test_guidance_probe_bounds_a_subgoal_to_the_setpoint_familys_reach():
    import numpy as np
    bounded = _guidance_probe().bounded_subgoal
    goal = np.array([0.5, 0.0, 0.5])
    far = goal + np.array([1.0, 0.0, 0.0])  # d = 1 m >= r: the reach is delta_max
    inside = goal + np.array([0.0, 0.1, 0.0])
    assert np.allclose(bounded(inside, far, goal, 0.3, 0.2), inside)
    out = bounded(goal + np.array([0.0, 0.0, 0.5]), far, goal, 0.3, 0.2)
    assert np.allclose(out, goal + np.array([0.0, 0.0, 0.2]))  # projected onto the ball, same direction
    near = goal + np.array([0.15, 0.0, 0.0])  # d = r / 2: the reach halves, g(d) = d / r
    assert np.allclose(bounded(goal + np.array([0.0, 0.3, 0.0]), near, goal, 0.3, 0.2), goal + np.array([0.0, 0.1, 0.0]))


def test_guidance_probe_runs_and_records(tmp_path):
    pytest.importorskip("ompl", reason='the oracle plans with OMPL: pip install ".[oracle]"')
    out = tmp_path / "guidance.jsonl"
    result = _run(REPO / "scripts" / "guidance_probe.py", "--scenario", "empty", "--episodes", "1", "--bounded",
                  "--out", str(out))
    assert result.returncode == 0, result.stderr[-3000:]
    (record,) = [json.loads(line) for line in out.read_text().splitlines()]
    assert record["env_id"] == "NavGym/RedundantArmNav-v2" and record["bounded"] and record["seeds"] == [50000, 50000]
    assert record["planned"] == 1 and record["success"] == 1 and record["rows"][0]["seed"] == 50000
    assert record["command"][:2] == ["python", "scripts/guidance_probe.py"] and len(record["git_commit"]) >= 40
    result = _run(REPO / "scripts" / "guidance_probe.py", "--scenario", "empty", "--episodes", "1", "--no-guide")
    assert result.returncode == 0 and '"guide": false' in result.stdout and '"success": 1' in result.stdout, result.stdout
    refused = _run(REPO / "scripts" / "guidance_probe.py", "--bounded", "--setpoint-radius", "0.2", "--setpoint-max-offset", "0.3")
    assert refused.returncode != 0 and "max_offset must be < radius" in refused.stderr, refused.stderr[-2000:]
    refused = _run(REPO / "scripts" / "guidance_probe.py", "--spacing", "0")
    assert refused.returncode != 0 and "--spacing (m)" in refused.stderr, refused.stderr[-2000:]
