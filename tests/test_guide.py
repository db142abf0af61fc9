"""Guided in-betweens (kernels/guide.cl, clfluid/deform/guide.py): the blur, the resampling
and the combination against SciPy/NumPy, their invariants (a constant stays constant, the
blur keeps the sum, the result is non-negative and has the guide's mass, the detail
weight 0 ignores the in-between), the checks of a guide run, and `clfluid interpolate`
with a guide end to end."""

import json
import textwrap

import numpy as np
import pyopencl.array as cla
import pytest
from scipy import ndimage

from clfluid.config.loader import ConfigError
from clfluid.deform.guide import (DETAIL_SIGMA, EPS_FRACTION, SHARPEN_SIGMA, Guide, GuideKernels, default_weights,
                                  gaussian_weights)
from clfluid.testing import assert_close
from tests.test_interpolate_cli import SIM, clfluid, interp_config

AWKWARD_SHAPES = [(7, 13, 29), (16, 33, 24)]          # (nz, ny, nx): rows not a multiple of 8


def dev(rt, a):
    return cla.to_device(rt.queue, np.ascontiguousarray(a, dtype=np.float32))


def resampled(coarse, shape):
    """trilinear at the fine cell centres, the edge values continued (the reference)"""
    axes = [(np.arange(n) + 0.5) * (nc / n) - 0.5 for n, nc in zip(shape, coarse.shape)]
    return ndimage.map_coordinates(np.asarray(coarse, np.float64), np.meshgrid(*axes, indexing="ij"), order=1,
                                   mode="nearest")


@pytest.mark.parametrize("sigma", [SHARPEN_SIGMA, DETAIL_SIGMA, 0.64])
def test_the_weights_are_scipys_gaussian(sigma):
    delta = np.zeros(41)
    delta[20] = 1.0
    w = gaussian_weights(sigma)
    r = (w.size - 1) // 2
    assert_close(w, ndimage.gaussian_filter1d(delta, sigma)[20 - r:21 + r], atol=1e-7, name="taps")
    assert w.sum() == pytest.approx(1.0, abs=1e-6)
    with pytest.raises(ValueError, match="sigma"):
        gaussian_weights(0.0)


@pytest.mark.parametrize("shape", AWKWARD_SHAPES)
@pytest.mark.parametrize("sigma", [SHARPEN_SIGMA, DETAIL_SIGMA])
def test_the_blur_matches_scipy_keeps_the_sum_and_a_constant(rt, rng, shape, sigma):
    k = GuideKernels(rt)
    a = rng.random(shape).astype(np.float32)
    out = cla.empty(rt.queue, shape, np.float32)
    got = k.blur(dev(rt, a), sigma, out).get()
    assert_close(got, ndimage.gaussian_filter(a.astype(np.float64), sigma, mode="reflect"), atol=2e-6, name="blur")
    assert got.sum(dtype=np.float64) == pytest.approx(a.sum(dtype=np.float64), rel=1e-5)   # reflection keeps mass
    const = k.blur(dev(rt, np.full(shape, 0.75)), sigma, out).get()
    assert np.abs(const - 0.75).max() < 1e-6
    assert np.abs(got - a).max() > 0.05        # and a real field is changed


def test_a_blur_wider_than_the_grid_is_refused(rt):
    with pytest.raises(ValueError, match="sigma"):
        GuideKernels(rt).blur(dev(rt, np.ones((3, 20, 20))), 1.5, cla.empty(rt.queue, (3, 20, 20), np.float32))


def _combine(rt, coarse, shape, inbetween, a, lam, eps):
    """the device chain of Guide.apply before the mass scaling: the unsharp mask and G_d
    of the coarse field on its grid, both resampled, the in-between's blur, combined"""
    k = GuideKernels(rt)
    g = dev(rt, coarse)
    h, gd = k.blur_pair(g, (0.7, 0.5), a, *(cla.empty(rt.queue, coarse.shape, np.float32) for _ in range(2)))
    nzc, nyc, _ = coarse.shape
    _, ny, nx = shape
    tmp = [cla.empty(rt.queue, (nzc, nyc, nx), np.float32) for _ in range(2)]
    rh, rgd = k.resample_pair_xy(h, gd, shape, *tmp, *(cla.empty(rt.queue, (nzc, ny, nx), np.float32) for _ in range(2)))
    inb = dev(rt, inbetween)
    ixy = k.blur_xy(inb, 1.0, cla.empty(rt.queue, shape, np.float32))
    out = cla.empty(rt.queue, shape, np.float32)
    return k.combine(rh, rgd, inb, ixy, out, lam, eps, sigma=1.0).get(), h.get()


