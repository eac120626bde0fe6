"""Stopping ``nav-gym compare`` with a signal: the study logs the stop, exits with 128 + signal, and leaves no
Ray process behind (a killed driver used to leave its running tasks as orphaned ``ray::execute`` workers)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from agents.study.tasks import WORK_PREFIX, remove_orphaned_work_folders
from subprocess_env import default_sigint, python_env

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process tree from /proc")


def _parents() -> dict[int, int]:
    """Returns {pid: parent pid} of every process on the machine (Linux /proc)."""
    parents = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:  # the process ended while we looked
            continue
        parents[int(text.split()[0])] = int(text[text.rindex(")") + 2:].split()[1])
    return parents


def _descendants(pid: int) -> set[int]:
    parents, found, frontier = _parents(), set(), {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def _command(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _alive(pids: set[int]) -> set[int]:
    alive = set()
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            continue
        if state[state.rindex(")") + 2] != "Z":  # a zombie has ended; only its parent has not reaped it
            alive.add(pid)
    return alive


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_stops_the_study_logs_it_and_leaves_no_ray_process(tmp_path, signum):
    out = tmp_path / "study"
    # One run long enough to be under way when the signal comes.
    argv = [sys.executable, "-m", "agents.cli", "compare", "--settings", "sparse", "--methods", "residual_sac",
            "--seeds", "0", "--timesteps", "100000", "--eval-episodes", "1", "--curve-episodes", "1",
            "--max-episode-steps", "10", "--no-video", "--cpus", "1", "--out", str(out)]
    driver = subprocess.Popen(argv, cwd=tmp_path, env=python_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True, start_new_session=True, preexec_fn=default_sigint)
    try:
        deadline = time.monotonic() + 180
        while not any(_command(p).startswith("ray::execute") for p in _descendants(driver.pid)):
            assert driver.poll() is None and time.monotonic() < deadline, "the task never started"
            time.sleep(0.5)
        ray_processes = _descendants(driver.pid)
        driver.send_signal(signum)
        printed, _ = driver.communicate(timeout=120)
    finally:
        if driver.poll() is None:
            driver.kill()
    assert driver.returncode == 128 + signum, printed
    assert "stopped; finished tasks are kept" in printed
    events = [json.loads(line)["event"] for line in (out / "log.jsonl").read_text().splitlines()]
    assert events == ["start", "interrupted"]
    deadline = time.monotonic() + 30
    while _alive(ray_processes) and time.monotonic() < deadline:
        time.sleep(0.5)
    assert not _alive(ray_processes), [_command(p) for p in _alive(ray_processes)]
    assert not (out / "runs").exists() and not (out / ".staging").exists()
    # The cancelled task died without its `finally`: its work folder is left, and is an orphan now (the next
    # task clears it; here the test does, so that a test run leaves nothing in the temporary directory).
    temp = Path(tempfile.gettempdir())
    pids = {str(pid) for pid in ray_processes}
    left = {f for f in temp.glob(WORK_PREFIX + "*_*") if f.name[len(WORK_PREFIX):].split("_")[0] in pids}
    assert left <= set(remove_orphaned_work_folders(temp)) and not any(f.exists() for f in left)


def test_interrupt_on_stop_signals_raises_once_keeps_an_ignored_sigint_and_restores_the_handlers():
    import os

    from agents.training.signals import StopSignal, interrupt_on_stop_signals

    before = signal.getsignal(signal.SIGTERM)
    sigint_before = signal.signal(signal.SIGINT, signal.SIG_IGN)  # as under nohup ... &
    try:
        with pytest.raises(StopSignal) as stop:
            with interrupt_on_stop_signals():
                os.kill(os.getpid(), signal.SIGINT)  # ignored: the block goes on
                time.sleep(0.05)
                try:
                    os.kill(os.getpid(), signal.SIGTERM)
                    time.sleep(1)
                finally:  # a second signal while the stop is under way is only swallowed
                    os.kill(os.getpid(), signal.SIGTERM)
                    time.sleep(0.05)
        assert stop.value.signum == signal.SIGTERM
        assert signal.getsignal(signal.SIGTERM) == before and signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, sigint_before)
