"""Registration of the gymnasium environment ``lasersam/Repeat-v0``.

Cheap on purpose: it imports gymnasium only and registers the entry point *string*
``"sim.envs.repeat:RepeatEnv"``, so ``import sim`` does not import mujoco; the simulator loads when
``gymnasium.make("lasersam/Repeat-v0")`` first builds an environment.

Gymnasium 1.4 has no plugin entry-point group (the ``gymnasium.envs`` entry points of gym 0.2x
were removed), so the id is reached either after ``import sim`` or through gymnasium's
module-prefixed ids, which import the module first: ``gymnasium.make("sim:lasersam/Repeat-v0")``.
"""

from __future__ import annotations

ENV_ID = "lasersam/Repeat-v0"
ENTRY_POINT = "sim.envs.repeat:RepeatEnv"
# One step is one LiDAR period (0.1 s): 1500 steps = 150 s of simulated time, ample for the
# default scenario's route at 1 m/s; the scenario's own repeat timeout still applies.
MAX_EPISODE_STEPS = 1500


def register() -> None:
    """Register ``lasersam/Repeat-v0`` with gymnasium (idempotent: a second call is a no-op)."""
    import gymnasium

    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(id=ENV_ID, entry_point=ENTRY_POINT, max_episode_steps=MAX_EPISODE_STEPS)
