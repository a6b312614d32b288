"""Run figures (matplotlib, Agg backend, headless). Imported only by the CLI / run_episode.

- :func:`plot_trajectory`: the paper's closed-loop figure: teach path, repeat path, changes
  (true instances) and the change points LaserSAM detected, in the world frame.
- :func:`plot_frame_panel`: the paper's qualitative figure for one perception frame: map view,
  live view with prompts, the masks at the prompts, and ground truth vs detected changed pixels.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

from sim.viz.topdown import offset_polyline  # noqa: E402


@dataclass
class ChangeMarker:
    """A change to draw: world xy [m], radius [m], class name, avoided or not."""

    xy: tuple[float, float]
    radius_m: float
    cls: str
    avoided: bool


def _save(fig: plt.Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)
    tmp.replace(path)
    return path


def plot_trajectory(
    path: str | Path,
    *,
    teach_xy: np.ndarray,
    repeat_xy: np.ndarray,
    changes: list[ChangeMarker],
    detected_xy: np.ndarray,
    corridor_half_width_m: float | None = None,
    title: str = "",
    safety_stops_xy: np.ndarray | None = None,
) -> Path:
    """Write the closed-loop trajectory figure.

    Args:
        path: output PNG path.
        teach_xy: (N, 2) teach path, world frame [m].
        repeat_xy: (M, 2) driven repeat path (truth), world frame [m].
        changes: true changes (drawn as discs; green = avoided, red = not).
        detected_xy: (K, 2) change points detected over the run, world frame [m] (K may be 0).
        corridor_half_width_m: draw the corridor bounds when given.
        title: figure title.
        safety_stops_xy: (S, 2) positions where the safety monitor stopped the robot [m].

    Returns:
        The written path.
    """
    teach_xy = np.asarray(teach_xy, dtype=np.float64).reshape(-1, 2)
    repeat_xy = np.asarray(repeat_xy, dtype=np.float64).reshape(-1, 2)
    detected_xy = np.asarray(detected_xy, dtype=np.float64).reshape(-1, 2)
    if len(teach_xy) < 2:
        raise ValueError(f"teach_xy needs at least 2 points, got {len(teach_xy)}")
    fig, ax = plt.subplots(figsize=(8, 6))
    if corridor_half_width_m:
        for q in (corridor_half_width_m, -corridor_half_width_m):
            b = offset_polyline(teach_xy, q)
            ax.plot(b[:, 0], b[:, 1], color="0.75", lw=0.8, ls="--")
    ax.plot(teach_xy[:, 0], teach_xy[:, 1], color="tab:blue", lw=1.5, label="teach path")
    if len(repeat_xy):
        ax.plot(repeat_xy[:, 0], repeat_xy[:, 1], color="tab:orange", lw=1.5, label="repeat path")
    if len(detected_xy):
        ax.scatter(detected_xy[:, 0], detected_xy[:, 1], s=3, color="tab:purple", alpha=0.5,
                   label="detected change points", zorder=3)
    for c in changes:
        ax.add_patch(Circle(c.xy, c.radius_m, color="tab:green" if c.avoided else "tab:red",
                            alpha=0.6, zorder=4))
        ax.annotate(c.cls, c.xy, xytext=(4, 4), textcoords="offset points", fontsize=7)
    if safety_stops_xy is not None and len(safety_stops_xy):
        st = np.asarray(safety_stops_xy, dtype=np.float64).reshape(-1, 2)
        ax.scatter(st[:, 0], st[:, 1], marker="X", s=60, color="crimson", edgecolor="k",
                   label=f"safety stop ({len(st)})", zorder=5)
    ax.plot(*teach_xy[0], "k^", label="start")
    ax.plot(*teach_xy[-1], "k*", ms=10, label="goal")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title or "teach and repeat")
    return _save(fig, path)


def plot_frame_panel(
    path: str | Path,
    *,
    map_rgb: np.ndarray,
    live_rgb: np.ndarray,
    prompts_uv: np.ndarray,
    masks: np.ndarray,
    mask_changed: np.ndarray,
    truth_image: np.ndarray | None,
    detected_image: np.ndarray,
    title: str = "",
) -> Path:
    """Write the qualitative figure of one perception frame.

    Args:
        path: output PNG path.
        map_rgb: (H, W, 3) uint8 rendered teach-submap view.
        live_rgb: (H, W, 3) uint8 rendered live view.
        prompts_uv: (P, 2) prompt pixels (u = column, v = row).
        masks: (P, 2, H, W) bool masks per prompt: [:, 0] map, [:, 1] live (P may be 0).
        mask_changed: (P,) bool, the change decision per prompt.
        truth_image: (H, W) bool, pixels holding a truly changed live point; None when there
            is no ground truth (a user's recording): the last panel then shows detections only.
        detected_image: (H, W) bool, pixels holding a live point detected as changed.
        title: figure title.

    Returns:
        The written path.
    """
    map_rgb, live_rgb = np.asarray(map_rgb), np.asarray(live_rgb)
    if map_rgb.ndim != 3 or map_rgb.shape != live_rgb.shape or map_rgb.shape[2] != 3:
        raise ValueError(f"map_rgb/live_rgb must be equal (H, W, 3), got {map_rgb.shape}, "
                         f"{live_rgb.shape}")
    h, w = map_rgb.shape[:2]
    prompts_uv = np.asarray(prompts_uv, dtype=np.float64).reshape(-1, 2)
    masks = np.asarray(masks, dtype=bool).reshape(-1, 2, h, w)
    mask_changed = np.asarray(mask_changed, dtype=bool).reshape(-1)
    fig, axes = plt.subplots(4, 1, figsize=(8, 9))
    axes[0].imshow(map_rgb)
    axes[0].set_title("map view (teach submap)", fontsize=9)
    axes[1].imshow(live_rgb)
    for i, (u, v) in enumerate(prompts_uv):
        col = "red" if i < len(mask_changed) and mask_changed[i] else "white"
        axes[1].plot(u, v, marker="*", color=col, ms=10, mec="black")
    axes[1].set_title("live view + prompts (red = changed)", fontsize=9)
    overlay = np.zeros((h, w, 3), np.float32)
    for i in range(len(masks)):
        overlay[masks[i, 0]] += (0.0, 0.0, 0.6)  # map masks blue
        overlay[masks[i, 1]] += (0.6, 0.3, 0.0)  # live masks orange
    axes[2].imshow(np.clip(live_rgb / 255.0 * 0.4 + overlay, 0, 1))
    axes[2].set_title("masks at the prompts (blue = map, orange = live)", fontsize=9)
    cmp_img = np.zeros((h, w, 3), np.float32)
    detected_image = np.asarray(detected_image, bool)
    if truth_image is None:
        cmp_img[detected_image] = (0.9, 0.1, 0.1)
        axes[3].set_title("red = detected changed (no ground truth)", fontsize=9)
    else:
        truth_image = np.asarray(truth_image, bool)
        cmp_img[truth_image & detected_image] = (0.1, 0.9, 0.1)
        cmp_img[~truth_image & detected_image] = (0.9, 0.1, 0.1)
        cmp_img[truth_image & ~detected_image] = (0.2, 0.4, 1.0)
        axes[3].set_title("green = TP, red = FP, blue = FN", fontsize=9)
    axes[3].imshow(cmp_img)
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)
