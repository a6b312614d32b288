"""MobileSAM's work per frame and the CPU's nominal peak (lasersam bench perception), by hand."""

from __future__ import annotations

import pytest

from lasersam.segmenters.mobile_sam import flops


def test_operations_per_cycle_follow_the_widest_unit_the_flags_report():
    assert flops.ops_per_cycle({"sse4_2"}) == {"fp32": 8, "bf16": None, "int8": None}
    assert flops.ops_per_cycle({"avx"}) == {"fp32": 16, "bf16": None, "int8": None}
    # this machine: AVX2 + FMA, no bf16, no VNNI -> 8 lanes x 2 (FMA) x 2 pipes
    assert flops.ops_per_cycle(["avx", "avx2", "fma", "f16c"]) == {
        "fp32": 32, "bf16": None, "int8": None}
    assert flops.ops_per_cycle({"avx2", "fma", "avx_vnni"})["int8"] == 4 * 32
    zen4 = {"avx2", "fma", "avx512f", "avx512_bf16", "avx512_vnni"}
    assert flops.ops_per_cycle(zen4) == {"fp32": 64, "bf16": 128, "int8": 256}
    amx = zen4 | {"amx_tile", "amx_bf16", "amx_int8"}
    assert flops.ops_per_cycle(amx) == {"fp32": 64, "bf16": 1024, "int8": 2048}


def test_peak_is_cores_times_clock_times_operations():
    # 2 cores x 2.5 GHz x 32 = 160 GFLOP/s fp32; no bf16 or int8 hardware
    assert flops.peak_gflops(["avx2", "fma"], 2, 2.5) == {
        "fp32": 160.0, "bf16": None, "int8": None}
    assert flops.peak_gflops(["avx2", "fma"], 2, None)["fp32"] is None  # unknown clock


def test_clock_from_cpufreq_else_cpuinfo(tmp_path):
    freq = tmp_path / "max_freq"
    freq.write_text("3500000\n")  # kHz
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\ncpu MHz\t\t: 2445.406\n")
    assert flops.clock_ghz(str(freq), str(info)) == pytest.approx(3.5)
    assert flops.clock_ghz(str(tmp_path / "none"), str(info)) == pytest.approx(2.445406)
    assert flops.clock_ghz(str(tmp_path / "none"), str(tmp_path / "none")) is None


def test_encoder_flops_counted_by_torch():
    torch = pytest.importorskip("torch")
    # a 1 x 1 convolution 3 -> 4 channels on an 8 x 8 image: 2 * 3 * 4 * 64 = 1536 FLOP
    conv = torch.nn.Conv2d(3, 4, 1, bias=False)
    assert flops.encoder_gflop(conv, (8, 8)) == pytest.approx(1536e-9)
    assert flops.encoder_gflop(conv, (16, 8)) == pytest.approx(2 * 1536e-9)  # twice the pixels


def test_bench_table_prints_the_frames_work_beside_the_peak():
    from lasersam.bench import format_lever_table

    fl = {"encoder_input": [512, 1024], "encoder_gflop_per_image": 39.88,
          "images_per_frame": 2.0, "gflop_per_frame": 79.77, "achieved_gflops": 130.0,
          "cores": 2, "clock_ghz": 2.445, "peak_fp32_gflops": 156.5, "peak_bf16_gflops": None,
          "peak_int8_gops": None}
    result = {"cpu_count": 2, "cpu": {"model": "AMD EPYC", "flags": ["avx2", "fma"]},
              "flops": fl}
    lines = format_lever_table(result).splitlines()
    assert len(lines) == 2  # no levers measured: no lever table
    assert lines[1] == ("work: 79.77 GFLOP per frame (2 encoder passes at 512 x 1024, 39.88 "
                        "GFLOP each); achieved 130 GFLOP/s over the segment stage; nominal "
                        "peak of 2 cores at 2.445 GHz: fp32 156.5 GFLOP/s, bf16 -, int8 -")
