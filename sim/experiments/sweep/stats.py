"""A sweep's statistics: confidence intervals and the aggregate of its episode results.

Rates get Wilson score intervals, means a seeded percentile bootstrap over episodes (a Student-t
interval is also provided), counts per km driven an exact Poisson (Garwood) interval, each from
scipy.stats (``binomtest(...).proportion_ci``, ``bootstrap``, ``chi2``). The
aggregate is computed from the records sorted by (scenario, seed), so it depends only on the set
of results, not on completion order, backend or reruns.
Wall-clock figures go under ``"timing"`` (one of :data:`~sim.loop.metrics.WALL_TIME_KEYS`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.stats import binomtest, bootstrap, chi2
from scipy.stats import t as student_t

from lasersam.metrics import scores
from sim.experiments.sweep.jobs import RESULT_VERSION, EpisodeJob
from sim.loop.metrics import COLLISION_KINDS

CONFIDENCE = 0.95


def wilson_interval(
    successes: int, n: int, confidence: float = CONFIDENCE
) -> tuple[float, float] | None:
    """Wilson score interval of a binomial rate ``successes / n``; None when ``n == 0``.

    ``centre = (p + z^2/2n) / (1 + z^2/n)``, ``half = z/(1 + z^2/n) sqrt(p(1-p)/n + z^2/4n^2)``
    (scipy's ``binomtest(successes, n).proportion_ci(method="wilson")``).
    """
    if n < 0 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n, got successes={successes}, n={n}")
    if n == 0:
        return None
    ci = binomtest(successes, n).proportion_ci(confidence_level=confidence, method="wilson")
    return max(0.0, float(ci.low)), min(1.0, float(ci.high))


def t_interval(
    values: Sequence[float], confidence: float = CONFIDENCE
) -> tuple[float, float] | None:
    """Student-t interval of the mean: ``mean +- t_{n-1} s / sqrt(n)``; None when n < 2."""
    x = np.asarray(values, dtype=np.float64)
    if x.size < 2:
        return None
    t_crit = float(student_t.ppf(0.5 + confidence / 2, x.size - 1))
    half = t_crit * float(x.std(ddof=1)) / math.sqrt(x.size)
    m = float(x.mean())
    return m - half, m + half


def bootstrap_interval(
    values: Sequence[float],
    confidence: float = CONFIDENCE,
    *,
    resamples: int = 2000,
    seed: int = 0,
) -> tuple[float, float] | None:
    """Percentile bootstrap interval of the mean, from a seeded generator; None when n < 2.

    scipy's ``bootstrap`` (``method="percentile"``) with ``numpy.random.default_rng(seed)``:
    the same resamples, and so the same interval, as drawing ``resamples`` x n indices from
    that generator and taking the quantiles of their means.
    """
    x = np.asarray(values, dtype=np.float64)
    if x.size < 2:
        return None
    ci = bootstrap((x,), np.mean, n_resamples=resamples, confidence_level=confidence,
                   method="percentile", rng=np.random.default_rng(seed)).confidence_interval
    return float(ci.low), float(ci.high)


def poisson_interval(
    k: int, exposure: float, confidence: float = CONFIDENCE
) -> tuple[float, float] | None:
    """Exact (Garwood) interval of a Poisson rate ``k / exposure``; None when exposure is 0.

    ``lo = chi2.ppf(a/2, 2k) / 2``, ``hi = chi2.ppf(1 - a/2, 2k + 2) / 2`` events, over the
    exposure (e.g. km driven).
    """
    if k < 0 or exposure < 0:
        raise ValueError(f"need k >= 0 and exposure >= 0, got k={k}, exposure={exposure}")
    if exposure == 0:
        return None
    a = 1.0 - confidence
    lo = 0.0 if k == 0 else float(chi2.ppf(a / 2, 2 * k)) / 2
    hi = float(chi2.ppf(1 - a / 2, 2 * k + 2)) / 2
    return lo / exposure, hi / exposure


def _per_km(k: int, km: float) -> dict[str, Any]:
    ci = poisson_interval(k, km)
    return {"k": k, "km": km, "rate": (k / km) if km > 0 else None,
            "ci": list(ci) if ci else None}


def _rate(k: int, n: int) -> dict[str, Any]:
    ci = wilson_interval(k, n)
    return {"k": k, "n": n, "rate": (k / n) if n else None, "ci": list(ci) if ci else None}


def _mean(values: list[float], seed: int) -> dict[str, Any]:
    ci = bootstrap_interval(values, seed=seed)
    return {
        "n": len(values),
        "mean": float(np.mean(values)) if values else None,
        "ci": list(ci) if ci else None,
    }


def _get(d: dict[str, Any], *keys: str) -> Any:
    for k in keys:
        if not isinstance(d, dict):
            return None
        d = d.get(k)  # type: ignore[assignment]
    return d


def _numbers(metrics: list[dict[str, Any]], *keys: str) -> list[float]:
    out = []
    for m in metrics:
        v = _get(m, *keys)
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
            out.append(float(v))
    return out


def summarize(metrics: list[dict[str, Any]]) -> dict[str, Any]:
    """Figures with 95% intervals over a list of episode metrics dicts (metrics.json content).

    Rates (Wilson): ``success``, ``reached_goal``, ``changes_avoided`` (pooled avoided/total over
    episodes), ``collision_free`` (episodes with zero collisions). Means (seeded percentile
    bootstrap over episodes): ``collisions`` per episode, perception ``iou``, ``precision``,
    ``recall``, ``corridor_iou``, ``min_clearance_m``, ``max_lateral_deviation_m``,
    ``false_evasions``. Perception means skip episodes whose figure is undefined (None).
    Also ``perception_pooled`` (point counts TP/FP/FN summed over episodes, then the ratios),
    ``end_reasons`` (count per reason), ``static_changes_avoided`` (Wilson, the changes that are
    not pedestrians, passed without contact) and ``static_changes_untouched`` (never touched,
    passed or not), ``collisions_by_kind`` (per :data:`~sim.loop.metrics.COLLISION_KINDS`:
    the count and the Wilson rate of episodes with one), ``distance_km`` (driven) and
    ``per_km`` (``false_evasions``, ``safety_stops``, ``yields``, ``evasions``, ``collisions``
    per km driven, exact Poisson intervals).
    """
    n = len(metrics)
    collisions = [int(_get(m, "collisions") or 0) for m in metrics]
    avoided = sum(int(_get(m, "changes", "avoided") or 0) for m in metrics)
    total = sum(int(_get(m, "changes", "total") or 0) for m in metrics)
    reasons: dict[str, int] = {}
    for m in metrics:
        r = str(_get(m, "end_reason"))
        reasons[r] = reasons.get(r, 0) + 1
    means = {
        "collisions": [float(c) for c in collisions],
        "iou": _numbers(metrics, "perception", "iou"),
        "precision": _numbers(metrics, "perception", "precision"),
        "recall": _numbers(metrics, "perception", "recall"),
        "corridor_iou": _numbers(metrics, "perception", "corridor", "iou"),
        "min_clearance_m": _numbers(metrics, "min_clearance_m"),
        "max_lateral_deviation_m": _numbers(metrics, "max_lateral_deviation_m"),
        "false_evasions": _numbers(metrics, "false_evasions"),
    }
    out: dict[str, Any] = {
        "episodes": n,
        "success": _rate(sum(bool(_get(m, "success")) for m in metrics), n),
        "reached_goal": _rate(sum(bool(_get(m, "reached_goal")) for m in metrics), n),
        "changes_avoided": _rate(avoided, total),
        "collision_free": _rate(sum(c == 0 for c in collisions), n),
    }
    for i, (k, v) in enumerate(means.items()):
        out[k] = _mean(v, seed=i)  # fixed seeds: the aggregate is reproducible
    tp, fp, fn = (
        sum(int(_get(m, "perception", k) or 0) for m in metrics) for k in ("tp", "fp", "fn")
    )
    out["perception_pooled"] = {"tp": tp, "fp": fp, "fn": fn, **scores(tp, fp, fn)}
    out["end_reasons"] = dict(sorted(reasons.items()))
    static = [c for m in metrics for c in (_get(m, "changes", "per_change") or [])
              if isinstance(c, dict) and not c.get("moving", False)]
    out["static_changes_avoided"] = _rate(sum(bool(c.get("avoided")) for c in static),
                                          len(static))
    # never touched, passed or not (an episode that stops before a change does not hit it)
    out["static_changes_untouched"] = _rate(sum(not c.get("contact") for c in static),
                                            len(static))
    out["collisions_by_kind"] = {
        kind: {"count": sum(int(_get(m, "collisions_by_kind", kind) or 0) for m in metrics),
               "episodes": _rate(sum(bool(_get(m, "collisions_by_kind", kind)) for m in metrics),
                                 n)}
        for kind in COLLISION_KINDS}
    km = sum(_numbers(metrics, "distance_m")) / 1000.0
    out["distance_km"] = km
    out["per_km"] = {key: _per_km(sum(int(_get(m, key) or 0) for m in metrics), km)
                     for key in ("false_evasions", "safety_stops", "yields", "evasions",
                                 "collisions")}
    return out


def aggregate(
    results: Sequence[dict[str, Any]], expected: Sequence[EpisodeJob] | None = None,
    failed: Sequence[dict[str, Any]] = (),
) -> dict[str, Any]:
    """Aggregate of result records (``run_job`` output): per scenario and overall.

    Records are sorted by (scenario, seed) first, so the aggregate depends only on the set of
    results. Beside :func:`summarize`'s figures, each scenario (and the overall row) has
    ``criteria_held``: the Wilson rate of episodes whose own ``[criteria]`` held, and
    ``warnings``: :func:`warning_count` (the warnings themselves are in the episode records).
    Wall-clock figures (realtime factor, episode wall time) go under ``"timing"``, kept apart
    because they differ between identical runs.

    ``failed``: the records of episodes that failed (their detector: ``"failed"`` in the
    record). They are left out of the figures and counted: ``failed`` per scenario (and
    overall) is their number, and the top-level ``failures`` maps each scenario to
    ``{"count", "seeds", "reasons"}``; they are not ``missing``.
    """
    recs = sorted(results, key=lambda r: (str(r["scenario"]), int(r["seed"])))
    by_name: dict[str, list[dict[str, Any]]] = {}
    for r in recs:
        by_name.setdefault(str(r["scenario"]), []).append(r)
    fails = sorted(failed, key=lambda r: (str(r["scenario"]), int(r["seed"])))
    failures: dict[str, dict[str, Any]] = {}
    for r in fails:
        f = failures.setdefault(str(r["scenario"]), {"count": 0, "seeds": [], "reasons": []})
        f["count"] += 1
        f["seeds"].append(int(r["seed"]))
        f["reasons"].append(str((r.get("failed") or {}).get("reason", "failed")))
    have = {(str(r["scenario"]), int(r["seed"])) for r in [*recs, *fails]}
    missing = [
        {"scenario": j.scenario_name, "seed": j.seed}
        for j in (expected or [])
        if (j.scenario_name, j.seed) not in have
    ]
    timing: dict[str, Any] = {}
    for name, rs in by_name.items():
        ms = [r["metrics"] for r in rs]
        timing[name] = {
            "realtime_factor_mean": _mean_or_none(_numbers(ms, "realtime_factor")),
            "episode_wall_s_mean": _mean_or_none([float(r.get("wall_s", 0.0)) for r in rs]),
        }
    scenarios = {name: {**summarize([r["metrics"] for r in rs]), "criteria_held": criteria_rate(rs),
                        "failed": failures.get(name, {}).get("count", 0),
                        "warnings": warning_count(rs)}
                 for name, rs in by_name.items()}
    for name, f in failures.items():  # a scenario whose every episode failed
        if name not in scenarios:
            scenarios[name] = {**summarize([]), "criteria_held": criteria_rate([]),
                               "failed": f["count"], "warnings": warning_count([])}
    scenarios = dict(sorted(scenarios.items()))
    return {
        "version": RESULT_VERSION,
        "confidence": CONFIDENCE,
        "intervals": "rates: Wilson score; means: percentile bootstrap over episodes (seeded); "
                     "per km: exact Poisson",
        "episodes": len(recs),
        "expected": len(expected) if expected is not None else len(recs),
        "missing": missing,
        "seeds": {name: [int(r["seed"]) for r in rs] for name, rs in by_name.items()},
        "scenarios": scenarios,
        "overall": {**summarize([r["metrics"] for r in recs]),
                    "criteria_held": criteria_rate(recs), "failed": len(fails),
                    "warnings": warning_count(recs)},
        "failures": failures,
        "timing": timing,
    }


def criteria_rate(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Wilson rate of the records whose scenario ``[criteria]`` held (``criteria.passed``).

    Records without a verdict (none of this version writes such) are left out of ``n``.
    """
    verdicts = [r["criteria"]["passed"] for r in records if isinstance(r.get("criteria"), dict)]
    return _rate(sum(bool(v) for v in verdicts), len(verdicts))


def warning_count(records: Sequence[dict[str, Any]]) -> dict[str, int]:
    """Warnings of result records (``run_job``'s ``warnings``): ``{"count", "episodes"}``.

    ``count``: occurrences, all kinds and records; ``episodes``: records with at least one.
    """
    counts = [sum(int(w.get("count", 0)) for w in r.get("warnings") or []) for r in records]
    return {"count": sum(counts), "episodes": sum(c > 0 for c in counts)}


def _mean_or_none(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None
