"""``lasersam export SOURCE --rosbag2 OUT | --pcd DIR``: a teach record or a run, for other tools.

SOURCE is a teach record folder (``teach.npz`` + ``manifest.json``, from ``lasersam teach``) or a
repeat run folder recorded with ``lasersam run --record-scans`` (``scans.npz``).

``--rosbag2 OUT``: a rosbag2 folder (MCAP, or ``--storage sqlite3``) with ``/ouster/points``
(the ouster-ros point layout), ``/ground_truth/labels``, ``/tf_static``, ``/odom/ground_truth``
and, for a run, ``/cmd_vel`` (see :mod:`sim.io.rosbag2`).
``--pcd DIR``: a teach record's submaps, ``submap_{k:04d}.pcd`` per vertex (``--frame vertex``,
the default, or ``world``), or a run's detected changed points in the world frame
(see :mod:`sim.io.pcd`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from sim.cli import UsageError
from sim.io.scan_record import SCANS_FILE, RecordedScans, ScanRecordError
from sim.teach.record import ARRAYS_FILE, MANIFEST_FILE, TeachRecord, TeachRecordError


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add this command's arguments."""
    p.add_argument("source", metavar="RUN_OR_TEACH", type=Path,
                   help="teach record folder, or a run folder recorded with --record-scans")
    out = p.add_mutually_exclusive_group(required=True)
    out.add_argument("--rosbag2", type=Path, metavar="OUT", help="write a rosbag2 folder (new)")
    out.add_argument("--pcd", type=Path, metavar="DIR", help="write PCD files into DIR")
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap",
                   help="rosbag2 storage (default mcap)")
    p.add_argument("--frame", choices=("vertex", "world"), default="vertex",
                   help="frame of teach submap PCDs (default vertex: as the record stores them)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def source_kind(folder: Path) -> str:
    """``"teach"`` or ``"run"``; a :class:`UsageError` naming what is missing otherwise."""
    if (folder / ARRAYS_FILE).is_file() and (folder / MANIFEST_FILE).is_file():
        return "teach"
    if (folder / SCANS_FILE).is_file():
        return "run"
    if (folder / "frames.jsonl").is_file():
        raise UsageError(f"{folder} is a run without recorded scans: rerun it with "
                         "'lasersam run --record-scans'")
    raise UsageError(f"{folder} is neither a teach record ({ARRAYS_FILE} + {MANIFEST_FILE}) "
                     f"nor a run recorded with --record-scans ({SCANS_FILE})")


def run(args: argparse.Namespace) -> int:
    """Export; print what was written."""
    from sim.io.pcd import export_run_changed, export_teach_submaps
    from sim.io.rosbag2 import BagExportError, write_run_bag, write_teach_bag

    kind = source_kind(args.source)
    progress = not args.no_progress
    if args.rosbag2 is not None and args.rosbag2.exists():
        raise UsageError(f"--rosbag2 {args.rosbag2} exists: give a new folder")
    try:
        if kind == "teach":
            teach = TeachRecord.load(args.source)
            if args.rosbag2 is not None:
                out = write_teach_bag(teach, args.rosbag2, args.storage, progress)
                print(f"wrote {teach.num_vertices} vertex scans to {out} ({args.storage})")
            else:
                paths = export_teach_submaps(teach, args.pcd, args.frame, progress)
                print(f"wrote {len(paths)} submaps ({args.frame} frame) to {args.pcd}")
            return 0
        with RecordedScans(args.source) as scans:
            if args.rosbag2 is not None:
                out = write_run_bag(scans, args.rosbag2, args.storage, progress)
                print(f"wrote {len(scans)} scans to {out} ({args.storage})")
            else:
                paths = export_run_changed(scans, args.pcd, progress)
                print(f"wrote changed points of {len(paths) - 1} perception frames "
                      f"(world frame) to {args.pcd}")
    except (TeachRecordError, ScanRecordError, BagExportError) as exc:
        raise UsageError(str(exc)) from None
    return 0