@pytest.mark.parametrize("shape", AWKWARD_SHAPES)
def test_the_pair_blur_gives_each_blur_bit_for_bit(rt, rng, shape):
    """blur_pair's two outputs are blur()'s of each sigma, and blur_xy its first two
    passes (blur along z of them, done in combine_guided, is blur()'s last)"""
    k = GuideKernels(rt)
    a = dev(rt, rng.random(shape).astype(np.float32))
    one, two = (cla.empty(rt.queue, shape, np.float32) for _ in range(2))
    for sigmas, s in (((SHARPEN_SIGMA, DETAIL_SIGMA), 1.8), ((1.0, 1.0), 0.5), ((1.2, 0.4), 0.0)):
        p1, p2 = k.blur_pair(a, sigmas, s, one, two)
        assert np.array_equal(p1.get(), k.blur(a, sigmas[0], cla.empty_like(a), unsharp=s).get())
        assert np.array_equal(p2.get(), k.blur(a, sigmas[1], cla.empty_like(a)).get())
    with pytest.raises(ValueError, match="sigmas"):
        k.blur_pair(a, (0.5, 1.0), 1.0, one, two)
    thin = [cla.empty(rt.queue, (3, 20, 20), np.float32) for _ in range(3)]
    with pytest.raises(ValueError, match="reaches 6 cells"):    # the second blur's reach, 3 cells, would fit
        k.blur_pair(thin[0], (1.5, 0.7), 1.0, thin[1], thin[2])
    xy = k.blur_xy(a, DETAIL_SIGMA, one).get()
    want = ndimage.gaussian_filter1d(ndimage.gaussian_filter1d(a.get().astype(np.float64), DETAIL_SIGMA, axis=2,
                                                               mode="reflect"), DETAIL_SIGMA, axis=1, mode="reflect")
    assert_close(xy, want, atol=2e-6, name="blur along x and y")


@pytest.mark.parametrize("coarse_shape,shape", [((4, 9, 13), (7, 13, 29)), ((8, 16, 12), (16, 33, 24)),
                                                ((6, 10, 40), (12, 20, 77))])
def test_the_combination_matches_numpy_and_resamples_exactly(rt, rng, coarse_shape, shape):
    coarse = rng.random(coarse_shape).astype(np.float32)
    inbetween = rng.random(shape).astype(np.float32)
    lam, eps = 0.6, 1e-3
    c64 = coarse.astype(np.float64)
    rg = resampled(coarse, shape)
    rgs = resampled(ndimage.gaussian_filter(c64, 0.7, mode="reflect"), shape)
    rgd = resampled(ndimage.gaussian_filter(c64, 0.5, mode="reflect"), shape)
    i64 = inbetween.astype(np.float64)
    ind = ndimage.gaussian_filter(i64, 1.0, mode="reflect")
    for a in (1.2, 6.0):                      # 6: a sharpening strong enough to go below 0
        got, h = _combine(rt, coarse, shape, inbetween, a, lam, eps)
        want_h = c64 + a * (c64 - ndimage.gaussian_filter(c64, 0.7, mode="reflect"))
        assert_close(h, want_h, atol=1e-5 * a, name="the unsharp mask")
        rh = resampled(want_h, shape)
        # the formula as written: R of the unsharp mask is the unsharp mask of R g (R is linear)
        assert_close(rh, rg + a * (rg - rgs), atol=1e-12, name="R h")
        raw = rh + lam * (i64 - ind) * (rgd + eps) / (ind + eps)
        assert_close(got, np.maximum(raw, 0.0), atol=5e-5 * a, rtol=1e-4, name="combined")
        assert got.min() >= 0.0
    assert (raw < -0.01).any()                # the clamp was exercised
    # a = lam = 0: the resampled guide itself; a constant guide resamples to the constant
    got0, h0 = _combine(rt, coarse, shape, inbetween, 0.0, 0.0, eps)
    assert np.array_equal(h0, coarse)
    assert_close(got0, rg, atol=2e-6, name="R g")
    const, _ = _combine(rt, np.full(coarse_shape, 0.4, np.float32), shape, inbetween, 0.0, 0.0, eps)
    assert np.abs(const - 0.4).max() < 1e-6


