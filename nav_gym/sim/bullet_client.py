"""The PyBullet client of one world: PyBullet's own ``BulletClient``, with its functions bound once.

``pybullet_utils.bullet_client.BulletClient`` (shipped with pybullet) connects a world and passes
its ``physicsClientId`` to every function called through it, so no call in ``nav_gym`` names the
client. It binds a function at every attribute access (``getattr`` on the module, a builtin check
and a ``functools.partial``: about 4 us, four times the cost of the call itself on our small
queries); :class:`BulletClient` keeps each bound function after its first access. A call through
it then costs what the unwrapped call costs when it passes only positional arguments, and about
1 us more when it passes keywords of its own (``functools.partial`` merges them with the client
id), so calls on the physics step path pass their arguments by position where PyBullet allows it.

Inherited behaviour the environment relies on: ``disconnect()`` marks the client closed, and a
client garbage-collected while still connected disconnects itself, but only in the process that
connected it (it records its pid), so a forked child never tears down its parent's world. A
DIRECT world lives inside its process: each spawned evaluation worker builds its own
environment, and no client is ever sent to another process (pickling one is a TypeError).
"""

from __future__ import annotations

import os

import pybullet
from pybullet_utils import bullet_client

__all__ = ["BulletClient"]


class BulletClient(bullet_client.BulletClient):
    """``pybullet_utils.bullet_client.BulletClient`` whose bound functions are kept after their first use."""

    def __init__(self, connection_mode: int = pybullet.DIRECT) -> None:
        # The inherited __init__ always passes ``options=""``, and PyBullet then prints "argv[0]=" to
        # stdout at every connect (three lines per environment); connecting without options is silent.
        # The attributes are the ones the inherited methods read (_shapes, _pid, _client).
        self._shapes = {}
        self._pid = os.getpid()
        self._client = pybullet.connect(connection_mode)

    def __getattr__(self, name: str):
        attribute = super().__getattr__(name)
        if name != "disconnect" and callable(attribute):
            self.__dict__[name] = attribute  # found before __getattr__ from now on
        return attribute

    def __reduce__(self):
        raise TypeError("a PyBullet client cannot be pickled (its world lives in the process that connected it, and "
                        "a copy would disconnect that world when collected): build the environment in the worker")
