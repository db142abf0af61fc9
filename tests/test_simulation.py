"""End-to-end simulator behaviour on small grids: symmetry, wind, conservation,
determinism, resume, non-finite detection."""

import numpy as np
import pytest

from clfluid.config.simulation import simulation_config_from_dict
from clfluid.io.frames import list_frames, read_frame
from clfluid.sim.runner import run_simulation
from clfluid.sim.simulation import NonFiniteFieldError, Simulation


def plume(res=(24, 32, 12), steps=20, **over):
    nx, ny, nz = res
    h = 1.0 / nx
    data = {
        "grid": {"resolution": list(res), "cell_size": h},
        "time": {"dt": 0.04, "steps": steps},
        "boundaries": {"xlo": "wall", "xhi": "wall", "ylo": "wall", "yhi": "open", "zlo": "wall", "zhi": "wall"},
        "fluid": {"buoyancy_beta": 2.0, "vorticity_epsilon": 0.2},
        "sources": [{"shape": "sphere", "centre": [nx * h / 2, 0.15, nz * h / 2], "radius": 0.1,
                     "density_rate": 4.0, "temperature": 1.0}],
        "pressure": {"tolerance": 1e-5, "max_iterations": 200},
    }
    for key, value in over.items():
        node = data
        parts = key.split("__")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return simulation_config_from_dict(data, "test")


def run_steps(rt, cfg, n):
    sim = Simulation(cfg, rt)
    for _ in range(n):
        sim.step()
    return sim


def centroid_x(d):
    x = np.arange(d.shape[2]) + 0.5
    return float((d.sum(axis=(0, 1)) * x).sum() / d.sum())


def test_centred_plume_without_wind_is_mirror_symmetric_in_x(rt):
    sim = run_steps(rt, plume(), 20)
    d = sim.density.get()
    assert d.max() > 0.1, "the source injected nothing"
    asym = np.abs(d - d[:, :, ::-1]).max() / d.max()
    assert asym < 1e-3, f"relative x-asymmetry {asym:.2e}"
    assert sim.v.get().max() > 0.05, "buoyancy did not lift the plume"


def test_stronger_wind_moves_the_plume_further_downwind(rt):
    cx = []
    for strength in (0.0, 0.5, 1.5):
        cfg = plume(boundaries__xhi="open", wind__strength={"kind": "constant", "value": strength})
        cx.append(centroid_x(run_steps(rt, cfg, 20).density.get()))
    assert cx[0] < cx[1] < cx[2], f"density centroids x = {cx}"
    assert cx[2] - cx[0] > 1.0, f"strong wind moved the plume only {cx[2] - cx[0]:.2f} cells"


def test_inflow_wind_also_moves_the_plume_downwind(rt):
    calm = centroid_x(run_steps(rt, plume(boundaries__xhi="open"), 15).density.get())
    cfg = plume(boundaries__xhi="open", wind__mode="inflow", wind__strength={"kind": "constant", "value": 0.5})
    sim = run_steps(rt, cfg, 15)
    assert centroid_x(sim.density.get()) > calm + 1.0
    assert np.allclose(sim.u.get()[:, :, 0], 0.5), "the inflow face does not carry the wind speed"


def test_closed_box_without_source_keeps_its_total_density(rt):
    cfg = plume(boundaries__yhi="wall", sources=[])
    sim = Simulation(cfg, rt)
    g = sim.grid
    z, y, x = np.meshgrid(*(np.arange(n) + 0.5 for n in g.shape), indexing="ij")
    blob = np.exp(-((x - 12) ** 2 + (y - 8) ** 2 + (z - 6) ** 2) / 10.0).astype(np.float32)
    sim.density.set(blob)
    sim.temperature.set(blob)          # hot blob: it rises and stirs the box
    total0 = float(blob.sum())
    for _ in range(20):
        sim.step()
    d = sim.density.get()
    assert np.abs(d - blob).max() > 0.05, "nothing moved"
    # Semi-Lagrangian advection is not conservative: trilinear resampling loses about
    # 0.2 % of the mass per step in this stirred box (3.4 % measured over 20 steps), so the
    # stated bound is 5 %. A leak through the walls or a broken projection loses far more.
    assert abs(d.sum() - total0) / total0 < 0.05


def test_projection_leaves_the_velocity_divergence_free(rt):
    sim = run_steps(rt, plume(), 10)
    div = sim.solver.max_divergence(sim.u, sim.v, sim.w)
    vmax = float(np.abs(sim.v.get()).max())
    assert div < 1e-3 * vmax, f"max|div| {div:.2e} for max|v| {vmax:.2e}"


def test_moving_source_leaves_a_trail_along_its_motion(rt):
    nx = 32
    cfg = plume(res=(nx, 24, 12), boundaries__xhi="open",
                sources=[{"shape": "sphere", "centre": [0.25, 0.15, 6 / nx], "radius": 0.08,
                          "density_rate": 4.0, "temperature": 1.0, "moving_velocity": [0.5, 0.0, 0.0]}])
    sim = run_steps(rt, cfg, 20)
    # after 0.8 s at 0.5 m/s the chimney is at x = 0.65 m = 20.8 cells; the smoke trails behind it
    d = sim.density.get()
    cx = centroid_x(d)
    assert 0.25 * nx < cx < 0.65 * nx
    assert d[:, :, int(0.6 * nx):].sum() > 0.05 * d.sum()


