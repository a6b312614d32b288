"""The promptable segmenter interface and the registry of backends by name.

A segmenter is used like SAM's ``SamPredictor``: ``set_image(rgb)`` once per view, then
``predict(points)`` with all point prompts of that view, returning one boolean mask per prompt.
Segmenters that use geometry also accept the view's auxiliary images through ``set_view``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Hashable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lasersam.types import LaserSAMError
from lasersam.views import VirtualView


class SegmenterUnavailable(LaserSAMError):
    """A backend cannot run here (missing package or checkpoint); the message says the fix."""


class Segmenter(ABC):
    """Promptable segmenter: one boolean mask per point prompt."""

    name: str = "segmenter"

    def set_view(self, view: VirtualView) -> None:
        """Give the view (RGB plus range/xyz/valid images); default: use its RGB only."""
        self.set_image(view.rgb)

    @abstractmethod
    def set_image(self, image: NDArray[np.uint8]) -> None:
        """Set the (H, W, 3) uint8 RGB image that following ``predict`` calls segment."""

    @abstractmethod
    def predict(self, points: NDArray[np.int64]) -> NDArray[np.bool_]:
        """Masks at (k, 2) integer pixel prompts (x = column, y = row) -> (k, H, W) bool."""

    def segment_pair(
        self,
        live: VirtualView,
        map_view: VirtualView,
        points: NDArray[np.int64],
        map_key: Hashable | None = None,
    ) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """Masks at the same (k, 2) prompts in the live and the map view -> two (k, H, W) bool.

        ``map_key`` names the map view for segmenters that cache its embedding (the caller
        promises the same map image for the same key); the default ignores it and runs
        ``set_view`` + ``predict`` on each view.
        """
        self.set_view(live)
        live_masks = self.predict(points)
        self.set_view(map_view)
        return live_masks, self.predict(points)

    @staticmethod
    def check_image(image: NDArray) -> NDArray[np.uint8]:
        """Validate an (H, W, 3) uint8 image or raise :class:`LaserSAMError`."""
        a = np.asarray(image)
        if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
            raise LaserSAMError(f"image must be (H, W, 3) uint8, got {a.shape} {a.dtype}")
        return a

    @staticmethod
    def check_points(points: NDArray, shape: tuple[int, int]) -> NDArray[np.int64]:
        """Validate (k, 2) (x, y) prompts inside an (H, W) image or raise."""
        p = np.asarray(points)
        if p.ndim != 2 or p.shape[1] != 2:
            raise LaserSAMError(f"points must have shape (k, 2) as (x, y), got {p.shape}")
        p = p.astype(np.int64)
        H, W = shape
        if len(p) and ((p[:, 0] < 0).any() or (p[:, 0] >= W).any() or (p[:, 1] < 0).any()
                       or (p[:, 1] >= H).any()):
            raise LaserSAMError(f"points must lie inside the {W} x {H} image (x < W, y < H)")
        return p


SegmenterBuilder = Callable[..., Segmenter]
SEGMENTERS: dict[str, SegmenterBuilder] = {}


def register_segmenter(name: str) -> Callable[[SegmenterBuilder], SegmenterBuilder]:
    """Decorator: register a builder ``(**options) -> Segmenter`` under ``name``."""

    def deco(fn: SegmenterBuilder) -> SegmenterBuilder:
        SEGMENTERS[name] = fn
        return fn

    return deco


def make_segmenter(name: str, **options: Any) -> Segmenter:
    """Build the segmenter registered as ``name`` (e.g. ``geometric``, ``sam_vit_b``).

    Options are passed to the builder (e.g. ``checkpoint=``, ``device=`` for SAM). Raises
    :class:`LaserSAMError` for an unknown name.
    """
    import lasersam.segmenters  # noqa: F401  (registers the built-in backends)

    if name not in SEGMENTERS:
        raise LaserSAMError(f"unknown segmenter {name!r}; known: {', '.join(sorted(SEGMENTERS))}")
    return SEGMENTERS[name](**options)
