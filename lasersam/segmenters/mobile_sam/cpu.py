"""What this CPU can do, for choosing MobileSAM's speed levers: model, SIMD flags, bf16 units.

bfloat16 only pays where the hardware computes it (Intel AMX, AVX-512 BF16); elsewhere torch
and OpenVINO emulate it and a bf16 lever is several times slower than float32 (measured on a
2-core AMD EPYC with AVX2 only: torch autocast 5.4x slower than eager f32). So the bf16 levers
default to on only where :func:`has_bf16` says so. INT8 pays the same way: only where the CPU
has 8-bit dot-product instructions (VNNI: AVX-512 VNNI, AVX-VNNI, AMX INT8); without them
OpenVINO's INT8 encoder was no faster than float32 (2-core AVX2 EPYC), so the INT8 lever
defaults to on only where :func:`has_int8` says so.

Sources: the ``flags`` line of ``/proc/cpuinfo`` (Linux), and OpenVINO's
``OPTIMIZATION_CAPABILITIES`` of its CPU plugin (``"BF16"`` where it has bf16 kernels) when
OpenVINO imports. Both are read once per process.
"""

from __future__ import annotations

import functools
import platform
from pathlib import Path
from typing import Any

BF16_FLAGS = ("amx_bf16", "avx512_bf16")  # /proc/cpuinfo names of bf16 matrix/vector units
INT8_FLAGS = ("avx512_vnni", "avx_vnni", "amx_int8")  # 8-bit dot products (VNNI, AMX)
# flags worth printing beside a benchmark (the full list is ~100 names)
SIMD_FLAGS = (
    "sse4_2",
    "avx",
    "avx2",
    "fma",
    "f16c",
    "avx_vnni",
    "avx512f",
    "avx512_vnni",
    "avx512_bf16",
    "avx512_fp16",
    "amx_tile",
    "amx_bf16",
    "amx_int8",
)


def _cpuinfo(path: str = "/proc/cpuinfo") -> tuple[str, frozenset[str]]:
    """(model name, flags) from a Linux ``/proc/cpuinfo``; ("", {}) where there is none."""
    try:
        text = Path(path).read_text()
    except OSError:
        return "", frozenset()
    model, flags = "", frozenset[str]()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key == "model name" and not model:
            model = value.strip()
        elif key in ("flags", "Features") and not flags:  # x86, arm
            flags = frozenset(value.split())
    return model, flags


@functools.cache
def openvino_capabilities() -> tuple[str, ...] | None:
    """OpenVINO's ``OPTIMIZATION_CAPABILITIES`` of the CPU (e.g. FP32, INT8, BF16), or None."""
    try:
        import openvino

        return tuple(openvino.Core().get_property("CPU", "OPTIMIZATION_CAPABILITIES"))
    except Exception:  # noqa: BLE001 - optional package
        return None


@functools.cache
def cpu_info() -> dict[str, Any]:
    """The CPU: ``model``, ``flags`` (the SIMD ones present), ``bf16``, ``int8``, OpenVINO caps."""
    model, flags = _cpuinfo()
    caps = openvino_capabilities()
    return {
        "model": model or platform.processor() or platform.machine(),
        "flags": [f for f in SIMD_FLAGS if f in flags],
        "bf16": bf16_from(flags, caps),
        "int8": int8_from(flags),
        "openvino": list(caps) if caps is not None else None,
    }


def bf16_from(flags: frozenset[str] | set[str], caps: tuple[str, ...] | None) -> bool:
    """Whether bf16 hardware is present: a bf16 CPU flag, or OpenVINO lists ``BF16``."""
    return any(f in flags for f in BF16_FLAGS) or (caps is not None and "BF16" in caps)


def int8_from(flags: frozenset[str] | set[str]) -> bool:
    """Whether 8-bit dot products run in hardware: a VNNI or AMX INT8 flag.

    OpenVINO's ``INT8`` capability is not enough: it lists INT8 on CPUs without VNNI too, where
    its INT8 kernels emulate the dot products and are no faster than float32.
    """
    return any(f in flags for f in INT8_FLAGS)


def has_int8() -> bool:
    """Whether this CPU computes INT8 dot products in hardware (VNNI, AMX INT8)."""
    return bool(cpu_info()["int8"])


def has_bf16() -> bool:
    """Whether this CPU computes bfloat16 in hardware (AMX or AVX-512 BF16)."""
    return bool(cpu_info()["bf16"])
