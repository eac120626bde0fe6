"""SIGINT and SIGTERM stop a training run the same way: finish the step, save, exit; a signal during a save waits.

:class:`StopSignals` installs handlers for both signals (unless the process already set its
own, e.g. ignored them under nohup). What a signal does depends on the phase:

* ``running`` (training): it is recorded and :class:`StopTrainingOnSignal` ends ``learn()`` at the
  next step, so no signal ever lands in the middle of a replay-buffer update;
* ``deferred()`` (a save is in progress): it is recorded, a note is printed, and the save goes on;
  a second Ctrl-C therefore cannot truncate a checkpoint (and the writes are atomic anyway);
* otherwise (setting up, before ``learn()``): it raises KeyboardInterrupt at once, as usual;
* any signal after the first, while the stop is under way, is only counted.

SubprocVecEnv workers ignore both signals (:func:`ignore_stop_signals`, called in each worker):
a Ctrl-C reaches the whole process group, and a worker killed by it would break the last step's
pipe. The workers still end when the main process closes them, or exits (their pipe closes).
"""

from __future__ import annotations

import contextlib
import signal
import sys
from collections.abc import Iterator
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

__all__ = ["StopSignals", "StopTrainingOnSignal", "StopSignal", "interrupt_on_stop_signals", "ignore_stop_signals",
           "exit_code"]

_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_DEFAULTS = {signal.SIGINT: (signal.default_int_handler,), signal.SIGTERM: (signal.SIG_DFL,)}


def exit_code(signum: int) -> int:
    """Returns the shell's exit status for a process stopped by ``signum`` (128 + signum: 130, 143)."""
    return 128 + int(signum)


def ignore_stop_signals() -> None:
    """Ignores SIGINT and SIGTERM in this process (a vectorised env's worker)."""
    for signum in _SIGNALS:
        signal.signal(signum, signal.SIG_IGN)


class StopSignal(KeyboardInterrupt):
    """The KeyboardInterrupt that :func:`interrupt_on_stop_signals` raises; ``signum`` says which signal it was."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


@contextlib.contextmanager
def interrupt_on_stop_signals() -> Iterator[None]:
    """Inside the block the first SIGINT or SIGTERM raises :class:`StopSignal`; later ones, while that stop is
    under way (cancelling, shutting down), are ignored.

    Unlike :class:`StopSignals` it replaces whatever handler is there (the Ray driver's own SIGTERM
    handler aborts the process), except an ignored signal (SIGINT under ``nohup ... &``) that stays
    ignored. On exit the previous Python handlers come back; one Python cannot restore (installed by C
    code) becomes the default.
    """
    received: int | None = None

    def handler(signum: int, frame: Any) -> None:
        nonlocal received
        if received is None:
            received = signum
            raise StopSignal(signum)

    previous: dict[int, Any] = {}
    for signum in _SIGNALS:
        if signal.getsignal(signum) != signal.SIG_IGN:
            previous[signum] = signal.signal(signum, handler)
    try:
        yield
    except KeyboardInterrupt as error:
        if received is not None and not isinstance(error, StopSignal):
            # Library code caught ours and raised a KeyboardInterrupt of its own (Ray's wait does).
            raise StopSignal(received) from error
        raise
    finally:
        for signum, handler_before in previous.items():
            signal.signal(signum, signal.SIG_DFL if handler_before is None else handler_before)


class StopSignals:
    """Context manager recording SIGINT / SIGTERM; see the module docstring for what each phase does.

    On exit the previous handlers come back; with ``ignore_after_stop`` (a process that exits
    next, as the command line does) both signals are ignored instead once a stop was requested,
    so a Ctrl-C pressed again cannot turn the orderly exit into a traceback at interpreter shutdown.

    Attributes: ``received`` (the first signal number, or None), ``count`` (signals received).
    """

    def __init__(self, ignore_after_stop: bool = False) -> None:
        self.ignore_after_stop = ignore_after_stop
        self.received: int | None = None
        self.count = 0
        self.running = False
        self._deferring = 0
        self._previous: dict[int, Any] = {}

    def _handler(self, signum: int, frame: Any) -> None:
        self.count += 1
        first = self.received is None
        if first:
            self.received = signum
        name = signal.Signals(signum).name
        if self._deferring:
            print(f"\n{name} received during a save: finishing the save first", file=sys.stderr, flush=True)
        elif self.running and first:
            print(f"\n{name} received: stopping after this step and saving a checkpoint", file=sys.stderr,
                  flush=True)
        elif first:  # before training: nothing to save, stop at once
            raise KeyboardInterrupt
        # A later signal while the stop is under way is only counted.

    @property
    def stop_requested(self) -> bool:
        """Returns True once a signal arrived."""
        return self.received is not None

    @contextlib.contextmanager
    def deferred(self) -> Iterator[None]:
        """Defers signals (records them only) inside the block: wrap every save in it."""
        self._deferring += 1
        try:
            yield
        finally:
            self._deferring -= 1

    @contextlib.contextmanager
    def training(self) -> Iterator[None]:
        """Inside the block a signal only requests a stop (StopTrainingOnSignal ends learn())."""
        self.running = True
        try:
            yield
        finally:
            self.running = False

    def __enter__(self) -> "StopSignals":
        for signum in _SIGNALS:
            try:
                current = signal.getsignal(signum)
                if current in _DEFAULTS[signum]:  # leave an ignored or custom handler alone
                    self._previous[signum] = signal.signal(signum, self._handler)
            except ValueError:  # not the main thread
                pass
        return self

    def __exit__(self, *exc: Any) -> None:
        ignore = self.ignore_after_stop and self.stop_requested
        for signum, previous in self._previous.items():
            signal.signal(signum, signal.SIG_IGN if ignore else previous)
        self._previous.clear()


class StopTrainingOnSignal(BaseCallback):
    """Ends ``learn()`` at the next env step once ``signals`` recorded a stop request."""

    def __init__(self, signals: StopSignals) -> None:
        super().__init__(0)
        self.signals = signals

    def _on_step(self) -> bool:
        return not self.signals.stop_requested
