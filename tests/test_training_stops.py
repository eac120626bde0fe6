"""Training survives any stop: real signals sent to a training subprocess, atomic checkpoints, resumes that
continue to the run's own target, change nothing until they succeed, and warm up without a replay buffer."""

from __future__ import annotations

import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from subprocess_env import REPO, default_sigint, python_env

EPISODE_STEPS = 20
TINY = ["--max-episode-steps", str(EPISODE_STEPS), "--net-arch", "32", "32", "--batch-size", "32",
        "--learning-starts", "50", "--no-progress-bar", "--verbose", "0", "--eval-freq", "0"]


def _train(*argv: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO / "train.py"), *argv], capture_output=True, text=True,
                          env=python_env(), cwd=REPO, timeout=timeout)


def _error_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if "error" in line]


def _snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    """Returns {relative path: (size, mtime_ns)} of every file under ``folder``."""
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns) for p in folder.rglob("*")
            if p.is_file()}


class _Training:
    """A training subprocess whose stderr is read on a thread, so a test can wait for a line."""

    def __init__(self, *argv: str) -> None:
        self.process = subprocess.Popen([sys.executable, str(REPO / "train.py"), *argv], stdout=subprocess.PIPE,
                                        stderr=subprocess.PIPE, text=True, env=python_env(), cwd=REPO,
                                        start_new_session=True, preexec_fn=default_sigint)
        self.err: list[str] = []
        self.out: list[str] = []
        self._threads = [threading.Thread(target=self._read, args=(self.process.stderr, self.err), daemon=True),
                         threading.Thread(target=self._read, args=(self.process.stdout, self.out), daemon=True)]
        for thread in self._threads:
            thread.start()

    @staticmethod
    def _read(stream, lines: list[str]) -> None:
        for line in stream:
            lines.append(line)

    def wait_for_training(self, out_dir: Path, timeout: float = 180) -> None:
        """Returns once learn() has run for a moment (config.json written, TensorBoard file created)."""
        deadline = time.monotonic() + timeout
        while not list((out_dir / "tb").rglob("events.out.tfevents.*")):
            assert self.process.poll() is None, "".join(self.err)[-3000:]
            assert time.monotonic() < deadline, "training did not start"
            time.sleep(0.2)
        time.sleep(2.0)

    def finish(self, timeout: float = 180) -> tuple[int, str]:
        try:
            self.process.wait(timeout=timeout)
        finally:
            if self.process.poll() is None:
                os.killpg(self.process.pid, signal.SIGKILL)
        for thread in self._threads:
            thread.join(timeout=10)
        return self.process.returncode, "".join(self.err)


def _resume_steps(run: Path) -> int:
    from agents.rl.run_files import model_steps

    return model_steps(str(run / "model.zip"))


def test_sigterm_to_the_main_process_saves_a_resumable_checkpoint(tmp_path):
    out = tmp_path / "run"
    run = _Training("--total-timesteps", "100000", "--n-envs", "2", "--out-dir", str(out), *TINY)
    run.wait_for_training(out)
    os.kill(run.process.pid, signal.SIGTERM)  # the main process only, as a scheduler or `kill` sends it
    code, err = run.finish()
    assert code == 143, err[-3000:]
    assert "SIGTERM: interrupted at" in err
    from agents.rl.loading import load_trained_policy

    (checkpoint,) = sorted((out / "checkpoints").glob("model_*_steps.zip"))
    steps = int(checkpoint.stem.split("_")[1])
    assert load_trained_policy(checkpoint).model.num_timesteps == steps > 0
    buffers = list((out / "checkpoints").glob("model_replay_buffer_*_steps.pkl"))
    assert [b.name for b in buffers] == [f"model_replay_buffer_{steps}_steps.pkl"]
    from agents.training.checkpoints import buffer_bytes_per_transition

    with open(buffers[0], "rb") as handle:
        saved = pickle.load(handle)
    assert saved.saved_capacity == 50_000 and saved.size() * 2 in (steps, steps - 2)  # 2 envs a row
    collected = saved.size() * 2 * buffer_bytes_per_transition(saved)
    assert collected < buffers[0].stat().st_size < collected + 2**20  # what it collected, not 50,000 rows of it
    assert not [p for p in out.rglob(".*.tmp-*")]  # no temporary file left
    result = _train("--resume", str(out), "--total-timesteps", str(steps + 60), "--n-envs", "2")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "loaded replay buffer" in result.stdout
    assert _resume_steps(out) >= steps + 60


