"""The environment of a test's subprocess that runs this checkout (train.py, the CLI) rather than an installed copy."""

from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def python_env() -> dict[str, str]:
    """Returns os.environ with the checkout first on PYTHONPATH and Python's warnings off."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env["PYTHONWARNINGS"] = "ignore"
    return env
