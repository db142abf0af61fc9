"""The benchmark command runs and prints its table (timings are printed, never asserted)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.test_interpolate_cli import two_plumes  # noqa: F401 (a fixture)

REPO = Path(__file__).resolve().parents[1]


def test_bench_sim_prints_stages_and_writes_json(tmp_path):
    out = tmp_path / "bench.json"
    res = subprocess.run([sys.executable, "-m", "clfluid", "bench", "sim", "--resolution", "20,20,10",
                          "--steps", "2", "--warmup", "2", "--json", str(out)],
                         cwd=REPO, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "copy-kernel bandwidth" in res.stdout and "(20, 20, 10)" in res.stdout
    data = json.loads(out.read_text())
    (grid,) = data["grids"]
    assert grid["resolution"] == [20, 20, 10]
    assert set(grid["stages_ms"]) >= {"advection", "forces", "projection"}
    assert grid["ms_per_step"] > 0 and data["copy_bandwidth_GBs"] > 0
    assert grid["numpy_reference"]["speedup"] > 0 and "NumPy reference" in res.stdout
    # the schema's default trace (auto) under semi-Lagrangian, said in the legend
    assert grid["velocity_trace"] == "cells" and "advection.velocity_trace: cells" in res.stdout


def test_bench_rejects_a_malformed_resolution():
    res = subprocess.run([sys.executable, "-m", "clfluid", "bench", "sim", "--resolution", "20x20x10"],
                         cwd=REPO, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "NX,NY,NZ" in res.stderr


def test_bench_deform_prints_map_warp_blend_and_the_numpy_ratio(tmp_path):
    out = tmp_path / "deform.json"
    res = subprocess.run([sys.executable, "-m", "clfluid", "bench", "deform", "--resolution", "20,16,6",
                          "--points", "8", "--repeats", "2", "--json", str(out)],
                         cwd=REPO, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "(20, 16, 6)" in res.stdout and "warp+blend" in res.stdout
    (case,) = json.loads(out.read_text())["cases"]
    assert case["grid"] == [20, 16, 6] and case["n"] == 8
    assert case["frame_ms"] > 0 and case["numpy_frame_ms"] > 0 and case["speedup"] > 0


def test_bench_deform_volume_prints_ms_per_frame_and_the_numpy_ratio(tmp_path):
    out = tmp_path / "volume.json"
    res = subprocess.run([sys.executable, "-m", "clfluid.bench.deform_volume",
                          "--resolution", "12,10,6", "--points", "8", "--lattice", "1", "--lattice", "2",
                          "--repeats", "2", "--json", str(out)],
                         cwd=REPO, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "(12, 10, 6)" in res.stdout and "ms/frame" in res.stdout and "Mcell/s" in res.stdout
    cases = json.loads(out.read_text())["cases"]
    assert [c["lattice"] for c in cases] == [1, 2]
    for c in cases:
        assert c["frame_ms"] > 0 and c["numpy_frame_ms"] > 0 and c["speedup"] > 0
    assert cases[0]["frame_rel_l1"] < 1e-4          # lattice 1 is the exact map


def test_bench_deform_times_an_interpolation_end_to_end(tmp_path, two_plumes):
    out = tmp_path / "end_to_end.json"
    res = subprocess.run([sys.executable, "-m", "clfluid", "bench", "deform", "--interpolation",
                          "experiments/interpolations/wind_smoke.yaml", "--set", f"inputs.first={two_plumes / 'calm'}",
                          "--set", f"inputs.second={two_plumes / 'windy'}", "--set", "t.kind=constant",
                          "--set", "t.value=0.5", "--repeats", "2", "--json", str(out)],
                         cwd=REPO, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert "ms per output frame, median of 2 runs" in res.stdout
    rec = json.loads(out.read_text())["interpolation"]
    assert rec["method"] == "tube" and rec["frames"] == 24 and len(rec["compute_ms_per_frame"]) == 2
    assert min(rec["compute_ms_per_frame"]) > 0 and rec["median_ms"] >= min(rec["compute_ms_per_frame"])
    assert rec["max_fold_fraction"] == 0.0        # the default deformation leaves no folded smoke


def test_print_table_aligns_titles_to_the_column_widths(capsys):
    from clfluid.bench.table import grid, print_table

    print_table((("grid (nx,ny,nz)", ">16", grid), ("n", "4d", "n"), ("ms", "7.2f", lambda r: r["s"] * 1e3)),
                [{"grid": [100, 100, 50], "n": 32, "s": 0.0123}])
    head, rule, row = capsys.readouterr().out.splitlines()
    assert head == " grid (nx,ny,nz)    n      ms" and rule == "-" * len(head)
    assert row == "  (100, 100, 50)   32   12.30" and len(row) == len(head)


@pytest.mark.parametrize("trace, advection_kernels", [
    ("faces", ("advect_u", "advect_v", "advect_w", "advect_scalars2")),
    # the scalars' launch stores the cells' midpoint velocity: no launch of its own
    ("cells", ("advect_u_cells", "advect_v_cells", "advect_w_cells", "advect_scalars2_mid")),
])
def test_bench_sim_profile_lists_every_kernel_with_its_launches(tmp_path, trace, advection_kernels):
    out = tmp_path / "bench.json"
    res = subprocess.run([sys.executable, "-m", "clfluid", "bench", "sim", "--resolution", "20,20,10",
                          "--steps", "2", "--warmup", "1", "--profile", "--velocity-trace", trace,
                          "--json", str(out)],
                         cwd=REPO, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "profile at (20, 20, 10)" in res.stdout and "blocking read-backs" in res.stdout
    data = json.loads(out.read_text())
    assert data["grids"][0]["velocity_trace"] == trace
    (prof,) = data["profiles"]
    kernels = prof["kernels"]
    # one launch a step of each advection kernel, the solver's kernels at least once
    advect = {name for name in kernels if name.startswith("advect.")}
    assert advect == {f"advect.{k}" for k in advection_kernels}, advect
    for name in sorted(advect):
        assert kernels[name]["launches_per_step"] == 1.0, name
        assert kernels[name]["ms_per_step"] > 0 and kernels[name]["bytes_per_step"] > 0, name
        assert name in res.stdout
    assert kernels["pressure.subtract_gradient"]["launches_per_step"] == 1.0
    assert 0 < prof["device_busy_ms_per_step"] <= prof["wall_ms_per_step"]
    assert prof["read_backs_per_step"] >= 1


def test_kernel_profile_records_only_while_active(rt):
    """Launches through a KernelSet are recorded inside a profile and not outside;
    read-backs are counted; the busy time is the union of the kernels' intervals."""
    import numpy as np
    import pyopencl.array as cla

    from clfluid.cl import get_runtime
    from clfluid.cl.profile import KernelProfile, read_back
    from clfluid.sim.reduce import Reducer

    prt = get_runtime(profiling=True)
    assert prt is not rt and prt is get_runtime(profiling=True)
    red = Reducer(prt, layout="group")
    a = cla.to_device(prt.queue, np.ones(5000, np.float32))
    assert red.sum(a) == 5000.0               # outside: nothing to record, works as before
    with KernelProfile() as prof:
        assert red.sum(a) == 5000.0 and red.dot(a, a) == 5000.0
        host = np.empty(4, np.float32)
        read_back(prt.queue, host, a.data)
    assert red.sum(a) == 5000.0
    stats = prof.kernels()
    # 5000 elements: the full groups, then the partial last one
    assert set(stats) == {"reduce.partial_sum", "reduce.partial_dot", "reduce.partial_sum_tail",
                          "reduce.partial_dot_tail"}
    assert all(s.launches == 1 and s.ns > 0 for s in stats.values())
    assert stats["reduce.partial_dot"].bytes == 2 * a.nbytes + red._partials[("<f4", 0)].nbytes
    assert prof.read_backs == 3
    assert 0 < prof.busy_ns() <= sum(s.ns for s in stats.values())
    with KernelProfile() as prof:          # the chunk layout (the CPU default): one launch a reduction
        assert Reducer(prt, layout="chunk").dot(a, a) == 5000.0
    assert {n: s.launches for n, s in prof.kernels().items()} == {"reduce.chunk_dot": 1}