def test_a_signal_inside_a_save_is_recorded_and_the_save_completes(tmp_path, capsys):
    """A real SIGINT raised in the middle of writing the model: the save goes on, nothing is half-written."""
    from stable_baselines3 import SAC

    from agents.training.checkpoints import save_checkpoint
    from agents.training.signals import StopSignals

    model = SAC("MlpPolicy", "Pendulum-v1", buffer_size=500, learning_starts=50, batch_size=16,
                policy_kwargs={"net_arch": [16]}, seed=0)
    model.learn(120)
    save = model.save

    def save_with_a_signal_inside(path, *args, **kwargs):
        signal.raise_signal(signal.SIGINT)  # Ctrl-C pressed while the checkpoint is being written
        save(path, *args, **kwargs)

    model.save = save_with_a_signal_inside
    # Python's own Ctrl-C handler, the state StopSignals takes over (a suite run under nohup ignores SIGINT).
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        try:
            with StopSignals() as signals, signals.deferred():
                files = save_checkpoint(model, str(tmp_path), final=False, save_replay_buffer=True)
        except KeyboardInterrupt:
            pytest.fail("the signal interrupted the save")
        with StopSignals() as outside:  # the same signal outside a save, before training, stops at once
            with pytest.raises(KeyboardInterrupt):
                signal.raise_signal(signal.SIGINT)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert signals.count == 1 and signals.received == signal.SIGINT
    assert "SIGINT received during a save: finishing the save first" in capsys.readouterr().err
    assert SAC.load(files.model).num_timesteps == 120  # complete: a truncated zip does not load
    with open(files.replay_buffer, "rb") as handle:
        assert pickle.load(handle).size() == 120
    assert not [p for p in tmp_path.rglob(".*.tmp-*")]
    assert outside.count == 1


