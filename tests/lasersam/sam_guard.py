"""Skip helpers for tests that need torch + segment_anything or the MobileSAM checkpoint."""

from __future__ import annotations

import pytest


def import_torch_sam_or_skip():
    """(torch, segment_anything), or skip the calling module when either fails to import.

    Any exception counts (a torch/torchvision mismatch raises RuntimeError at import), so a
    broken install skips these tests with its reason instead of erroring.
    """
    try:
        import segment_anything
        import torch
    except Exception as exc:  # noqa: BLE001
        pytest.skip(f"torch/segment_anything unavailable: {type(exc).__name__}: {exc}",
                    allow_module_level=True)
    return torch, segment_anything


def mobile_sam_checkpoint_or_skip():
    """Path of the shipped MobileSAM checkpoint, or skip (``pip install -e .[dev]`` ships it)."""
    from lasersam.segmenters.mobile_sam.checkpoint import WEIGHTS_PACKAGE, shipped_checkpoint

    path = shipped_checkpoint()
    if path is None:
        pytest.skip(f"MobileSAM checkpoint not installed ({WEIGHTS_PACKAGE})",
                    allow_module_level=True)
    return path
