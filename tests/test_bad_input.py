"""Every bad input gets one clear answer, before anything expensive runs: a damaged model, an output folder that
cannot be written, a missing optional dependency, a Ctrl-C while workers start, silent misreadings of the
command line and of the environment's step/reset order, and help texts that say what the program does."""

from __future__ import annotations

import dataclasses
import io
import os
import re
import signal
import subprocess
import sys
import time
import warnings
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import nav_gym
from agents import cli
from nav_gym.envs.env import RedundantArmNavEnv
from subprocess_env import REPO, python_env


@pytest.fixture
def envs_built(monkeypatch):
    """Counts the environments built while a test runs: a refusal made up front builds none."""
    built = []
    original = RedundantArmNavEnv.__init__

    def counting(self, *args, **kwargs):
        built.append(kwargs.get("scenario"))
        original(self, *args, **kwargs)

    monkeypatch.setattr(RedundantArmNavEnv, "__init__", counting)
    return built


def _one_error_line(capsys, command: str) -> str:
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"nav-gym {command}: error: "), lines
    return lines[0]


# ------------------------------------------------------------------------------------------------ tracebacks
@pytest.fixture(scope="module")
def damaged_run(tmp_path_factory):
    """A run folder whose model.zip is a valid zip of a real SB3 model but whose policy.pth is random bytes."""
    import json

    from stable_baselines3 import SAC

    run = tmp_path_factory.mktemp("damaged") / "run"
    run.mkdir()
    SAC("MlpPolicy", "Pendulum-v1", buffer_size=10, device="cpu").save(run / "intact.zip")
    with zipfile.ZipFile(run / "intact.zip") as intact, zipfile.ZipFile(run / "model.zip", "w") as damaged:
        for info in intact.infolist():
            data = intact.read(info.filename)
            damaged.writestr(info, np.random.default_rng(0).bytes(len(data)) if info.filename == "policy.pth" else data)
    (run / "intact.zip").unlink()
    config = {"algorithm": "sac", "residual": False, "residual_scale": 0.2, "normalize": False,
              "observation": "flat", "env_id": nav_gym.ENV_ID, "env_kwargs": {"scenario": "empty"}}
    (run / "config.json").write_text(json.dumps(config))
    return run


@pytest.mark.parametrize("command", ["evaluate", "bench"])
def test_a_damaged_model_is_one_line_naming_it(command, damaged_run, tmp_path, capsys):
    argv = [command, "--policy", str(damaged_run)] + (["--out", str(tmp_path / "eval")] if command == "evaluate"
                                                      else ["--steps", "1", "--no-split"])
    assert cli.main(argv) == 2
    line = _one_error_line(capsys, command)
    assert f"{damaged_run / 'model.zip'} is damaged or not a saved sac model (UnpicklingError" in line, line


@pytest.mark.parametrize("bad", ["a file", "inside a file", "empty", "proc", "default in a read-only place"])
def test_an_output_folder_that_cannot_be_written_is_refused_before_any_set_up(bad, tmp_path, monkeypatch, capsys,
                                                                              envs_built):
    (tmp_path / "file").write_text("x")
    if bad == "proc" and not os.path.isdir("/proc"):
        pytest.skip("no /proc here")
    folder = {"a file": str(tmp_path / "file"), "inside a file": str(tmp_path / "file" / "run"), "empty": "",
              "proc": "/proc/nav-gym-run", "default in a read-only place": None}[bad]
    monkeypatch.chdir(tmp_path)
    if folder is None:
        (tmp_path / "runs").write_text("")  # the default folders lie in runs/, which cannot be made here
    for command, option in (("train", "--out-dir"), ("evaluate", "--out"), ("compare", "--out")):
        if command == "compare" and folder in (None, ""):
            continue  # its default lies in results/, which can be made here; "" is a Path(".") to tyro
        argv = {"train": ["--no-progress-bar"], "evaluate": ["--quiet"],
                "compare": ["--settings", "sparse", "--methods", "reference"]}[command]
        assert cli.main([command, *argv, *([] if folder is None else [option, folder])]) == 2
        line = _one_error_line(capsys, command)
        assert option in line and ("choose a folder" in line or "must name a folder" in line), line
    assert envs_built == []  # refused before any environment (or model) was built
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["file"] + (["runs"] if folder is None else []))


