"""Per-method tallies of Table I: TP/FP/FN pooled over frames, and run times."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lasersam.metrics import scores
from sim.experiments.table1.methods import MethodSpec

VIEWS = ("full", "corridor")


def _row_scores(tp: int, fp: int, fn: int) -> dict[str, Any]:
    """IoU, precision, recall (:func:`lasersam.metrics.scores`) and the counts they come from."""
    return {**scores(tp, fp, fn), "tp": tp, "fp": fp, "fn": fn}


@dataclass
class MethodTally:
    """Pooled TP/FP/FN (full view and corridor) and per-frame run times [ms] of one method."""

    counts: dict[str, list[int]] = field(default_factory=lambda: {v: [0, 0, 0] for v in VIEWS})
    runtimes_ms: list[float] = field(default_factory=list)
    # removed objects (map points): TP/FP/FN over frames that had removed-point truth; None
    # while no frame had any (the row then says "n/a")
    removed: list[int] | None = None
    # LaserSAM's self-check (lasersam.align) per frame: (applied, correction [m])
    self_check: list[tuple[bool, float]] = field(default_factory=list)

    def add_self_check(self, applied: bool, correction_m: float) -> None:
        """Add one frame's self-check: whether it was applied, the correction it found [m]."""
        self.self_check.append((bool(applied), float(correction_m)))

    def add_removed(self, m: dict[str, Any]) -> None:
        """Add one frame's removed-map-point counts (``pointwise_metrics`` output)."""
        if self.removed is None:
            self.removed = [0, 0, 0]
        self.removed[0] += int(m["tp"])
        self.removed[1] += int(m["fp"])
        self.removed[2] += int(m["fn"])

    def add(self, view: str, m: dict[str, Any]) -> None:
        """Add one frame's counts (``pointwise_metrics`` output: tp, fp, fn) to ``view``."""
        c = self.counts[view]
        c[0] += int(m["tp"])
        c[1] += int(m["fp"])
        c[2] += int(m["fn"])

    def merge(self, other: MethodTally) -> None:
        """Add another tally's counts and run times (pooling over scenarios)."""
        for view in self.counts:
            self.counts[view] = [
                a + b for a, b in zip(self.counts[view], other.counts[view], strict=True)
            ]
        self.runtimes_ms += other.runtimes_ms
        self.self_check += other.self_check
        if other.removed is not None:
            if self.removed is None:
                self.removed = [0, 0, 0]
            self.removed = [a + b for a, b in zip(self.removed, other.removed, strict=True)]

    def row(self, spec: MethodSpec, segmenter: str) -> dict[str, Any]:
        """The table row (see :mod:`sim.experiments.paper_table` for its fields)."""
        rt = np.asarray(self.runtimes_ms, np.float64)
        return {
            "key": spec.key,
            "label": spec.label,
            "method": spec.method,
            "prompts": spec.prompts,
            "segmenter": segmenter if spec.method == "lasersam" else "-",
            "frames": len(rt),
            "full": _row_scores(*self.counts["full"]),
            "corridor": _row_scores(*self.counts["corridor"]),
            "removed": None if self.removed is None else _row_scores(*self.removed),
            "runtime_ms": {
                "mean": float(rt.mean()) if len(rt) else None,
                "std": float(rt.std(ddof=1)) if len(rt) > 1 else None,
                "n": len(rt),
            },
            # frames its self-check ran in, was applied in, and the median correction [m]
            "self_check": None if not self.self_check else {
                "frames": len(self.self_check),
                "applied": sum(a for a, _ in self.self_check),
                "median_correction_m": float(np.median([c for _, c in self.self_check])),
            },
        }
