"""``lasersam detect MAP LIVE [--out DIR]``: LaserSAM on your own map and live scan files.

MAP and LIVE are PCD, PLY or NPZ files, or a rosbag2 topic ``BAG:/topic[:index]`` (see
:mod:`lasersam.io`). Frames: MAP's points are in the map frame, ``--map-pose`` is ``T_world_map``;
LIVE's points are in the LiDAR frame (x forward, z up), ``--live-pose`` is ``T_world_lidar``;
both default to the identity (map and scan in one frame, the LiDAR at its origin). Poses are
4 x 4 matrices in a text, ``.npy`` or ``.json`` file. The virtual camera sits at the LiDAR and
looks along its x axis.

Writes into ``--out`` (default ``detect_out``): ``changed.pcd`` and ``changed.npz`` (the changed
live points in the LiDAR frame: x, y, z, intensity, instance = the changed object per point,
1-based, and index = the point's row in LIVE after NaN rows are dropped) and ``panel.png`` (map
view, live view with prompts, masks, detected pixels). A file without intensity gets a constant
(a warning line); NaN points are dropped (a warning line); bad input exits 2 with one line.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from lasersam import Detection, LaserSAM, LaserSAMConfig, LaserSAMError, T_cam_vehicle
from lasersam.io import load_cloud, read_pose, write_pcd
from sim.cli import UsageError
from sim.viz.figures import plot_frame_panel


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Add this command's arguments."""
    p.add_argument("map", metavar="MAP", help="map cloud: .pcd/.ply/.npz or BAG:/topic[:index]")
    p.add_argument("live", metavar="LIVE", help="live scan: .pcd/.ply/.npz or BAG:/topic[:index]")
    p.add_argument("--map-pose", default=None, metavar="FILE",
                   help="T_world_map, 4x4 (text, .npy, .json; default identity)")
    p.add_argument("--live-pose", default=None, metavar="FILE",
                   help="T_world_lidar of the live scan, 4x4 (default identity)")
    p.add_argument("--segmenter", default="geometric",
                   help="segmenter name (geometric, sam_vit_b, ...; default geometric)")
    p.add_argument("--checkpoint", default=None, help="SAM checkpoint file")
    p.add_argument("--prompts", choices=("3d", "pixel"), default="3d", help="prompt kind")
    p.add_argument("--out", type=Path, default=Path("detect_out"), help="output folder")


def camera_poses(T_world_map: np.ndarray, T_world_lidar: np.ndarray) -> tuple[np.ndarray,
                                                                               np.ndarray]:
    """``(T_cam_map, T_cam_live)`` for a camera at the LiDAR looking along its x axis."""
    T_cam_live = T_cam_vehicle()
    return T_cam_live @ np.linalg.inv(T_world_lidar) @ T_world_map, T_cam_live


def _panel(det: Detection, path: Path, title: str) -> Path | None:
    view = det.live_view
    if view is None:
        return None
    h, w = view.valid.shape
    found = np.zeros(h * w, bool)
    px = view.point_pixel
    found[px[(px >= 0) & det.changed]] = True
    k = len(det.prompts)
    masks = np.zeros((k, 2, h, w), bool)
    if k and det.map_masks is not None and det.live_masks is not None:
        masks[:, 0], masks[:, 1] = det.map_masks, det.live_masks
    blank = np.zeros((h, w, 3), np.uint8)
    map_rgb = det.map_image if det.map_image is not None else blank
    return plot_frame_panel(path, map_rgb=map_rgb, live_rgb=view.rgb, prompts_uv=det.prompts,
                            masks=masks, mask_changed=det.mask_changed, truth_image=None,
                            detected_image=found.reshape(h, w), title=title)


def run(args: argparse.Namespace) -> int:
    """Load, detect, write; print a one-line summary."""
    try:
        cfg = LaserSAMConfig(segmenter=args.segmenter, checkpoint=args.checkpoint,
                             prompts=args.prompts)
    except ValidationError as exc:
        raise UsageError(" ".join(exc.errors()[0]["msg"].split())) from None
    try:
        T_wm = read_pose(args.map_pose, "--map-pose")
        T_wl = read_pose(args.live_pose, "--live-pose")
        map_c = load_cloud(args.map)
        live_c = load_cloud(args.live)
        T_cam_map, T_cam_live = camera_poses(T_wm, T_wl)
        det = LaserSAM(cfg).detect(map_c.to_point_cloud(), live_c.to_point_cloud(), T_cam_map,
                                   T_cam_live)
    except (LaserSAMError, ImportError, OSError) as exc:
        raise UsageError(" ".join(str(exc).split())) from None
    instance = np.zeros(len(live_c.xyz), np.int32)
    for i, inst in enumerate(det.instances, start=1):
        instance[inst.points] = i
    idx = np.flatnonzero(det.changed)
    xyz = live_c.xyz[idx]
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    cols = {"x": xyz[:, 0].astype(np.float32), "y": xyz[:, 1].astype(np.float32),
            "z": xyz[:, 2].astype(np.float32), "intensity": live_c.intensity[idx],
            "instance": instance[idx], "index": idx.astype(np.uint32)}
    write_pcd(out / "changed.pcd", cols)
    np.savez(out / "changed.npz", xyz=xyz, intensity=live_c.intensity[idx],
             instance=instance[idx], index=idx.astype(np.int64))
    panel = _panel(det, out / "panel.png", f"{Path(str(args.live)).name} vs "
                   f"{Path(str(args.map)).name}: {len(idx)} changed points")
    print(f"{len(idx)} of {len(live_c.xyz)} live points changed in {len(det.instances)} "
          f"object(s) ({det.method}, segmenter {cfg.segmenter}); wrote {out}/changed.pcd, "
          f"changed.npz" + (", panel.png" if panel is not None else "")
          + (f" ({det.reason})" if det.reason else ""))
    if det.reason:
        print(f"note: {det.reason}", file=sys.stderr)
    return 0
