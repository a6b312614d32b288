"""The CPU facts that choose MobileSAM's bf16 levers: parsed from hand-written cpuinfo text."""

from __future__ import annotations

import pytest

from lasersam.segmenters.mobile_sam import cpu

AVX2_ONLY = """processor\t: 0
model name\t: AMD EPYC
flags\t\t: fpu sse4_2 avx avx2 fma f16c
processor\t: 1
model name\t: AMD EPYC
flags\t\t: fpu sse4_2 avx avx2 fma f16c
"""
SAPPHIRE = """model name\t: Intel(R) Xeon(R) Platinum 8480+
flags\t\t: avx2 avx512f avx512_vnni avx512_bf16 amx_tile amx_bf16 amx_int8
"""


def test_cpuinfo_gives_model_and_flags(tmp_path):
    p = tmp_path / "cpuinfo"
    p.write_text(AVX2_ONLY)
    model, flags = cpu._cpuinfo(str(p))
    assert model == "AMD EPYC"
    assert {"avx2", "fma"} <= flags and "avx512f" not in flags
    assert cpu._cpuinfo(str(tmp_path / "missing")) == ("", frozenset())


def test_bf16_only_where_the_hardware_has_it(tmp_path):
    p = tmp_path / "cpuinfo"
    p.write_text(AVX2_ONLY)
    assert cpu.bf16_from(cpu._cpuinfo(str(p))[1], ("FP32", "INT8", "BIN")) is False
    assert cpu.bf16_from(cpu._cpuinfo(str(p))[1], None) is False
    p.write_text(SAPPHIRE)
    assert cpu.bf16_from(cpu._cpuinfo(str(p))[1], None) is True
    assert cpu.bf16_from(frozenset({"avx512_bf16"}), None) is True  # AVX-512 BF16 without AMX
    assert cpu.bf16_from(frozenset(), ("FP32", "BF16")) is True  # OpenVINO's word suffices


def test_int8_only_where_the_cpu_has_vnni(tmp_path):
    p = tmp_path / "cpuinfo"
    p.write_text(AVX2_ONLY)
    assert cpu.int8_from(cpu._cpuinfo(str(p))[1]) is False
    p.write_text(SAPPHIRE)
    assert cpu.int8_from(cpu._cpuinfo(str(p))[1]) is True
    assert cpu.int8_from(frozenset({"avx512f", "avx512_vnni"})) is True  # Zen 4 / Cascade Lake
    assert cpu.int8_from(frozenset({"avx2", "avx_vnni"})) is True  # Alder Lake: VEX VNNI
    assert cpu.int8_from(frozenset({"avx512f", "avx512bw"})) is False  # Skylake-SP: no VNNI


@pytest.mark.cpu_levers
def test_cpu_info_reports_this_machine():
    info = cpu.cpu_info()
    assert info["model"] and isinstance(info["flags"], list)
    assert set(info["flags"]) <= set(cpu.SIMD_FLAGS)
    assert info["bf16"] is cpu.has_bf16()
    assert info["int8"] is cpu.has_int8() is cpu.int8_from(set(info["flags"]))


def test_lever_table_shows_the_cpu_and_each_lever():
    from lasersam.bench import format_lever_table

    lever = {"segment_ms": 100.0, "encoder_ms": 70.0, "decoder_ms": 30.0, "cpu_ms": 90.0,
             "ratio": 0.25, "mask_iou_mean": 0.99, "mask_iou_min": 0.9}
    result = {"cpu_count": 2, "cpu": {"model": "AMD EPYC", "flags": ["avx", "avx2"],
                                      "bf16": False, "openvino": ["FP32", "INT8"]},
              "levers": {"eager": {**lever, "ratio": 1.0}, "default": lever}}
    lines = format_lever_table(result).splitlines()
    assert lines[0].startswith("CPU: AMD EPYC, 2 cores, flags avx avx2; bf16 hardware: no")
    assert lines[1].split()[:2] == ["lever", "segment"]
    assert lines[3].split() == ["default", "100.0", "70.0", "30.0", "90.0", "0.250", "0.99",
                                "0.9"]
