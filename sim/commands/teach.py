"""``lasersam teach SCENARIO --out DIR [--seed N]``: run the teach pass and save its record.

``--out`` is checked (created, writable, free space) and locked (``DIR/.lock``) before the
teach starts; a second ``teach`` into the same folder refuses with status 2.
"""

from __future__ import annotations

import argparse

from sim.commands.check import check_file
from sim.io.outdir import locked_dir
from sim.scenarios import find_scenario


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add this command's arguments."""
    p.add_argument("scenario", metavar="SCENARIO",
                   help="scenario TOML file, or the name of one in scenarios/ (e.g. forest)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--seed", type=int, default=None, help="override the scenario seed")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    """Run the teach pass, print the real-time factor, where the record was saved, its size."""
    import numpy as np

    from sim.cli import UsageError
    from sim.teach.drive import run_teach

    if args.seed is not None and args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    # validates the file and that its worlds build
    sc = check_file(str(find_scenario(args.scenario)))
    if args.seed is not None:
        sc = sc.model_copy(update={"seed": args.seed})
    with locked_dir(args.out, "--out"):
        rec = run_teach(sc, progress=not args.no_progress)
        out = rec.save(args.out)
    m = rec.manifest
    print(f"sim {m['sim_time_s']:.1f} s in {m['wall_time_s']:.1f} s wall "
          f"({m['sim_time_s'] / max(m['wall_time_s'], 1e-9):.1f}x real time)")
    print(f"saved {rec.num_vertices} vertices to {out}"
          + ("" if m["reached_goal"] else " (goal NOT reached: timeout)"))
    size = sum(f.stat().st_size for f in out.iterdir() if f.is_file())
    km = float(np.linalg.norm(np.diff(rec.route_xy, axis=0), axis=1).sum()) / 1000.0
    print(f"record {size / 1e6:.1f} MB" + (f", {size / 1e6 / km:.1f} MB per km of route"
                                           if km > 0 else "")
          + f" (keyframes on a {m.get('record_quantum_m', 0):g} m grid)")
    return 0