def test_non_finite_field_stops_naming_the_step_and_field(rt):
    sim = Simulation(plume(), rt)
    t = sim.temperature.get()
    t[3, 4, 5] = np.nan
    sim.temperature.set(t)
    with pytest.raises(NonFiniteFieldError, match=r"step 1 .*field '(temperature|density|u|v|w)'"):
        sim.step()


def _frames(run_dir):
    return [read_frame(p).density for p in list_frames(run_dir)]


def test_two_runs_give_bit_identical_frames(rt, tmp_path):
    cfg = plume(steps=6)
    run_simulation(cfg, tmp_path / "a", rt, progress=False)
    run_simulation(cfg, tmp_path / "b", rt, progress=False)
    a, b = _frames(tmp_path / "a"), _frames(tmp_path / "b")
    assert len(a) == 6 and a[-1].max() > 0
    for fa, fb in zip(a, b):
        np.testing.assert_array_equal(fa, fb)


def test_the_warm_up_is_timed_apart_and_changes_no_frame(rt, tmp_path):
    cfg = plume(steps=5)
    warm = run_simulation(cfg, tmp_path / "warm", rt, progress=False)
    cold = run_simulation(cfg, tmp_path / "none", rt, progress=False, warm_up_steps=0)
    for fa, fb in zip(_frames(tmp_path / "warm"), _frames(tmp_path / "none"), strict=True):
        np.testing.assert_array_equal(fa, fb)
    assert warm["probe"]["speed_m_s"] == cold["probe"]["speed_m_s"]
    assert len(warm["timings"]["step_ms"]) == 5            # the throwaway steps are not in the record
    assert warm["timings"]["compile_s"] > 0 and cold["timings"]["compile_s"] == 0.0
    assert 0.0 <= warm["timings"]["kernel_build_s"] <= warm["timings"]["compile_s"]


def test_the_progress_bar_is_named_after_the_run_folder(rt, tmp_path, capsys):
    run_simulation(plume(steps=2), tmp_path / "calm", rt, progress=True)
    err = capsys.readouterr().err
    assert "simulate calm: compiling OpenCL kernels (first run of a grid size only" in err
    assert "simulate calm:" in err.replace("\r", "\n").splitlines()[-1]


def test_resume_after_interruption_gives_the_same_frames(rt, tmp_path):
    cfg = plume(steps=8, output={"checkpoint_every": 3})
    whole = run_simulation(cfg, tmp_path / "whole", rt, progress=False)
    part = run_simulation(cfg, tmp_path / "part", rt, progress=False, max_steps=5)
    assert part["status"] == "interrupted" and len(list_frames(tmp_path / "part")) == 5
    rest = run_simulation(cfg, tmp_path / "part", rt, progress=False, resume=True)
    assert rest["status"] == "complete" and rest["steps_done"] == 8
    for fa, fb in zip(_frames(tmp_path / "whole"), _frames(tmp_path / "part"), strict=True):
        np.testing.assert_array_equal(fa, fb)
    assert rest["probe"]["speed_m_s"] == whole["probe"]["speed_m_s"]
    assert rest["solver"]["iterations"] == whole["solver"]["iterations"]
    assert not (tmp_path / "part" / "checkpoint.npz").exists()


def test_cfl_limit_splits_fast_steps_into_substeps(rt):
    fast = plume(boundaries__xhi="open", wind__mode="inflow", wind__strength={"kind": "constant", "value": 2.0},
                 time={"dt": 0.04, "steps": 6, "cfl": 1.0})
    sim = run_steps(rt, fast, 6)
    # 2 m/s * 0.04 s / (1/24 m) = 1.9 cells per step > cfl = 1: at least 2 sub-steps
    assert max(r.substeps for r in sim.records) >= 2
    assert sim.time == pytest.approx(6 * 0.04)
    calm = run_steps(rt, plume(time={"dt": 0.04, "steps": 3, "cfl": 5.0}), 3)
    assert all(r.substeps == 1 for r in calm.records)


def test_obstacle_stays_smoke_free_and_no_flow_crosses_it(rt):
    # a solid slab in the plume's path: x in [8, 16) cells, y in [8, 10), z in [1, 11)
    h = 1.0 / 24
    cfg = plume(obstacles=[{"centre": [12 * h, 9 * h, 6 * h], "half_size": [4 * h, 1 * h, 5 * h]}])
    sim = run_steps(rt, cfg, 20)
    solid = sim.flags_host.astype(bool)
    assert solid.sum() == 8 * 2 * 10
    d, u, v = sim.density.get(), sim.u.get(), sim.v.get()
    assert d.max() > 0.1 and d[solid].max() == 0.0
    # the slab's bottom and top faces carry no vertical flow; its side faces no horizontal flow
    assert np.abs(v[1:11, 8, 8:16]).max() == 0.0 and np.abs(v[1:11, 10, 8:16]).max() == 0.0
    assert np.abs(u[1:11, 8:10, 8]).max() == 0.0 and np.abs(u[1:11, 8:10, 16]).max() == 0.0
    # the plume is deflected: under the slab the smoke spreads sideways, unlike a free plume
    free = run_steps(rt, plume(), 20).density.get()
    assert d[:, 6:8, 8:16].sum() > 1.5 * free[:, 6:8, 8:16].sum()
    assert sim.solver.max_divergence(sim.u, sim.v, sim.w) < 1e-3 * np.abs(v).max()