def test_the_mass_factor_and_the_scaling_match_numpy(rt, rng):
    k = GuideKernels(rt)
    part = rng.random(3001).astype(np.float32)
    factor = cla.empty(rt.queue, (1,), np.float32)
    k.mass_factor(dev(rt, part).data, 3001, 7.5, factor)
    assert factor.get()[0] == pytest.approx(7.5 / part.astype(np.float64).sum(), rel=1e-6)
    k.mass_factor(dev(rt, np.zeros(8)).data, 8, 7.5, factor)     # nothing to scale: 1
    assert factor.get()[0] == 1.0
    a = rng.random((7, 13, 29)).astype(np.float32)
    factor.set(np.array([0.3], np.float32))
    out = k.scale_into(dev(rt, a), cla.empty(rt.queue, a.shape, np.float32), factor).get()
    assert np.array_equal(out, np.float32(0.3) * a)


@pytest.mark.parametrize("coarseness,a,lam", [(0.5625, 1.0125, 0.5625), (1.0, 1.8, 1.0), (1.5, 2.7, 1.0)])
def test_the_default_weights_follow_the_coarseness(coarseness, a, lam):
    assert default_weights(coarseness) == pytest.approx((a, lam))
    assert default_weights(coarseness, sharpen=0.3, detail=0.0) == (0.3, 0.0)


# --- a guide run ---------------------------------------------------------------------------

GUIDE_SIM = SIM.replace("resolution: [24, 24, 8], cell_size: 0.04", "resolution: [12, 12, 4], cell_size: 0.08") \
               .replace("dt: 0.04, steps: 24", "dt: 0.08, steps: 12").replace("cell: [8, 8, 4]", "cell: [4, 4, 2]")


@pytest.fixture(scope="module")
def plumes_and_guide(tmp_path_factory):
    """calm (0) and windy (0.6 m/s) on (24, 24, 8), the guide (0.3 m/s) on (12, 12, 4) over the same box"""
    root = tmp_path_factory.mktemp("guided")
    for name, wind, text in (("calm", 0.0, SIM), ("windy", 0.6, SIM), ("guide", 0.3, GUIDE_SIM),
                             ("fine_guide", 0.3, SIM)):
        cfg = root / f"{name}.yaml"
        cfg.write_text(textwrap.dedent(text.format(name=name, wind=wind)))
        res = clfluid("simulate", str(cfg), "--out", str(root / name), "--no-progress")
        assert res.returncode == 0, res.stderr
    return root


def test_the_guided_frame_has_the_guides_mass_and_follows_the_formula(rt, rng, plumes_and_guide):
    root = plumes_and_guide
    shape = (8, 24, 24)
    g = Guide(root / "guide", rt, shape, 0.04)
    assert g.coarseness == pytest.approx(1.0) and (g.sharpen, g.detail) == pytest.approx((1.8, 1.0))
    inbetween = (rng.random(shape) * 0.5).astype(np.float32)
    time = 0.6                                   # between the guide's frames 6 (0.56 s) and 7 (0.64 s)
    coarse = g.frame_at(time).astype(np.float64)
    from clfluid.io.run_folder import RunFolder

    frames = RunFolder(root / "guide")
    f6, f7 = (frames.density(i).astype(np.float64) for i in (6, 7))
    assert_close(coarse, 0.5 * f6 + 0.5 * f7, atol=1e-6, name="the guide between two frames")
    out = g.apply(time, dev(rt, inbetween)).get()
    ss, sd = g.sigmas
    assert (ss, sd) == pytest.approx((SHARPEN_SIGMA / 2, DETAIL_SIGMA / 2))
    rg = resampled(coarse, shape)
    rgs = resampled(ndimage.gaussian_filter(coarse, ss, mode="reflect"), shape)
    rgd = resampled(ndimage.gaussian_filter(coarse, sd, mode="reflect"), shape)
    ind = ndimage.gaussian_filter(inbetween.astype(np.float64), DETAIL_SIGMA, mode="reflect")
    eps = EPS_FRACTION * coarse.max()
    want = np.maximum(rg + 1.8 * (rg - rgs) + 1.0 * (inbetween - ind) * (rgd + eps) / (ind + eps), 0.0)
    want *= coarse.sum() * 8.0 / want.sum()
    assert_close(out, want, atol=1e-5 * want.max(), rtol=1e-4, name="guided")
    assert out.min() >= 0.0
    assert out.sum(dtype=np.float64) * 0.04 ** 3 == pytest.approx(coarse.sum() * 0.08 ** 3, rel=1e-5)
    # times before the first frame and after the last take those frames
    assert np.array_equal(g.frame_at(0.0), frames.density(0)) and np.array_equal(g.frame_at(99.0), frames.density(11))


