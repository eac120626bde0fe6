"""Models without TensorBoard log through a logger that has no folder: SB3's default creates an empty
``<tmp>/SB3-<date>`` folder on every ``learn()`` and leaves it behind (a study of 27 runs left 27)."""

from __future__ import annotations

import tempfile

import pytest
from stable_baselines3.common.logger import HumanOutputFormat

from agents.training.sb3 import make_model
from tests.test_residual_start import STEPS, _tiny, _venv


@pytest.mark.parametrize("residual", [True, False])
def test_learning_without_tensorboard_creates_no_folder(tmp_path, monkeypatch, residual):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # where SB3's configure(None) would put it
    venv = _venv(residual=residual)
    try:
        model = make_model("sac", venv, _tiny(learning_starts=STEPS), residual=residual, seed=0)
        model.learn(2 * STEPS)
        model.learn(STEPS, reset_num_timesteps=False)
    finally:
        venv.close()
    assert list(tmp_path.glob("SB3-*")) == []
    assert model.logger.get_dir() is None and model.logger.output_formats == []


def test_a_verbose_model_still_logs_to_stdout():
    venv = _venv()
    try:
        model = make_model("td3", venv, None, residual=True, seed=0, verbose=1)
    finally:
        venv.close()
    (output,) = model.logger.output_formats
    assert isinstance(output, HumanOutputFormat)
