"""The teach pass: drive the route once, record keyframes and submaps, cache the record."""
