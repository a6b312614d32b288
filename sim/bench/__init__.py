"""``lasersam bench``: speed benchmarks and their targets.

Here: :mod:`~sim.bench.lidar`, :mod:`~sim.bench.env`, :mod:`~sim.bench.sweep`; the perception and
planner benchmarks live with their packages (:mod:`lasersam.bench`, :mod:`planner.bench`).
:mod:`~sim.bench.suite` names them all and runs ``bench all``; :mod:`~sim.bench.targets` holds
the one table of targets.
"""