def test_ctrl_c_hammered_through_the_stop_leaves_a_complete_checkpoint(tmp_path):
    out = tmp_path / "run"
    run = _Training("--total-timesteps", "100000", "--buffer-size", "20000", "--out-dir", str(out), *TINY)
    run.wait_for_training(out)
    deadline = time.monotonic() + 120
    while run.process.poll() is None and time.monotonic() < deadline:  # Ctrl-C, hammered, to the whole group
        os.killpg(run.process.pid, signal.SIGINT)
        time.sleep(0.02)
    code, err = run.finish()
    assert code == 130, err[-3000:]
    assert "Traceback" not in err, err[-3000:]
    (checkpoint,) = sorted((out / "checkpoints").glob("model_*_steps.zip"))
    buffer = checkpoint.with_name(checkpoint.name.replace("model_", "model_replay_buffer_").replace(".zip", ".pkl"))
    with open(buffer, "rb") as handle:
        loaded = pickle.load(handle)  # complete: a truncated pickle raises EOFError
    steps = int(checkpoint.stem.split("_")[1])
    assert steps - 1 <= loaded.size() <= steps  # SB3 counts the step the stop ends on before storing it
    observations = loaded.observations if isinstance(loaded.observations, dict) else {"flat": loaded.observations}
    for key, array in observations.items():  # stored compactly
        assert array.dtype == np.float32, key
    assert loaded.saved_capacity == 20000 and loaded.buffer_size == loaded.size()  # saved: only what it holds


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A 300-step residual SAC run with a periodic checkpoint at 200 steps (saved without a replay buffer)."""
    out = tmp_path_factory.mktemp("stops") / "run"
    result = _train("--total-timesteps", "300", "--checkpoint-freq", "200", "--out-dir", str(out), *TINY)
    assert result.returncode == 0, result.stderr[-3000:]
    return out


def test_the_replay_buffer_is_sized_to_the_run(finished_run):
    config = json.loads((finished_run / "config.json").read_text())
    assert config["hyperparameters"]["buffer_size"] == 300  # not the 300k default
    with open(finished_run / "replay_buffer.pkl", "rb") as handle:
        buffer = pickle.load(handle)
    assert buffer.buffer_size == 300 and buffer.size() == 300
    observations = buffer.observations if isinstance(buffer.observations, dict) else {"flat": buffer.observations}
    assert all(array.dtype == np.float32 for array in observations.values())


def test_a_checkpoint_without_buffer_resumes_with_a_warm_up_to_the_runs_own_target(finished_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    for name in ("model.zip", "vecnormalize.pkl", "replay_buffer.pkl"):
        (run / name).unlink(missing_ok=True)  # as if stopped hard after the checkpoint at 200 steps
    assert not list((run / "checkpoints").glob("model_replay_buffer_*"))
    result = _train("--resume", str(run))  # no --total-timesteps: the run's own 300, not the default
    assert result.returncode == 0, result.stderr[-3000:]
    assert "warm-up" in result.stdout and "Unable to sample" not in result.stderr
    assert _resume_steps(run) == 300
    config = json.loads((run / "config.json").read_text())
    assert config["args"]["total_timesteps"] == 300 and len(config["resumes"]) == 1


def test_a_resume_takes_the_runs_own_options_and_stops_at_its_target(finished_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    for name in ("model.zip", "vecnormalize.pkl", "replay_buffer.pkl"):
        (run / name).unlink(missing_ok=True)  # resumes from the checkpoint at 200 steps
    result = _train("--resume", str(run), "--total-timesteps", "299")  # 99 steps: not a whole number of train_freq 4
    assert result.returncode == 0, result.stderr[-3000:]
    assert _resume_steps(run) == 299
    config = json.loads((run / "config.json").read_text())
    assert config["args"]["eval_freq"] == 0 and config["args"]["checkpoint_freq"] == 200  # the run's, not defaults
    assert not (run / "best").exists() and not (run / "eval").exists()


def test_a_run_stopped_before_its_first_checkpoint_starts_again_from_step_0(finished_run, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    shutil.copy(finished_run / "config.json", run / "config.json")
    result = _train("--resume", str(run), "--total-timesteps", "100")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "before its first checkpoint" in result.stdout
    assert _resume_steps(run) == 100


def test_a_failed_resume_changes_nothing_on_disk(finished_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    for model in [run / "model.zip", *(run / "checkpoints").glob("model_*_steps.zip")]:
        model.write_bytes(b"not a zip")  # every saved model damaged
    before = _snapshot(run)
    result = _train("--resume", str(run), "--total-timesteps", "400")
    assert result.returncode == 2
    assert "no saved model of the run can be loaded" in result.stderr and len(_error_lines(result.stderr)) == 1
    assert _snapshot(run) == before  # config.json included


def test_a_damaged_newest_model_falls_back_to_an_older_checkpoint(finished_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    (run / "model.zip").write_bytes(b"PK truncated")
    result = _train("--resume", str(run), "--total-timesteps", "260")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "resuming" in result.stdout and "model_200_steps.zip" in result.stdout  # the unreadable zip ranks last
    assert _resume_steps(run) == 260


@pytest.mark.parametrize("make, reason", [
    (lambda d: None, "no such run directory"),
    (lambda d: (d.mkdir(), (d / "model.zip").write_bytes(b"x")), "holds no config.json"),
    (lambda d: (d.mkdir(), (d / "config.json").write_text("{not json")), "cannot be read"),
    (lambda d: (d.parent.mkdir(exist_ok=True), d.write_text("a file")), "no config.json next to"),
])
def test_an_unresumable_directory_is_refused_in_one_line(tmp_path, capsys, make, reason):
    target = tmp_path / "sub" / "run" if "next to" in reason else tmp_path / "run"
    make(target)
    before = _snapshot(tmp_path)
    import train

    assert train.main(["--resume", str(target)]) == 2
    err = capsys.readouterr().err
    assert reason in err and len(_error_lines(err)) == 1 and len(err.strip().splitlines()) == 1
    assert _snapshot(tmp_path) == before


def test_unresumable_reasons(tmp_path):
    from agents.rl.run_files import describe_unresumable

    assert "no such run directory" in describe_unresumable(str(tmp_path / "none"))
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "model.zip").write_bytes(b"x")
    assert "holds models but cannot be continued" in describe_unresumable(str(tmp_path / "a"))
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "config.json").write_text("{not json")
    assert "cannot be read" in describe_unresumable(str(tmp_path / "b"))
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "config.json").write_text('{"args": {}}')
    assert describe_unresumable(str(tmp_path / "c")) is None


def test_atomic_write_keeps_the_old_file_when_the_writer_fails(tmp_path):
    from agents.training.checkpoints import atomic_write, remove_temporaries
    from agents.rl.run_files import resume_candidates

    target = tmp_path / "model.zip"
    target.write_bytes(b"old")

    def half_write(tmp: str) -> None:
        with open(tmp, "wb") as handle:
            handle.write(b"half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(str(target), half_write)
    assert target.read_bytes() == b"old" and sorted(p.name for p in tmp_path.iterdir()) == ["model.zip"]
    atomic_write(str(target), lambda tmp: Path(tmp).write_bytes(b"new"))
    assert target.read_bytes() == b"new"
    # What SIGKILL in the middle of a write leaves: a temporary file, never taken for a checkpoint.
    (tmp_path / "checkpoints").mkdir()
    leftover = tmp_path / "checkpoints" / ".model_300_steps.tmp-1234.zip"
    leftover.write_bytes(b"partial")
    assert all(".tmp-" not in path for _, path in resume_candidates(str(tmp_path)))
    assert remove_temporaries(str(tmp_path)) == [leftover.name] and not leftover.exists()


def test_buffer_size_defaults_to_the_run_length():
    from agents.training.settings import TrainSettings as Train
    from agents.training.run import _hyperparameters

    assert _hyperparameters(Train(total_timesteps=300)).buffer_size == 300
    big = _hyperparameters(Train(total_timesteps=10**7))
    assert big.buffer_size == type(big)().buffer_size
    assert _hyperparameters(Train(total_timesteps=300, buffer_size=1000)).buffer_size == 1000


def test_a_ppo_run_resumes_too(tmp_path):
    run = tmp_path / "run"
    ppo = ["--algo", "ppo", "--n-steps", "32", "--batch-size", "32", "--n-epochs", "1", "--net-arch", "16",
           "--max-episode-steps", str(EPISODE_STEPS), "--no-progress-bar", "--verbose", "0", "--eval-freq", "0"]
    result = _train("--total-timesteps", "32", "--out-dir", str(run), *ppo)
    assert result.returncode == 0, result.stderr[-3000:]
    result = _train("--resume", str(run), "--total-timesteps", "64")
    assert result.returncode == 0, result.stderr[-3000:]
    assert _resume_steps(run) == 64
