"""The study's report on a small synthetic study folder: paired figures against the reference, the oracle's
solvable share, the shipped and the final model, the one-commit rule; and the dry run of the default study."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from agents.study.config import StudyConfig, plan
from agents.study.report import bar_checks
from agents.study.tasks import FINAL
from nav_gym.evaluation.certificates import Certificate
from nav_gym.evaluation.runner import DEFAULT_SEED

REPO = Path(__file__).resolve().parents[1]
COLUMNS = ("policy", "scenario", "robot", "episode", "seed", "success", "collision", "boundary_violation",
           "joint_limit_violation", "sim_unstable", "time_to_goal", "path_length", "min_clearance", "control_effort",
           "rms_tracking_error", "steps", "return", "final_distance", "outcome")
CONFIG = StudyConfig(settings=("sparse", "cluttered"), methods=("reference", "oracle", "residual_sac"), seeds=(0, 1),
                     eval_episodes=10, video=False)
# Held-out successes per episode (10 episodes) on cluttered, by task; the hand count below pairs them by episode.
CLUTTERED = {"reference": "1100000000", "oracle": "1111111100",
             "residual_sac/seed0": "1011100000",  # gains: episodes 2, 3, 4; loss: episode 1
             "residual_sac/seed1": "1111000000"}  # gains: episodes 2, 3
SPARSE = {"reference": "1111111110", "oracle": "1111111111", "residual_sac/seed0": "1111111100",
          "residual_sac/seed1": "1111111110"}
FINAL_SEED0 = "0000000000"  # the final model of cluttered seed 0 lost everything; the shipped one is above
SOLVABLE = [True] * 8 + [False] * 2  # the certified cluttered suite: episodes 8 and 9 are not solvable


def _episodes(path: Path, label: str, scenario: str, pattern: str, collisions: str = "") -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(COLUMNS)
        for i, flag in enumerate(pattern):
            success, collision = flag == "1", i < len(collisions) and collisions[i] == "1"
            writer.writerow([label, scenario, "kuka_iiwa", i, DEFAULT_SEED + i, success, collision, False, False,
                             False, 4.0 if success else "", 0.7, 0.1, 100.0, 0.001, 100 if success else 250, 1.0,
                             0.005 if success else 0.3, "success" if success else ("collision" if collision else
                                                                                   "timeout")])


def _study(out: Path, commits: dict[str, str] | None = None) -> None:
    """Writes every task of CONFIG into `out` as a finished task, at commit "a" * 40 unless `commits` says otherwise."""
    for task in plan(CONFIG):
        key = task.method if task.seed is None else f"{task.method}/seed{task.seed}"
        pattern = (CLUTTERED if task.setting == "cluttered" else SPARSE)[key]
        folder = out / task.directory
        _episodes(folder / "episodes.csv", task.directory, task.setting, pattern,
                  collisions="0000000001" if key == "residual_sac/seed1" and task.setting == "cluttered" else "")
        if task.label == "cluttered/residual_sac/seed0":
            _episodes(folder / FINAL / "episodes.csv", f"{task.directory}/model.zip", task.setting, FINAL_SEED0)
        result = {"label": task.label, "spec": task.spec, "wall": 1.0, "episodes": 10,
                  "git_commit": (commits or {}).get(task.label, "a" * 40)}
        (folder / "result.json").write_text(json.dumps(result))


@pytest.fixture
def certified(monkeypatch):
    """The cluttered suite certified with SOLVABLE, sparse not certified."""
    import agents.study.report as report

    data = {"episodes": [{"seed": DEFAULT_SEED + i, "solvable": s} for i, s in enumerate(SOLVABLE)]}
    certificate = Certificate(Path("cluttered.json"), "cluttered.json", data)
    monkeypatch.setattr(report, "find_certificate",
                        lambda env_id, robot, scenario, env_kwargs: certificate if scenario == "cluttered" else None)


def _report(out: Path) -> dict:
    from agents.study.report import write_report

    return write_report(out, CONFIG, ["nav-gym", "compare", "--out", "study"], [])


def test_the_report_pairs_each_method_with_the_reference_episode_by_episode(tmp_path, certified):
    _study(tmp_path)
    summary = _report(tmp_path)
    records = {(r["setting"], r["method"]): r for r in summary["records"]}
    residual = records[("cluttered", "residual_sac")]
    # By hand: gains 3 + 2 = 5, losses 1, over 2 x 10 pairs. Exact McNemar: two-sided 2 (1 + 6) / 2^6,
    # one-sided P(X >= 5 | n = 6) = (6 + 1) / 2^6.
    assert residual["vs_reference"] == {"against": "reference", "pairs": 20, "gains": 5, "losses": 1,
                                        "mcnemar_p_two_sided": pytest.approx(14 / 64),
                                        "mcnemar_p_greater": pytest.approx(7 / 64)}
    assert residual["success_rate"] == pytest.approx(8 / 20) and residual["collision_rate"] == pytest.approx(1 / 20)
    assert residual["success_ci95"][0] < 0.4 < residual["success_ci95"][1]
    # The final model beside the shipped one, on the same episodes: seed 0's final model succeeds nowhere.
    assert residual["model"].startswith("shipped")
    assert residual["final"]["success_rate"] == pytest.approx(4 / 20)
    assert (residual["final"]["vs_reference"]["gains"], residual["final"]["vs_reference"]["losses"]) == (2, 2)
    assert "vs_reference" not in records[("cluttered", "reference")]
    assert records[("sparse", "residual_sac")]["vs_reference"]["losses"] == 1  # seed 0, episode 8
    table = (tmp_path / "table.md").read_text()
    assert "| cluttered | residual_sac (shipped) | 40.0 [" in table and "| +5 / -1 (p = 0.22) |" in table
    assert "| cluttered | residual_sac (final) | 20.0 [" in table


def test_the_report_names_the_ceiling_the_oracle_row_and_the_solvable_share(tmp_path, certified):
    _study(tmp_path)
    summary = _report(tmp_path)
    records = {(r["setting"], r["method"]): r for r in summary["records"]}
    oracle = records[("cluttered", "oracle")]
    assert oracle["privileged"] is True and oracle["label"] == "oracle (privileged)"
    assert oracle["kind"] == "privileged (evaluation only)"
    assert oracle["solvable"]["certified"] == 10 and oracle["solvable"]["rate"] == pytest.approx(0.8)
    assert oracle["success_of_solvable_rate"] == pytest.approx(1.0)
    # The residual's successes (4 + 4) all lie on solvable episodes: 8 of the 2 x 8 solvable ones.
    assert records[("cluttered", "residual_sac")]["success_of_solvable_rate"] == pytest.approx(0.5)
    assert records[("cluttered", "reference")]["success_of_solvable_rate"] == pytest.approx(2 / 8)
    assert records[("sparse", "reference")]["solvable"] is None  # no certificate covers sparse here
    table = (tmp_path / "table.md").read_text()
    assert "| cluttered | oracle (privileged) | 80.0 [" in table
    assert "| sparse | reference | 90.0 [" in table and "| not certified |" in table
    assert summary["bar"]["checks"]["oracle_row"]["passed"] is True
    stalls = records[("cluttered", "residual_sac")]["reference_stalls"]
    timeouts = records[("cluttered", "reference")]["outcomes"].get("timeout", 0)
    seeds = len(records[("cluttered", "residual_sac")]["seeds"])
    assert stalls["stalls"] == timeouts and stalls["pairs"] == timeouts * seeds
    assert stalls["escaped"] + stalls["collided"] + stalls["stalled"] + stalls["other"] == stalls["pairs"]
    assert timeouts > 0  # the fake study's reference stalls, so the table row below exists
    assert f"| cluttered | residual_sac (shipped) | {timeouts} | {timeouts * seeds} | {stalls['escaped']} |" in table


def test_tasks_at_two_commits_fail_the_one_commit_check_and_the_dry_run_names_their_reruns(tmp_path, certified,
                                                                                           monkeypatch, capsys):
    import agents.study.run as run

    _study(tmp_path, commits={"sparse/residual_sac/seed1": "b" * 40})
    summary = _report(tmp_path)
    check = summary["bar"]["checks"]["one_commit"]
    assert check["passed"] is False and "one_commit" in summary["bar"]["failed_checks"]
    assert summary["commits"] == ["a" * 40, "b" * 40]
    assert "7 task(s) at aaaaaaaaaaaa" in check["detail"] and "1 task(s) at bbbbbbbbbbbb" in check["detail"]
    assert "--rerun-other-commits" in check["detail"] and "resumes" not in check["detail"]
    assert "one_commit (" in (tmp_path / "table.md").read_text()

    monkeypatch.setattr(run, "source_commit", lambda: "a" * 40)  # the code that runs now is at a
    assert run.run_study(CONFIG, tmp_path, command=["nav-gym", "compare"], dry_run=True) == 0
    printed = capsys.readouterr().out
    assert "8 done (skipped), 0 to run, 1 done at another commit" in printed
    assert "rerun sparse/residual_sac/seed1: ran at bbbbbbbbbbbb" in printed
    assert "done  sparse/residual_sac/seed0" in printed

    _study(tmp_path)  # every task at one commit
    assert _report(tmp_path)["bar"]["checks"]["one_commit"] == {
        "passed": True, "commits": ["a" * 40], "detail": "every task ran at aaaaaaaaaaaa"}
    unfinished = bar_checks(tmp_path, CONFIG, {}, missing=["sparse/pure_sac/seed0"])["one_commit"]
    assert unfinished["passed"] is False and "1 task(s) not finished" in unfinished["detail"]
    assert "--rerun-other-commits" not in unfinished["detail"] and "resumes the study" in unfinished["detail"]
    dirty = {t.label: "a" * 40 + "-dirty" for t in plan(CONFIG)}
    _study(tmp_path, commits=dirty)
    assert _report(tmp_path)["bar"]["checks"]["one_commit"]["passed"] is False  # uncommitted code is no commit


def test_a_train_task_evaluates_the_shipped_and_the_final_model(tmp_path, monkeypatch):
    """execute's train task with a selection: the run directory (the chosen model) on the held-out episodes, and
    model.zip (the final model) beside it; the chosen model's file is kept with the run."""
    from agents.study import adapter
    from agents.study.tasks import execute

    played = []

    def train(settings, log):
        run = Path(settings.out_dir)
        (run / "eval" / "models").mkdir(parents=True)
        (run / "model.zip").write_bytes(b"final")
        (run / "eval" / "models" / "model_20_steps.zip").write_bytes(b"chosen")
        (run / "config.json").write_text(json.dumps({"args": {}}))
        (run / "eval" / "curve.csv").write_text("timesteps,episodes,success_rate,collision_rate,boundary_rate,"
                                                "mean_return,mean_final_distance\n0,1,0.0,0.0,0.0,0.0,0.3\n")
        (run / "selection.json").write_text(json.dumps(
            {"chosen": {"model": "eval/models/model_20_steps.zip", "steps": 20, "reason": "beats the reference"}}))
        log.write_text("trained\n")

    def held_out(policy, model, scenario, robot, episodes, seed, env_kwargs, out_dir):
        played.append((policy, Path(model).name))
        _episodes(out_dir / "episodes.csv", policy, scenario, "10" if len(played) == 1 else "00")
        return [{"success": len(played) == 1 and i == 0, "collision": False, "steps": 10} for i in range(2)]

    monkeypatch.setattr(adapter, "train", train)
    monkeypatch.setattr(adapter, "held_out_episodes", held_out)
    task = next(t for t in plan(StudyConfig(settings=("sparse",), methods=("residual_sac",), seeds=(0,),
                                            eval_episodes=2, video=False)))
    files = execute(task.label, task.directory, task.spec)
    assert played == [(task.directory, "run"), (f"{task.directory}/model.zip", "model.zip")]
    assert {"episodes.csv", f"{FINAL}/episodes.csv", "selection.json", "model.zip",
            "eval/models/model_20_steps.zip"} <= set(files)
    result = json.loads(files["result.json"])
    assert result["successes"] == 1 and result["final"]["successes"] == 0
    assert result["chosen"] == {"model": "eval/models/model_20_steps.zip", "steps": 20, "reason": "beats the reference"}


