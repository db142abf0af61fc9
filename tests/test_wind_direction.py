"""The horizontal wind direction of force mode (``wind.direction: [dx, dz]``):
kernels/forces.cl ``wind`` + ``wind_z`` against clfluid.reference.forces, the default
(+x) path unchanged bit for bit, and a depth wind that carries the smoke along z."""

import numpy as np
import pyopencl.array as cla
import pytest

from clfluid.config.loader import ConfigError
from clfluid.reference import forces as ref
from clfluid.sim.forces import Forces
from clfluid.sim.grid import Boundaries, Grid
from clfluid.testing import assert_close, random_field
from tests.conftest import AWKWARD
from tests.test_simulation import plume, run_steps

H = 0.05


def _dev(rt, *arrays):
    return [cla.to_device(rt.queue, np.ascontiguousarray(a, np.float32)) for a in arrays]


@pytest.mark.parametrize("res", AWKWARD)
@pytest.mark.parametrize("direction,y_range", [((0.5, 0.87), None), ((-1.0, -2.0), (2.5, 6.2)), ((0.0, 3.0), None)])
def test_wind_direction_matches_reference(rt, rng, res, direction, y_range):
    g = Grid(*res, h=H)
    flags = (rng.random(g.shape) < 0.1).astype(np.uint8)
    u, w = random_field(rng, g.u_shape), random_field(rng, g.w_shape)
    ud, wd = _dev(rt, u, w)
    Forces(rt, g, Boundaries(), flags).wind(ud, acceleration=1.5, dt=0.04, y_range=y_range,
                                           direction=direction, w=wd)
    eu, ew = ref.wind_direction(u, w, acceleration=1.5, dt=0.04, direction=direction,
                                y_range=y_range, flags=flags)
    assert_close(ud.get(), eu, name="u")
    assert_close(wd.get(), ew, name="w")
    # the depth component really acts (and only on interior z-faces)
    assert np.any(wd.get() != w.astype(np.float32))
    assert np.array_equal(wd.get()[[0, -1]], w.astype(np.float32)[[0, -1]])


def test_default_direction_is_the_x_wind_bit_for_bit(rt, rng):
    g = Grid(13, 11, 7, h=H)
    flags = (rng.random(g.shape) < 0.1).astype(np.uint8)
    u, w = random_field(rng, g.u_shape), random_field(rng, g.w_shape)
    f = Forces(rt, g, Boundaries(), flags)
    a, wa = _dev(rt, u, w)
    f.wind(a, acceleration=1.3, dt=0.04, w=wa)                    # default direction
    b, = _dev(rt, u)
    # the launch the wrapper made before directions existed: du = dt * acceleration
    f.k.wind(rt.queue, (g.nx - 1, g.ny, g.nz), None, b.data, f.flags.data, g.nx, g.ny, g.nz, 0,
             np.float32(0.04 * 1.3))
    assert np.array_equal(a.get(), b.get())
    assert np.array_equal(wa.get(), w.astype(np.float32))          # no z-face touched


def test_direction_is_validated(rt):
    g = Grid(13, 11, 7, h=H)
    f = Forces(rt, g, Boundaries())
    u = cla.zeros(rt.queue, g.u_shape, np.float32)
    with pytest.raises(ValueError, match="direction"):
        f.wind(u, acceleration=1.0, dt=0.1, direction=(0.0, 0.0))
    with pytest.raises(ValueError, match="direction"):
        f.wind(u, acceleration=1.0, dt=0.1, direction=(1.0,))
    with pytest.raises(ValueError, match="w: expected"):
        f.wind(u, acceleration=1.0, dt=0.1, direction=(0.0, 1.0))
    with pytest.raises(ConfigError, match="direction"):
        plume(wind__direction=[0.0, 0.0])
    with pytest.raises(ConfigError, match="direction"):
        plume(wind__mode="inflow", wind__direction=[0.5, 0.5])
    assert plume().wind.direction == (1.0, 0.0)


def _z_centroid(d):
    z = np.arange(d.shape[0]) + 0.5
    return float(np.sum(d.sum(axis=(1, 2)) * z) / d.sum())


def test_depth_wind_carries_smoke_along_z(rt):
    """A wind towards -z (the camera) moves the plume's centroid towards z = 0, one
    towards +z away from it, and the default +x wind leaves the depth centroid where
    the symmetric plume has it (the grid's mid-depth)."""
    res = (16, 24, 16)
    open_z = {"xlo": "open", "xhi": "open", "ylo": "wall", "yhi": "open", "zlo": "open", "zhi": "open"}
    wind = {"mode": "force", "strength": {"kind": "constant", "value": 1.5}}
    cz = {}
    for name, direction in [("x", [1.0, 0.0]), ("toward", [0.0, -1.0]), ("away", [0.0, 1.0])]:
        cfg = plume(res, steps=12, boundaries=open_z, wind={**wind, "direction": direction})
        cz[name] = _z_centroid(run_steps(rt, cfg, 12).density.get())
    mid = res[2] / 2
    assert abs(cz["x"] - mid) < 0.2, cz
    assert cz["toward"] < mid - 1.0, cz
    assert cz["away"] > mid + 1.0, cz
    assert abs((mid - cz["toward"]) - (cz["away"] - mid)) < 0.3, cz     # mirror images


REPO = __import__("pathlib").Path(__file__).resolve().parents[1]


def test_depth_configs_load_and_depth_quick_bends_towards_the_camera(tmp_path):
    import subprocess
    import sys

    from clfluid.config.simulation import load_simulation_config
    from clfluid.io.frames import list_frames, read_frame

    for name in ("depth_wind", "depth_quick"):
        cfg = load_simulation_config(REPO / "experiments" / "simulations" / f"{name}.yaml")
        assert cfg.wind.mode == "force" and cfg.wind.direction[1] < 0
        assert cfg.boundaries.zlo == "open"
    assert load_simulation_config(REPO / "experiments" / "simulations" / "depth_wind.yaml").grid.resolution == (100, 100, 50)
    out = tmp_path / "run"
    res = subprocess.run([sys.executable, "-m", "clfluid", "simulate",
                          str(REPO / "experiments" / "simulations" / "depth_quick.yaml"), "--out", str(out),
                          "--no-progress", "--set", "grid.resolution=[24,24,12]", "--set", "grid.cell_size=0.04",
                          "--set", "time.dt=0.08", "--set", "time.steps=40"],
                         cwd=REPO, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    d = read_frame(list_frames(out)[-1]).density
    assert _z_centroid(np.maximum(d, 0)) < 12 / 2 - 1.0       # drifted towards z = 0


def test_depth_inbetween_check_beats_the_cross_fade(tmp_path):
    """experiments/checks/depth_inbetween.py on a tiny grid: at the last frame the volume
    tube in-between is at least 2x closer (3D relative L1) to the half-wind simulation
    than the cross-fade, and closer than the same tube with the depth ignored."""
    import json
    import subprocess
    import sys

    res = subprocess.run([sys.executable, str(REPO / "experiments" / "checks" / "depth_inbetween.py"),
                          "--out", str(tmp_path), "--set", "grid.resolution=[24,24,12]",
                          "--set", "grid.cell_size=0.04", "--set", "time.dt=0.08", "--set", "time.steps=45",
                          "--frames", "44"],
                         cwd=REPO, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    (row,) = json.loads((tmp_path / "results.json").read_text())["frames"]
    assert row["volume_tube"] < 0.5 * row["cross_fade"], row
    assert row["volume_tube"] < row["tube_without_depth"], row
