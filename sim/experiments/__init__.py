"""Experiments over many frames or episodes: open-loop Table I and seeded sweeps."""
