"""Sub-commands of the ``lasersam`` CLI (see :mod:`sim.cli`)."""
