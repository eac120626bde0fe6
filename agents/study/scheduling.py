"""Ray core scheduling of study tasks: one task owns one CPU, a failed attempt is reported and retried once.

On one machine :func:`connect` starts a local Ray instance sized to the cores (or ``num_cpus``);
with an address it joins that cluster, and the same study runs there. Each task runs in a fresh
worker process (``max_calls=1``: nothing of one run's torch or PyBullet state reaches the next).

Retries are the driver's, not Ray's ``retry_exceptions``: Ray's own retry hides the first
attempt's error, and the study must report every error (on the console and in ``log.jsonl``).
A worker that dies (a segfault, an out-of-memory kill) is a failed attempt like an exception.
A task that fails twice is reported and the study goes on with the others.
"""

from __future__ import annotations

import traceback
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["connect", "schedule", "cluster_cpus", "Failure", "require_ray", "STUDY_INSTALL"]

STUDY_INSTALL = 'pip install ".[study]"'
"""The command that installs Ray core, the study's optional dependency (pyproject.toml's ``study`` extra)."""


def require_ray() -> None:
    """Raises ValueError, one line naming the extra that installs it, unless Ray can be imported."""
    try:
        import ray  # noqa: F401
    except ImportError as error:
        raise ValueError(f"Ray cannot be imported ({error}) and the study runs its tasks on it: install it with "
                         f"{STUDY_INSTALL} (Ray core), or pass --dry-run for the plan alone") from None


def connect(address: str | None = None, num_cpus: int | None = None) -> bool:
    """Starts (or joins, with `address`) Ray unless it runs already; returns True if this call started it."""
    import ray

    if ray.is_initialized():
        return False
    if address is not None:
        ray.init(address=address, logging_level="warning", log_to_driver=False)
    else:
        ray.init(num_cpus=num_cpus, include_dashboard=False, logging_level="warning", log_to_driver=False)
    return True


def cluster_cpus() -> int:
    """Returns the CPUs of the Ray cluster this process is connected to."""
    import ray

    return max(1, int(ray.cluster_resources().get("CPU", 1)))


class Failure(dict):
    """A failed attempt: label, attempt (1-based), error (one line), traceback."""


def _describe(error: BaseException) -> tuple[str, str]:
    """Returns (one line, full text) of a task's error, unwrapping Ray's RayTaskError to its cause."""
    cause = getattr(error, "cause", None) or error
    line = f"{type(cause).__name__}: {str(cause).strip().splitlines()[0] if str(cause).strip() else ''}"
    return line[:500], "".join(traceback.format_exception(error))


def schedule(function: Callable[..., Any], jobs: Sequence[tuple[str, tuple]], on_result: Callable[[str, Any], None],
             on_failure: Callable[[Failure], None], attempts: int = 2) -> list[Failure]:
    """Runs ``function(*args)`` for every (label, args) of `jobs` as Ray tasks of one CPU each.

    ``on_result(label, value)`` is called in the driver as each task finishes (the study commits
    its files there). A failed attempt calls ``on_failure`` and is resubmitted until `attempts`
    attempts have failed. Returns the final failures (their last attempt). On KeyboardInterrupt the
    tasks still running are cancelled and the interrupt propagates; what was committed stays.
    """
    import ray

    remote = ray.remote(num_cpus=1, max_calls=1, max_retries=0)(function)
    args_of = dict(jobs)
    pending: dict[Any, tuple[str, int]] = {remote.remote(*args): (label, 1) for label, args in jobs}
    final: list[Failure] = []
    try:
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            label, attempt = pending.pop(ref)
            try:
                value = ray.get(ref)
            except (ray.exceptions.RayError, Exception) as error:  # noqa: BLE001  (any task error is reported)
                line, text = _describe(error)
                failure = Failure(label=label, attempt=attempt, error=line, traceback=text,
                                  retried=attempt < attempts)
                on_failure(failure)
                if attempt < attempts:
                    pending[remote.remote(*args_of[label])] = (label, attempt + 1)
                else:
                    final.append(failure)
                continue
            try:
                on_result(label, value)
            except Exception as error:  # noqa: BLE001  (a commit that fails is that task's failure)
                line, text = _describe(error)
                failure = Failure(label=label, attempt=attempt, error=f"commit: {line}", traceback=text, retried=False)
                on_failure(failure)
                final.append(failure)
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    return final
