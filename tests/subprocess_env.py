"""The environment of a test's subprocess that runs this checkout (train.py, the CLI) rather than an installed copy."""

from __future__ import annotations

import os
import signal
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def python_env() -> dict[str, str]:
    """Returns os.environ with the checkout first on PYTHONPATH and Python's warnings off."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONWARNINGS"] = "ignore"
    return env


def default_sigint() -> None:
    """``preexec_fn`` of a subprocess that a test stops with SIGINT: SIGINT at its default in the child.

    A process inherits an ignored SIGINT (a test suite started with ``nohup ... &`` or by a CI runner
    in the background), and Python then rightly keeps ignoring it, so the test's Ctrl-C would never
    arrive. The signal tests are about what the command does with a Ctrl-C that does arrive.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)
