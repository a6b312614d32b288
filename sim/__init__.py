"""Simulator: MuJoCo world, vehicle, LiDAR, teach/repeat episodes, gymnasium env, CLI.

The main entry points are attributes of the package, imported on first use so that
``import sim`` stays light (no mujoco): :func:`run_episode`, :class:`RepeatSession`,
:func:`load_scenario`, :class:`RepeatEnv`.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

from sim.envs.registration import register as _register_env  # gymnasium only, no mujoco

if TYPE_CHECKING:
    from sim.config import load_scenario
    from sim.envs.repeat import RepeatEnv
    from sim.loop.runner import run_episode
    from sim.loop.session import RepeatSession

_LAZY = {
    "run_episode": "sim.loop.runner",
    "RepeatSession": "sim.loop.session",
    "load_scenario": "sim.config",
    "RepeatEnv": "sim.envs.repeat",
}
__all__ = ["RepeatEnv", "RepeatSession", "load_scenario", "run_episode"]


def __getattr__(name: str) -> Any:
    """The entry points of :data:`__all__`, imported on first access (they pull in mujoco)."""
    if name in _LAZY:
        value = getattr(import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'sim' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


_register_env()
