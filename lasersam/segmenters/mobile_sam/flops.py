"""How much arithmetic a MobileSAM frame is, and how much this CPU could do.

GFLOP per frame and the nominal peak of the CPU's flags and clock, for ``lasersam bench
perception``.

Work: :func:`encoder_gflop` runs the image encoder once under torch's ``FlopCounterMode``
(``torch.utils.flop_counter``: a matrix product of (m, k) and (k, n) is ``2 m k n``; the
convolutions likewise), on a zero image of the padded input shape the segmenter feeds it. The
TinyViT encoder at 512 x 1024 is 39.9 GFLOP (matrix products 29.1, convolutions 10.8); a frame
encodes two views (map and live) unless the map's embedding is reused.

Peak (:func:`peak_gflops`): cores x clock x operations per cycle per core, the operations per
cycle taken from the widest vector unit the flags report, with two fused multiply-add pipes
(an upper bound: some CPUs issue one 512-bit FMA per cycle, or split it into two 256-bit
halves): float32 16 lanes x 2 x 2 = 64 with AVX-512F, 32 with AVX2 + FMA, 16 with AVX, 8 with
SSE; bfloat16 twice the AVX-512 float32 rate with AVX512_BF16 (``vdpbf16ps``: two products per
lane) and 1024 with AMX BF16 (a 16 x 16 x 32 tile product per 16 cycles); INT8 four times the
float32 rate of the vector width with VNNI (``vpdpbusd``: four products per 32-bit lane) and
2048 with AMX INT8. Clock: the CPU's maximum frequency from ``cpufreq``, else the ``cpu MHz`` of
``/proc/cpuinfo``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any


def encoder_gflop(encoder: Any, shape: tuple[int, int]) -> float:
    """GFLOP of one ``encoder`` forward on a (1, 3, H, W) image of ``shape`` (H, W)."""
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    p = next(encoder.parameters())
    x = torch.zeros(1, 3, int(shape[0]), int(shape[1]), dtype=p.dtype, device=p.device)
    with torch.inference_mode(), FlopCounterMode(display=False) as counter:
        encoder(x)
    return counter.get_total_flops() / 1e9


def clock_ghz(cpufreq: str = "/sys/devices/system/cpu/cpu0/cpufreq/cpuinfo_max_freq",
              cpuinfo: str = "/proc/cpuinfo") -> float | None:
    """The CPU's clock [GHz]: its maximum frequency, else ``cpu MHz``; None if neither is read."""
    try:
        return int(Path(cpufreq).read_text().strip()) / 1e6  # kHz
    except (OSError, ValueError):
        pass
    try:
        for line in Path(cpuinfo).read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "cpu MHz":
                return float(value) / 1e3
    except (OSError, ValueError):
        pass
    return None


def ops_per_cycle(flags: set[str] | frozenset[str] | list[str]) -> dict[str, int | None]:
    """Nominal operations per cycle per core by kind for these ``/proc/cpuinfo`` flags.

    Kinds ``fp32``, ``bf16``, ``int8`` (None: no hardware for it); see the module docstring.
    """
    f = set(flags)
    fp32 = 64 if "avx512f" in f else 32 if {"avx2", "fma"} <= f else 16 if "avx" in f else 8
    bf16 = 1024 if "amx_bf16" in f else 2 * 64 if "avx512_bf16" in f else None
    if "amx_int8" in f:
        int8: int | None = 2048
    elif "avx512_vnni" in f:
        int8 = 4 * 64
    elif "avx_vnni" in f:
        int8 = 4 * 32
    else:
        int8 = None
    return {"fp32": fp32, "bf16": bf16, "int8": int8}


def peak_gflops(flags: set[str] | frozenset[str] | list[str], cores: int,
                ghz: float | None) -> dict[str, float | None]:
    """Nominal peak [G operations/s] by kind for ``cores`` cores at ``ghz`` (None: unknown)."""
    if ghz is None:
        return {k: None for k in ("fp32", "bf16", "int8")}
    return {k: (None if v is None else round(cores * ghz * v, 1))
            for k, v in ops_per_cycle(flags).items()}


def frame_flops(segmenter: Any, view_shape: tuple[int, int], images_per_frame: float,
                segment_ms: float, flags: list[str], cores: int | None = None) -> dict[str, Any]:
    """A MobileSAM frame's work and rate: the bench's ``flops`` figures.

    ``segmenter``: a :class:`~lasersam.segmenters.mobile_sam.MobileSamSegmenter`;
    ``view_shape``: the virtual views' (H, W); ``images_per_frame``: images encoded per frame
    (2: map and live); ``segment_ms``: the segment stage's median [ms]; ``flags``: the CPU's.
    """
    import numpy as np

    x = segmenter._input(np.zeros((*view_shape, 3), np.uint8))  # the padded encoder input
    hw = (int(x.shape[1]), int(x.shape[2]))
    per_image = encoder_gflop(segmenter.model.image_encoder, hw)
    per_frame = per_image * images_per_frame
    if cores is None:
        cores = (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                 else os.cpu_count() or 1)
    ghz = clock_ghz()
    peak = peak_gflops(flags, cores, ghz)
    achieved = per_frame / (segment_ms / 1e3) if segment_ms > 0 else None
    return {
        "encoder_input": list(hw),
        "encoder_gflop_per_image": round(per_image, 2),
        "images_per_frame": images_per_frame,
        "gflop_per_frame": round(per_frame, 2),
        "achieved_gflops": None if achieved is None else round(achieved, 1),
        "cores": cores,
        "clock_ghz": None if ghz is None else round(ghz, 3),
        "peak_fp32_gflops": peak["fp32"],
        "peak_bf16_gflops": peak["bf16"],
        "peak_int8_gops": peak["int8"],
        "fraction_of_fp32_peak": (None if achieved is None or not peak["fp32"]
                                  else round(achieved / peak["fp32"], 3)),
    }
