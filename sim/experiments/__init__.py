"""Experiments over many frames or episodes.

- :mod:`~sim.experiments.table1`: open-loop Table I of the change detectors (``lasersam eval``);
- :mod:`~sim.experiments.paper_table`: its tables, beside the paper's figures;
- :mod:`~sim.experiments.sweep`: seeded closed-loop episodes in parallel (``lasersam sweep``);
- :mod:`~sim.experiments.workers`: their worker processes (spawned, die with the driver).
"""