def test_compare_dry_run_of_the_default_study_prints_the_plan_and_cost_without_ray(tmp_path):
    code = ("import sys; from agents.cli import main; status = main(['compare', '--dry-run', '--out', sys.argv[1]]); "
            "print('ray loaded' if 'ray' in sys.modules else 'no ray'); sys.exit(status)")
    result = subprocess.run([sys.executable, "-c", code, str(tmp_path / "study")], cwd=REPO, capture_output=True,
                            text=True, timeout=300, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert "on NavGym/RedundantArmNav-v2: 39 task(s), 0 done (skipped), 39 to run" in out
    assert out.index("to do sparse/residual_sac/seed0") < out.index("to do cluttered/residual_sac/seed2") < out.index(
        "to do shelf/residual_sac/seed0") < out.index("to do sparse/residual_sac_setpoint/seed0") < out.index(
        "to do sparse/pure_sac/seed0")
    assert "to do shelf/oracle" in out and "oracle (privileged) evaluations: 3 x 100 episodes" in out
    assert "residual_sac on sparse: 3 run(s)" in out and "total " in out and " wall" in out
    assert out.rstrip().endswith("no ray") and not (tmp_path / "study").exists()


def test_a_tiny_residual_run_ships_its_chosen_model_reports_both_and_renders_the_shipped_one(tmp_path):
    """The real pipeline, in process and without Ray: train with a selection, evaluate the shipped (run directory)
    and the final model, land the task, render the shipped model's video, report both rows."""
    from agents.study.report import write_report
    from agents.study.tasks import commit, execute
    from agents.study.videos import models_to_restore, video_jobs

    config = StudyConfig(settings=("sparse",), methods=("reference", "residual_sac"), seeds=(0,), timesteps=120,
                         eval_episodes=2, curve_every=60, curve_episodes=1, select_episodes=2, max_episode_steps=10,
                         train_args="--learning-starts 60 --batch-size 16 --net-arch 16 16")
    for task in plan(config):
        commit(tmp_path, task.directory, execute(task.label, task.directory, task.spec))
    run = tmp_path / "runs" / "sparse" / "residual_sac" / "seed0"
    chosen = json.loads((run / "selection.json").read_text())["chosen"]["model"]
    assert (run / chosen).is_file() and (run / FINAL / "episodes.csv").is_file()
    assert json.loads((run / "result.json").read_text())["chosen"]["model"] == chosen
    shipped = {line.split(",")[0] for line in (run / "episodes.csv").read_text().splitlines()[1:]}
    final = {line.split(",")[0] for line in (run / FINAL / "episodes.csv").read_text().splitlines()[1:]}
    assert shipped == {"runs/sparse/residual_sac/seed0"} and final == {"runs/sparse/residual_sac/seed0/model.zip"}
    jobs = dict(video_jobs(tmp_path, config))
    assert jobs["sparse-residual_sac"][2]["policy"] == "runs/sparse/residual_sac/seed0"  # the shipped model
    assert chosen in jobs["sparse-residual_sac"][3]
    files = execute(*jobs["sparse-residual_sac"])
    assert json.loads(files["result.json"])["frames"] > 0
    write_report(tmp_path, config, ["nav-gym", "compare"], [])
    table = (tmp_path / "table.md").read_text()
    assert "| sparse | residual_sac (shipped) |" in table and "| sparse | residual_sac (final) |" in table
    # Another machine holds no model: the shipped one is missing, so the run is rerun for its video.
    (run / chosen).unlink()
    assert [t.label for t in models_to_restore(tmp_path, config)] == ["sparse/residual_sac/seed0"]
