"""Simulator: MuJoCo world, vehicle, LiDAR, teach/repeat episodes, gymnasium env, CLI."""

from sim.envs.registration import register as _register_env  # gymnasium only, no mujoco

_register_env()