def test_without_detail_the_inbetween_does_not_matter_and_with_it_it_does(rt, rng, plumes_and_guide):
    shape = (8, 24, 24)
    a, b = (rng.random(shape).astype(np.float32) for _ in range(2))
    plain = Guide(plumes_and_guide / "guide", rt, shape, 0.04, detail=0.0)
    assert np.array_equal(plain.apply(0.6, dev(rt, a)).get(), plain.apply(0.6, dev(rt, b)).get())
    detailed = Guide(plumes_and_guide / "guide", rt, shape, 0.04)
    assert np.abs(detailed.apply(0.6, dev(rt, a)).get() - detailed.apply(0.6, dev(rt, b)).get()).max() > 1e-3


@pytest.mark.parametrize("threaded", [True, False], ids=["thread", "serial"])
def test_prefetched_guide_frames_give_the_frames_read_on_demand(rt, rng, plumes_and_guide, threaded):
    """The frame loop reads the guide's frames ahead (Guide.prefetch); the guided frames are
    those of reading each on demand, bit for bit, also for a time the reader does not have next."""
    shape = (8, 24, 24)
    fields = [rng.random(shape).astype(np.float32) for _ in range(3)]
    times = [0.6, 0.64, 0.3]
    plain = Guide(plumes_and_guide / "guide", rt, shape, 0.04)
    want = [plain.apply(t, dev(rt, f)).get() for t, f in zip(times, fields)]
    ahead = Guide(plumes_and_guide / "guide", rt, shape, 0.04)
    ahead.prefetch(times, threaded=threaded)
    try:
        got = [ahead.apply(t, dev(rt, f)).get() for t, f in zip(times[:2], fields[:2])]
        got.append(ahead.apply(0.3, dev(rt, fields[2])).get())
        off_plan = ahead.apply(0.1, dev(rt, fields[0])).get()       # not the reader's next: read on demand
    finally:
        ahead.close()
    for w, g in zip(want, got):
        assert np.array_equal(w, g)
    assert np.array_equal(off_plan, plain.apply(0.1, dev(rt, fields[0])).get())
    assert ahead.read_s > 0.0
    if not threaded:        # every read ran inside apply's wait, and counts as the wait's
        assert ahead.wait_s >= ahead.read_s


def test_a_guide_that_does_not_fit_is_refused_naming_the_key(rt, plumes_and_guide, tmp_path):
    root = plumes_and_guide
    with pytest.raises(ConfigError, match=r"inputs\.guide.*coarser"):
        Guide(root / "fine_guide", rt, (8, 24, 24), 0.04)
    with pytest.raises(ConfigError, match=r"inputs\.guide.*box"):
        Guide(root / "guide", rt, (8, 24, 30), 0.04)
    with pytest.raises(ConfigError, match=r"inputs\.guide.*not a run folder"):
        Guide(tmp_path, rt, (8, 24, 24), 0.04)
    # inputs barely finer than the guide: the sharpening blur, 1.5 of their cells, reaches 6 of the guide's
    with pytest.raises(ConfigError, match=r"inputs\.guide.*\(12, 12, 4\) is too thin.*at least 7 cells"):
        Guide(root / "guide", rt, (4, 12, 12), 0.0799)


