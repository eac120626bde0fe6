"""scripts/reproduce_study_runs.py: how a rerun's held-out episodes compare with the committed ones, and its labels."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("reproduce_study_runs", ROOT / "scripts" / "reproduce_study_runs.py")
reproduce = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = reproduce  # its dataclass looks its module up
_spec.loader.exec_module(reproduce)

COMMITTED = ("episode,success,collision,steps\n"
             "0,True,False,120\n1,False,True,40\n2,False,False,250\n3,True,False,90\n").encode()


def test_a_byte_identical_rerun_reproduces():
    line = reproduce.compare("sparse/residual_sac/seed0", COMMITTED, COMMITTED)
    assert line == {"label": "sparse/residual_sac/seed0", "reproduced": True, "successes": [2, 2],
                    "collisions": [1, 1], "first_differing_episode": None}


def test_a_rerun_that_differs_names_its_first_differing_episode_and_both_counts():
    rerun = COMMITTED.replace(b"2,False,False,250", b"2,True,False,201").replace(b"1,False,True,40", b"1,False,True,41")
    line = reproduce.compare("x", COMMITTED, rerun)
    assert line["reproduced"] is False and line["first_differing_episode"] == 1
    assert line["successes"] == [2, 3] and line["collisions"] == [1, 1]


def test_labels_must_name_finished_runs_of_the_study(tmp_path, capsys):
    args = reproduce.Args(labels=("cluttered/residual_sac/seed0", "cluttered/nope/seed0"), study_dir=tmp_path)
    assert reproduce.main(args) == 2  # before any Ray instance starts
    error = capsys.readouterr().err
    assert "labels must name finished runs" in error and "cluttered/nope/seed0" in error
    assert "cluttered/residual_sac/seed0" in error  # known, but not finished in an empty folder


def test_no_label_is_an_error(tmp_path, capsys):
    assert reproduce.main(reproduce.Args(labels=(), study_dir=tmp_path)) == 2
    assert "name at least one finished run" in capsys.readouterr().err


def test_the_v1_study_folder_loads_with_its_own_study(capsys):
    """results/comparison_v1 is the v1 study: its finished runs are labels of it (checked before any Ray work), the
    v2 study's methods are not, and --out still names the folder (the recorded reproductions used it)."""
    import tyro

    folder = ROOT / "results" / "comparison_v1"
    args = tyro.cli(reproduce.Args, args=["cluttered/residual_sac_setpoint/seed0", "cluttered/residual_td3/seed0",
                                          "--out", str(folder)])
    assert args.study_dir == folder
    assert reproduce.main(args) == 2
    error = capsys.readouterr().err
    assert "(on NavGym/RedundantArmNav-v1)" in error and "not: cluttered/residual_sac_setpoint/seed0" in error
    assert "residual_td3/seed0" not in error.split("not:")[1]  # a finished run of the v1 study
