"""Find scenario files (by path, or by name in ``scenarios/``) and jitter an episode's changes.

Jitter: each change moves uniformly within its ``jitter_m`` disc, once per episode
(:func:`jittered_episode` for ``lasersam run`` / ``sweep``, from the episode seed's own stream;
the gym env draws from its ``np_random``). A draw that the scenario checks reject (a pedestrian
walk through a building) is redrawn from the same stream, up to :data:`MAX_JITTER_DRAWS` times.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sim.config import ChangeConfig, Scenario, ScenarioError

#: The scenario ``lasersam run`` uses when none is given.
DEFAULT_SCENARIO = "flat_lot"

#: The shipped suite: ``<repo>/scenarios/*.toml``.
SCENARIOS_DIR = Path(__file__).resolve().parent.parent / "scenarios"


def list_scenarios(directory: str | Path | None = None) -> list[Path]:
    """All ``*.toml`` files of the suite (or of ``directory``), sorted by name."""
    d = Path(directory) if directory is not None else SCENARIOS_DIR
    return sorted(d.glob("*.toml"))


def find_scenario(name_or_path: str | Path) -> Path:
    """Resolve a scenario argument to an existing file.

    A path that exists is returned as is; otherwise ``NAME`` or ``NAME.toml`` is looked up in
    :data:`SCENARIOS_DIR`. Raises :class:`~sim.config.ScenarioError` (one line, listing the known
    names) when nothing matches.
    """
    p = Path(name_or_path)
    if p.is_file():
        return p
    stem = p.name.removesuffix(".toml")
    cand = SCENARIOS_DIR / f"{stem}.toml"
    if p.parent == Path(".") and cand.is_file():
        return cand
    known = ", ".join(f.stem for f in list_scenarios()) or "none"
    raise ScenarioError(p, "", f"no such scenario file or name (known names: {known})")


#: The child of the episode's ``numpy.random.SeedSequence`` that draws the jitter: the repeat
#: session's first four children drive the LiDAR, odometry, localization and planner
#: (:mod:`sim.loop.session`), so this one is independent of them.
JITTER_STREAM = 4
#: Draws tried before a jitter that the scenario checks keep rejecting is an error.
MAX_JITTER_DRAWS = 20


def jitter_changes(scenario: Scenario, rng: np.random.Generator) -> Scenario:
    """A copy of ``scenario`` with each change moved uniformly within its ``jitter_m`` disc.

    A change placed by world ``position`` moves by ``(dx, dy)``; one placed ``along`` the route
    moves by ``(ds, dq)`` in route coordinates (the same disc, locally; s is clamped at 0). A
    pedestrian's waypoints are relative to its start, so its whole walk moves with it; a walk
    given as ``route_waypoints`` (s, q) moves point for point by ``(ds, dq)``. Two
    uniforms are drawn per change, jitter or not, so the stream does not depend on which changes
    jitter. Positions stay inside the world extent. Not re-checked: see :func:`jitter_checked`.
    """
    hx, hy = scenario.world.extent_m[0] / 2, scenario.world.extent_m[1] / 2
    out: list[ChangeConfig] = []
    for c in scenario.changes:
        u = rng.random(2)
        r, th = c.jitter_m * math.sqrt(float(u[0])), 2.0 * math.pi * float(u[1])
        dx, dy = r * math.cos(th), r * math.sin(th)
        if c.position is not None:
            x = min(max(c.position[0] + dx, -hx), hx)
            y = min(max(c.position[1] + dy, -hy), hy)
            out.append(c.model_copy(update={"position": (x, y)}))
        elif c.along is not None:
            out.append(c.model_copy(update={"along": (max(c.along[0] + dx, 0.0), c.along[1] + dy)}))
        else:  # a pedestrian walking route_waypoints, (s, q): the whole walk moves
            walk = [(max(w[0] + dx, 0.0), w[1] + dy) for w in c.route_waypoints]
            out.append(c.model_copy(update={"route_waypoints": walk}))
    return scenario.model_copy(update={"changes": out})


def with_default_jitter(scenario: Scenario, jitter_m: float) -> Scenario:
    """A copy of ``scenario`` in which every change without its own ``jitter_m`` gets ``jitter_m``.

    What ``lasersam sweep --jitter-m`` runs: the shipped placements, randomised per seed.
    Raises ValueError outside the field's bounds [0, 10] m.
    """
    if not 0.0 <= jitter_m <= 10.0:
        raise ValueError(f"jitter_m must be in [0, 10] m, got {jitter_m}")
    out = [c if c.jitter_m > 0 else c.model_copy(update={"jitter_m": float(jitter_m)})
           for c in scenario.changes]
    return scenario.model_copy(update={"changes": out})


def jitter_checked(scenario: Scenario, rng: np.random.Generator) -> Scenario:
    """:func:`jitter_changes`, redrawn while the scenario checks reject the result.

    ``scenario`` itself must pass the checks. The first accepted draw is returned (so a scenario
    whose first draw passes gets exactly :func:`jitter_changes`'s result); no change with
    ``jitter_m > 0``: ``scenario`` itself, nothing drawn. Raises :class:`ScenarioError` naming
    the problem after :data:`MAX_JITTER_DRAWS` rejected draws.
    """
    from sim.config.checks import first_problem

    if not any(c.jitter_m > 0 for c in scenario.changes):
        return scenario
    problem = None
    for _ in range(MAX_JITTER_DRAWS):
        out = jitter_changes(scenario, rng)
        problem = first_problem(out)
        if problem is None:
            return out
    assert problem is not None
    field, reason = problem
    raise ScenarioError(f"<{scenario.name}>", field, f"{reason} in each of {MAX_JITTER_DRAWS} "
                                                     f"jitter draws: reduce jitter_m")


def jitter_rng(seed: int) -> np.random.Generator:
    """The generator of an episode's jitter: child :data:`JITTER_STREAM` of the seed's sequence."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(JITTER_STREAM,)))


def jittered_episode(scenario: Scenario) -> Scenario:
    """The scenario an episode of ``scenario.seed`` runs: its changes jittered (checked).

    The placements drawn replace the file's and ``jitter_m`` becomes 0, so the returned
    scenario (a run's ``config.json``) reruns the same episode as written.
    """
    out = jitter_checked(scenario, jitter_rng(scenario.seed))
    if out is scenario:
        return scenario
    fixed = [c.model_copy(update={"jitter_m": 0.0}) for c in out.changes]
    return out.model_copy(update={"changes": fixed})
