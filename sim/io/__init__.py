"""Files a run reads and writes: atomic result files (and exports)."""
