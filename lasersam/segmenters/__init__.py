"""Segmenter backends: ``geometric`` (default, no weights) and SAM (``sam_vit_b/l/h``)."""

from lasersam.segmenters import geometric, sam  # noqa: F401  (registration side effect)
from lasersam.segmenters.base import (
    SEGMENTERS,
    Segmenter,
    SegmenterUnavailable,
    make_segmenter,
    register_segmenter,
)
from lasersam.segmenters.geometric import GeometricSegmenter

__all__ = [
    "SEGMENTERS",
    "GeometricSegmenter",
    "Segmenter",
    "SegmenterUnavailable",
    "make_segmenter",
    "register_segmenter",
]
