"""Stepping a built world in simulated time; kinematic movers are updated before each step."""

from __future__ import annotations

import mujoco
import numpy as np

from sim.world.build import World, set_mocap_poses


class SimulationError(RuntimeError):
    """The physics diverged (NaN state) or was asked to go back in time."""


class Simulation:
    """Steps ``world`` at its model timestep (1 / ``repeat.physics_hz``)."""

    def __init__(self, world: World) -> None:
        self.world = world
        self.model, self.data = world.model, world.data
        self.dt = float(world.model.opt.timestep)

    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return float(self.data.time)

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps; mocap poses are set from ``pose_at(data.time)`` first."""
        movers = bool(self.world.info.movers)
        for _ in range(int(n)):
            if movers:
                set_mocap_poses(self.world, self.data.time)
            mujoco.mj_step(self.model, self.data)

    def settle(self, duration_s: float) -> None:
        """Let the vehicle come to rest for ``duration_s`` [s], then restart the clock at 0.

        What moves on a schedule (pedestrians) holds its pose of time 0, and the episode starts
        from the settled state, as a robot standing at the route's start would.
        """
        if self.world.info.movers:
            set_mocap_poses(self.world, 0.0)
        for _ in range(int(round(duration_s / self.dt))):
            mujoco.mj_step(self.model, self.data)
        self.data.time = 0.0

    def advance_to(self, t: float) -> None:
        """Step until sim time reaches ``t`` [s] (to within half a step)."""
        if t < self.time - 0.5 * self.dt:
            raise SimulationError(f"cannot advance back in time ({t} < {self.time})")
        n = int(round((t - self.time) / self.dt))
        self.step(n)

    def is_finite(self) -> bool:
        """True while positions and velocities are finite."""
        return bool(np.all(np.isfinite(self.data.qpos)) and np.all(np.isfinite(self.data.qvel)))