def test_clfluid_interpolate_with_a_guide(plumes_and_guide, tmp_path):
    """The guided run names its guide and weights in run.json, differs from the unguided
    run, and keeps the guide's mass in every frame; a bad guide is refused before
    anything is written."""
    root = plumes_and_guide
    cfg = interp_config(root)
    plain, guided = tmp_path / "plain", tmp_path / "guided"
    res = clfluid("interpolate", str(cfg), "--out", str(plain), "--no-progress")
    assert res.returncode == 0, res.stderr
    res = clfluid("interpolate", str(cfg), "--set", f"inputs.guide={root / 'guide'}", "--out", str(guided),
                  "--no-progress")
    assert res.returncode == 0, res.stderr
    rec = json.loads((guided / "run.json").read_text())
    assert rec["guide"]["resolution"] == [12, 12, 4] and rec["guide"]["sharpen"] == pytest.approx(1.8)
    assert rec["config"]["inputs"]["guide"] == str(root / "guide")
    assert "guide" not in json.loads((plain / "run.json").read_text())
    from clfluid.io.run_folder import RunFolder

    p, g, gd = RunFolder(plain), RunFolder(guided), RunFolder(root / "guide")
    assert len(p) == len(g) == 24
    for k in (5, 15, 23):
        assert np.abs(p.density(k) - g.density(k)).max() > 1e-3
    # each frame has the guide's mass at its time: output frame k (at (k + 1) 0.04 s) is guide
    # frame (k - 1) / 2 (at (i + 1) 0.08 s), for odd k a whole frame
    for k in (1, 11, 23):
        assert g.density(k).sum(dtype=np.float64) * 0.04 ** 3 == pytest.approx(
            gd.density((k - 1) // 2).sum(dtype=np.float64) * 0.08 ** 3, rel=1e-5)
    bad = tmp_path / "bad"
    res = clfluid("interpolate", str(cfg), "--set", f"inputs.guide={root / 'fine_guide'}", "--out", str(bad),
                  "--no-progress")
    assert res.returncode != 0 and "inputs.guide" in res.stderr and "coarser" in res.stderr
    assert not bad.exists()


# --- the guide simulated for the user (--guide-grid) -----------------------------------------

def test_configs_blend_numbers_keep_equal_values_and_refuse_the_rest():
    from clfluid.deform.guide_run import blend_configs

    a = {"wind": {"kind": "constant", "value": 0.0}, "centre": [0.1, 0.2], "steps": 10, "name": "x"}
    b = {"wind": {"kind": "constant", "value": 0.6}, "centre": [0.3, 0.2], "steps": 10, "name": "x"}
    got = blend_configs([a, b], [0.75, 0.25])
    assert got == {"wind": {"kind": "constant", "value": pytest.approx(0.15)}, "centre": [pytest.approx(0.15), 0.2],
                   "steps": 10, "name": "x"}
    with pytest.raises(ConfigError, match=r"wind\.kind.*'constant', 'ramp'"):
        blend_configs([a, {**b, "wind": {"kind": "ramp", "value": 0.6}}], [0.5, 0.5])


def test_the_guide_simulation_is_the_target_parameter_on_the_coarser_grid(plumes_and_guide):
    from clfluid.config.interpolation import load_interpolation_config
    from clfluid.deform.guide_run import guide_simulation

    root = plumes_and_guide
    cfg = load_interpolation_config(interp_config(root), ["t={kind: constant, value: 0.25}"])
    sim = guide_simulation(cfg, (12, 12, 4))
    assert sim.wind.strength.kind == "constant" and sim.wind.strength.value == pytest.approx(0.15)
    assert sim.grid.resolution == (12, 12, 4) and sim.grid.cell_size == pytest.approx(0.08)
    # the same 0.96 s, the time step scaled with the cells; the probe cell moved with them
    assert (sim.time.steps, sim.time.dt, sim.time.save_every) == (12, pytest.approx(0.08), 1)
    assert sim.probe.cell == (4, 4, 2) and sim.sources == load_sim(root / "calm").sources
    with pytest.raises(ConfigError, match=r"--guide-grid.*proportions.*\(24, 24, 8\).*got \(12, 12, 5\).*e\.g\. 12, 12, 4"):
        guide_simulation(cfg, (12, 12, 5))
    # proportions kept to within half a cell, as a guide is accepted when it is read: 5 cells of
    # 0.96 / 14 m cover the 0.32 m depth to 0.023 m; 4 cells miss it by 0.046, and the grid
    # suggested instead is one that passes
    assert guide_simulation(cfg, (14, 14, 5)).grid.cell_size == pytest.approx(0.96 / 14)
    with pytest.raises(ConfigError, match=r"got \(14, 14, 4\) \(e\.g\. 14, 14, 5\)"):
        guide_simulation(cfg, (14, 14, 4))
    with pytest.raises(ConfigError, match=r"--guide-grid.*coarser"):
        guide_simulation(cfg, (48, 48, 16))
    ramp = load_interpolation_config(interp_config(root), ["t={kind: ramp}"])
    with pytest.raises(ConfigError, match=r"'t'.*constant t"):
        guide_simulation(ramp, (12, 12, 4))


def load_sim(folder):
    from clfluid.config.loader import drop_unread
    from clfluid.config.simulation import SimulationConfig, simulation_config_from_dict
    from clfluid.io.run_folder import RunFolder

    return simulation_config_from_dict(drop_unread(SimulationConfig, RunFolder(folder).record["config"]))


def test_clfluid_interpolate_guide_grid_simulates_the_guide_once(plumes_and_guide, tmp_path):
    root = plumes_and_guide
    cfg = interp_config(root)
    out = tmp_path / "guided"
    res = clfluid("interpolate", str(cfg), "--guide-grid", "12,12,4", "--out", str(out), "--no-progress")
    assert res.returncode == 0, res.stderr
    guide = tmp_path / "guided-guide"
    rec = json.loads((out / "run.json").read_text())
    sim = json.loads((guide / "run.json").read_text())
    assert rec["guide"]["dir"] == str(guide) and rec["guide"]["resolution"] == [12, 12, 4]
    assert rec["guide"]["simulation_compute_s"] == sim["timings"]["simulate_s"] > 0
    assert sim["config"]["wind"]["strength"]["value"] == pytest.approx(0.3)
    # the same guide again: kept as it is (its run.json untouched), the interpolation replaced
    before = (guide / "run.json").stat().st_mtime_ns
    res = clfluid("interpolate", str(cfg), "--guide-grid", "12,12,4", "--out", str(out), "--no-progress",
                  "--overwrite")
    assert res.returncode == 0, res.stderr
    assert (guide / "run.json").stat().st_mtime_ns == before
    bad = clfluid("interpolate", str(cfg), "--guide-grid", "12,x,4", "--out", str(tmp_path / "bad"))
    assert bad.returncode != 0 and "--guide-grid" in bad.stderr and "NX,NY,NZ" in bad.stderr


@pytest.mark.parametrize("form", ["members", "volume"])
def test_a_guide_works_with_members_and_in_volume_space(plumes_and_guide, tmp_path, form):
    """The guide step runs on the deformed result, whatever made it: members with weights
    and the 3D tube map get the guide's mass in every frame too."""
    root = plumes_and_guide
    if form == "members":
        extra = {"inputs": f"{{members: [{{run: {root / 'calm'}, weight: 0.5}}, {{run: {root / 'windy'}, weight: 0.5}}],"
                           f" guide: {root / 'guide'}}}"}
    else:
        extra = {"inputs": f"{{first: {root / 'calm'}, second: {root / 'windy'}, guide: {root / 'guide'}}}",
                 "deformation": "{space: volume}"}
    out = tmp_path / form
    res = clfluid("interpolate", str(interp_config(root, **extra)), "--out", str(out), "--no-progress")
    assert res.returncode == 0, res.stderr
    from clfluid.io.run_folder import RunFolder

    g, gd = RunFolder(out), RunFolder(root / "guide")
    assert json.loads((out / "run.json").read_text())["guide"]["resolution"] == [12, 12, 4]
    for k in (1, 11, 23):
        assert g.density(k).sum(dtype=np.float64) * 0.04 ** 3 == pytest.approx(
            gd.density((k - 1) // 2).sum(dtype=np.float64) * 0.08 ** 3, rel=1e-5)
