"""Segmenter backends: ``geometric`` (default), SAM (``sam_vit_b/l/h``), MobileSAM.

MobileSAM: ``mobile_sam`` (fast CPU path) and its reference path ``mobile_sam_eager``.

Registering imports no torch: the SAM modules import it only when a model is built.
"""

from lasersam.segmenters import geometric, mobile_sam, sam  # noqa: F401  (registration)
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
