"""The closed-loop repeat.

- :mod:`~sim.loop.session`: the repeat step (:class:`~sim.loop.session.RepeatSession`).
- :mod:`~sim.loop.truth`: the ground-truth observer that scores it (the robot never reads it).
- :mod:`~sim.loop.metrics`: the episode's metrics accumulator.
- :mod:`~sim.loop.criteria`: :func:`~sim.loop.criteria.check_criteria`, a scenario's
  ``[criteria]`` against the metrics.
- :mod:`~sim.loop.timing`: the stage timer.
- :mod:`~sim.loop.runner`: :func:`~sim.loop.runner.run_episode` (files, progress, Ctrl-C,
  observers).
"""
