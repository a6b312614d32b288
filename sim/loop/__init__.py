"""The closed-loop repeat.

The repeat step (:mod:`sim.loop.session`), its ground-truth observer and metrics, and the
episode runner that writes the run's files.
"""
