"""Certified suites: the evaluation reads which episodes are solvable and reports success among them."""

import json

import numpy as np
import pytest

import nav_gym
from nav_gym.evaluation import certificates, evaluate
from nav_gym.evaluation.certificates import certificate_path, find_certificate, read_certificate
from nav_gym.evaluation.output import read_records
from nav_gym.reporting import print_table

SHORT = {"max_episode_steps": 5}


def _hold(env):
    class Hold:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.zeros(env.action_space.shape, dtype=np.float32), state
    return Hold()


def _write(root, scenario="empty", robot="kuka_iiwa", env_kwargs=None, episodes=((100000, True), (100001, False))):
    path = certificate_path(root, nav_gym.ENV_ID, robot, scenario)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"env_id": nav_gym.ENV_ID, "robot": robot, "scenario": scenario,
                                "env_kwargs": env_kwargs or {},
                                "episodes": [{"seed": s, "solvable": v} for s, v in episodes]}))
    return path


@pytest.fixture
def certified(tmp_path, monkeypatch):
    root = tmp_path / "checkout"
    _write(root)
    monkeypatch.setattr(certificates, "certificate_roots", lambda: [root])
    return root


def test_the_evaluation_reports_success_among_the_solvable_episodes(certified, tmp_path):
    records, rows = evaluate(_hold, "empty", "kuka_iiwa", episodes=3, env_kwargs=SHORT, out_dir=tmp_path / "out",
                             video=False, plots=False, progress=False)
    assert [r["solvable"] for r in records] == [True, False, None]  # the third seed is not certified
    row = rows[0]
    assert (row["certified_n"], row["solvable_n"], row["solvable_rate"]) == (2, 1, 0.5)
    assert row["success_of_solvable_rate"] == 0.0 and row["success_of_solvable_rate_high"] > 0.5  # Wilson, n = 1
    assert read_records(tmp_path / "out" / "episodes.csv") == records
    config = json.loads((tmp_path / "out" / "config.json").read_text())
    assert config["certificates"]["empty"]["path"] == "results/certified/RedundantArmNav-v2/kuka_iiwa/empty.json"
    tables = print_table(rows)
    assert "Solvable" in [str(c.header) for c in tables[0].columns]


def test_a_certificate_applies_only_to_the_scenes_it_certified(certified):
    assert find_certificate(nav_gym.ENV_ID, "kuka_iiwa", "empty", {"robot": "kuka_iiwa"}) is not None
    # Sensor noise and the episode length change no scene: the certificate still applies.
    assert find_certificate(nav_gym.ENV_ID, "kuka_iiwa", "empty", {"sensor_noise_std": 0.01, "max_episode_steps": 9})
    # Settings that draw other scenes or change what a collision is, another robot, scenario or id: it does not.
    for kwargs in ({"sensor_range_min": 0.2}, {"self_collision": False}):
        assert find_certificate(nav_gym.ENV_ID, "kuka_iiwa", "empty", kwargs) is None
    assert find_certificate(nav_gym.ENV_ID, "panda", "empty", {}) is None
    assert find_certificate(nav_gym.ENV_ID, "kuka_iiwa", "sparse", {}) is None
    assert find_certificate("NavGym/RedundantArmNav-v1", "kuka_iiwa", "empty", {}) is None


def test_an_evaluation_without_a_certificate_has_no_solvable_column(certified):
    records, rows = evaluate(_hold, "sparse", "kuka_iiwa", episodes=1, env_kwargs=SHORT, video=False, plots=False,
                             progress=False)
    assert "solvable" not in records[0] and "success_of_solvable_rate" not in rows[0]


def test_a_file_that_is_not_a_certificate_is_an_error_naming_it(tmp_path):
    path = tmp_path / "results" / "certified" / "x.json"
    path.parent.mkdir(parents=True)
    path.write_text('{"episodes": [{"seed": 1}]}')
    with pytest.raises(ValueError, match="x.json is not a certificate"):
        read_certificate(path, tmp_path)


def test_the_committed_certificates_cover_the_held_out_suites():
    root = certificates.certificate_roots()[-1]
    for robot in ("kuka_iiwa", "panda"):
        for scenario in ("empty", "sparse", "cluttered", "shelf"):
            path = certificate_path(root, nav_gym.ENV_ID, robot, scenario)
            if not path.exists():
                pytest.skip(f"{path} is not committed")
            data = read_certificate(path, root).data
            assert data["complete"] and data["seeds"] == [100000, 100099] and len(data["episodes"]) == 100
            assert data["solved"] == sum(e["solvable"] for e in data["episodes"])
            assert data["git_commit"] and data["command"].startswith("python scripts/certify.py")
            assert not data["working_tree_dirty"]