def test_compare_without_ray_names_the_extra_that_installs_it(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray fails, as where Ray is not installed
    argv = ["compare", "--out", str(tmp_path / "study"), "--settings", "sparse", "--methods", "reference"]
    assert cli.main(argv) == 2
    line = _one_error_line(capsys, "compare")
    assert 'pip install ".[study]"' in line and "--dry-run" in line, line
    assert not (tmp_path / "study").exists()


def _spawned_workers(pid: int) -> int:
    """Returns how many multiprocessing workers (spawn_main) process `pid` has started."""
    count = 0
    for task in Path(f"/proc/{pid}/task").iterdir():
        for child in (task / "children").read_text().split():
            try:
                count += "spawn_main" in Path(f"/proc/{child}/cmdline").read_text()
            except OSError:
                pass
    return count


@pytest.mark.skipif(not Path(f"/proc/{os.getpid()}/task/{os.getpid()}/children").exists(),
                    reason="reads the process tree from /proc/<pid>/task/<tid>/children")
def test_ctrl_c_while_the_workers_start_stops_the_evaluation_without_a_traceback(tmp_path):
    process = subprocess.Popen(
        [sys.executable, "-m", "agents.cli", "evaluate", "--workers", "2", "--episodes", "4", "--quiet",
         "--no-video", "--no-plots", "--scenario", "empty", "--out", str(tmp_path / "eval")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=python_env(), cwd=REPO,
        start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 120
        while _spawned_workers(process.pid) < 2:
            assert process.poll() is None and time.monotonic() < deadline, process.communicate()[1][-3000:]
            time.sleep(0.01)
        time.sleep(0.3)  # the workers are importing nav_gym, torch, pybullet: seconds
        os.killpg(process.pid, signal.SIGINT)  # Ctrl-C in a terminal: the whole process group
        _, err = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
    assert process.returncode == 130, err[-3000:]
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err[-3000:]
    assert "nav-gym evaluate: interrupted after" in err


# ------------------------------------------------------------------------------- silent or wrong readings
@pytest.mark.parametrize("value", ["-1", "0", "None", "400.5"])
def test_a_time_limit_the_command_cannot_finish_is_refused(value, tmp_path, capsys, envs_built):
    assert cli.main(["evaluate", "--env", f"max_episode_steps={value}", "--scenario", "shelf",
                     "--out", str(tmp_path / "eval")]) == 2
    line = _one_error_line(capsys, "evaluate")
    assert f"--env max_episode_steps must be an integer >= 1" in line and repr(value) in line, line
    assert envs_built == []


def test_a_pair_is_written_as_python_or_json_writes_it():
    from nav_gym.cli.settings import env_settings

    for text in ("(0.9,1.2)", "( 0.9, 1.2 )", "[0.9,1.2]", "[0.9, 1.2]"):
        assert env_settings([f"mass_scale_range={text}"]) == {"mass_scale_range": (0.9, 1.2)}, text
    assert env_settings(["workspace_center=None", "sensor_layout=axis"]) == {"workspace_center": None,
                                                                            "sensor_layout": "axis"}
    gym.make(nav_gym.ENV_ID, **env_settings(["mass_scale_range=(0.9,1.2)"])).close()  # a value EnvConfig takes


def test_an_empty_out_writes_nothing(tmp_path, monkeypatch, capsys, envs_built):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["evaluate", "--out", "", "--episodes", "1"]) == 2
    assert "--out must name a folder, got an empty path" in _one_error_line(capsys, "evaluate")
    assert list(tmp_path.iterdir()) == [] and envs_built == []


def test_bench_measures_resets_even_when_no_episode_ends():
    from nav_gym.cli.bench import MIN_RESETS, Bench, measure

    figures = measure(Bench(steps=3, scenario="empty", split=False), seed=0)
    assert figures["resets"] == MIN_RESETS and figures["reset_wall"] > 0 and figures["reset_cpu"] > 0


def _terminating_env():
    """Returns an environment and the observation of an episode whose goal is the end-effector: it succeeds at
    the first step."""
    env = gym.make(nav_gym.ENV_ID, scenario="empty", max_episode_steps=20)
    obs, _ = env.reset(seed=0)
    obs, _ = env.reset(seed=0, options={"goal": obs["achieved_goal"].astype(float).tolist(),
                                        "q_start": env.unwrapped.scene.q_start.tolist()})
    return env, obs


def test_a_step_after_the_episode_ended_asks_for_reset():
    env, _ = _terminating_env()
    try:
        _, reward, terminated, _, _ = env.step(np.zeros(7))
        assert terminated and reward > 9  # the success bonus, paid once
        with pytest.raises(RuntimeError, match=r"after the episode ended .*call reset\(\)"):
            env.step(np.zeros(7))
        env.reset(seed=1)
        env.step(np.zeros(7))  # a new episode steps again
    finally:
        env.close()


def test_an_action_outside_the_space_is_clipped_with_one_warning():
    env = gym.make(nav_gym.ENV_ID, scenario="empty", max_episode_steps=20)
    twin = gym.make(nav_gym.ENV_ID, scenario="empty", max_episode_steps=20)
    try:
        env.reset(seed=3)
        twin.reset(seed=3)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            wide = [env.step(np.full(7, 5.0))[0] for _ in range(3)]
        ours = [w for w in caught if "outside the action space" in str(w.message)]
        assert len(ours) == 1 and "Box(-1.0, 1.0, (7,), float32)" in str(ours[0].message)
        assert "clipped to [-1, 1]" in str(ours[0].message)
        clipped = [twin.step(np.ones(7))[0] for _ in range(3)]
        for a, b in zip(wide, clipped):
            assert all(np.array_equal(a[k], b[k]) for k in a)  # exactly what the clipped action does
        with pytest.raises(ValueError, match="action must be finite"):
            env.step(np.full(7, np.nan))
    finally:
        env.close()
        twin.close()


# ----------------------------------------------------------------------- help texts say what the code does
def _help(command: str, capsys) -> str:
    with pytest.raises(SystemExit):
        cli.main([command, "--help"])
    return " ".join(re.sub(r"[│╭╮╰╯─]", " ", capsys.readouterr().out).split())


def test_the_help_texts_state_what_the_code_does(capsys):
    from agents.rl.validation import highest_training_seed
    from nav_gym.cli.bench import MIN_RESETS
    from nav_gym.evaluation.suites import DEFAULT_SUITE

    assert f"else {' '.join(DEFAULT_SUITE)})" in _help("evaluate", capsys)
    text = _help("train", capsys)
    assert f"{highest_training_seed(1)} with one env" in text
    assert "Every option left at its default is the run's own" in text
    assert f"more up to {MIN_RESETS} per process" in _help("bench", capsys)
    assert 'pip install ".[study]"' in _help("compare", capsys)


def test_the_seed_bound_of_the_help_is_the_one_enforced(tmp_path, capsys):
    from agents.rl.validation import highest_training_seed

    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "config.json").write_text("{}")  # a later check refuses it: the seed itself passed
    for n_envs in (1, 2):
        highest = highest_training_seed(n_envs)
        argv = ["train", "--n-envs", str(n_envs), "--out-dir", str(tmp_path / "run")]
        assert cli.main([*argv, "--seed", str(highest)]) == 2
        assert "already holds a run" in _one_error_line(capsys, "train")
        assert cli.main([*argv, "--seed", str(highest + 1)]) == 2
        assert f"--seed must be an integer in [0, {highest}], got {highest + 1}" in _one_error_line(capsys, "train")


def test_the_readme_names_the_commands_that_take_env_settings():
    readme = " ".join((REPO / "README.md").read_text().split())
    taking = [name for name, command in cli.commands().items()
              if "env" in {field.name for field in dataclasses.fields(command)}]
    assert taking == ["evaluate", "train", "bench"]
    assert "`evaluate`, `train` and `bench` take environment settings as `--env KEY=VALUE`" in readme
    assert '`"mass_scale_range=(0.9,1.1)"` or `[0.9,1.1]`' in readme


# ------------------------------------------------------------------------------------- replay buffer size
@pytest.mark.parametrize("her", [False, True])
def test_a_replay_buffer_is_saved_as_what_it_holds_and_loads_with_its_capacity(her, tmp_path):
    from stable_baselines3 import SAC, HerReplayBuffer
    from stable_baselines3.common.envs import BitFlippingEnv

    from agents.training.checkpoints import read_replay_buffer, write_replay_buffer

    def model():
        env = BitFlippingEnv(n_bits=4, continuous=True, max_steps=5) if her else gym.make("Pendulum-v1")
        buffer = dict(replay_buffer_class=HerReplayBuffer, replay_buffer_kwargs=dict(n_sampled_goal=2)) if her else {}
        return SAC("MultiInputPolicy" if her else "MlpPolicy", env, buffer_size=50_000, learning_starts=10**6,
                   seed=0, device="cpu", **buffer)

    trained = model()
    trained.learn(37)
    write_replay_buffer(trained, str(tmp_path / "buffer.pkl"))
    full = io.BytesIO()
    trained.save_replay_buffer(full)
    assert os.path.getsize(tmp_path / "buffer.pkl") * 100 < len(full.getvalue())  # 37 of 50,000 transitions
    resumed = model()
    read_replay_buffer(resumed, str(tmp_path / "buffer.pkl"))
    before, after = trained.replay_buffer, resumed.replay_buffer
    assert (after.buffer_size, after.pos, after.full) == (50_000, 37, False)
    closed = ("dones", "ep_length", "timeouts", "_current_ep_start") if her else ()  # HER closes the last episode
    compared = 0
    for name, value in vars(before).items():
        arrays = value if isinstance(value, dict) else {None: value}
        for key, a in arrays.items():
            if name in closed or not isinstance(a, np.ndarray) or a.dtype == object:
                continue
            b = getattr(after, name) if key is None else getattr(after, name)[key]
            assert a.shape == b.shape and np.array_equal(a, b), (name, key)
            compared += 1
    assert compared >= 5  # observations, next observations, actions, rewards, ...
    resumed.learn(10, reset_num_timesteps=False)  # collects on at position 37
    assert after.size() == 47
