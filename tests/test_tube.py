"""kernels/tube.cl (view-plane tube deformation) and warp.cl's weighted blend, against
clfluid.reference.tube / reference.mls / reference.warp, with the map's invariants."""

import numpy as np
import pyopencl.array as cla
import pytest

from clfluid.deform.tube import (
    TubeDeform,
    far_handles,
    fold_fraction,
    frame_geometry,
    pack_stations,
)
from clfluid.deform.warp import SliceWarp, cell_centres
from clfluid.reference import mls as ref_mls
from clfluid.reference import tube as ref
from clfluid.reference import warp as ref_warp
from clfluid.testing import assert_close, random_field


def _dev(rt, a):
    return cla.to_device(rt.queue, np.ascontiguousarray(a))


def _curve(nx, ny, bend, m=None, x0=0.3, tilt=0.0):
    """A plume-like curve from near the floor upward, bent sideways by ``bend`` (cells)."""
    m = m or max(int(0.8 * ny), 4)
    s = np.linspace(0.0, 1.0, m)
    return np.stack([x0 * nx + bend * s ** 2 + tilt * s * nx, 0.1 * ny + 0.75 * ny * s], axis=1)


def _near_tie(x, r, tol=0.05):
    """Points where two separate parts of the curve (two local minima of the distance
    along it) are within ``tol`` cells as near: there the foot may switch branches
    under float32 rounding, and the map jumps."""
    d = []
    for k in range(len(r) - 1):
        e = r[k + 1] - r[k]
        u = np.clip(((x - r[k]) @ e) / (e @ e), 0.0, 1.0)
        d.append(np.linalg.norm(x - (r[k] + u[:, None] * e), axis=1))
    d = np.array(d)
    pad = np.pad(d, ((1, 1), (0, 0)), constant_values=np.inf)
    local = (d <= pad[:-2]) & (d <= pad[2:])
    best = d.min(axis=0)
    first = np.argmin(d, axis=0)
    other = local & (np.arange(len(d))[:, None] != first[None, :])
    # a plateau of equal minima next to the best one is the same branch
    other &= np.abs(np.arange(len(d))[:, None] - first[None, :]) > 1
    second = np.where(other, d, np.inf).min(axis=0)
    return (second - best) < tol


@pytest.fixture(scope="module")
def td_factory(rt):
    cache = {}

    def get(shape):
        if shape not in cache:
            cache[shape] = TubeDeform(rt, shape)
        return cache[shape]
    return get


@pytest.mark.parametrize("nx, ny", [(13, 11), (33, 17), (64, 80)])
def test_tube_maps_match_reference(rt, td_factory, nx, ny):
    td = td_factory((3, ny, nx))
    p = _curve(nx, ny, 0.0)
    q = _curve(nx, ny, 0.5 * nx)
    w1, w2 = np.full(len(p), 1.5), np.linspace(1.0, 3.0, len(p))
    g = frame_geometry(p, q, w1, w2, 0.4, falloff=(3.0, 6.0))
    map1, map2 = td.maps(g.stations, g.handles)
    got1, got2 = map1.get(), map2.get()
    pts = ref.cell_centres((ny, nx))
    st = g.stations.astype(np.float64)
    h = g.handles.astype(np.float64)
    hr, h1, h2 = np.split(h, 3)
    tie = _near_tie(pts, st[:, 0:2])
    assert tie.mean() < 0.05, "the test curves should leave most cells away from a tie"
    for got, off, sc, hh in ((got1, 2, 12, h1), (got2, 4, 13, h2)):
        far = ref_mls.mls(pts, hr, hh, "rigid")
        exp = ref.tube_map(pts, st[:, 0:2], st[:, off:off + 2], scale=st[:, sc], inner=st[:, 14],
                           outer=st[:, 15], far=far).reshape(ny, nx, 2)
        keep = ~tie.reshape(ny, nx)
        assert_close(got[keep], exp[keep], atol=2e-3, rtol=1e-4, name="tube map")
    assert np.abs(got2 - cell_centres(nx, ny)).max() > 1.0, "a real bend moves cells"


def test_identity_curves_leave_the_field_unchanged_and_a_bend_changes_it(rt, rng, td_factory):
    nx, ny, nz = 33, 40, 9
    td = td_factory((nz, ny, nx))
    c = _curve(nx, ny, 4.0)
    w = np.full(len(c), 2.0)
    d = _dev(rt, random_field(rng, (nz, ny, nx), 0.0, 1.0))
    g = frame_geometry(c, c, w, w, 0.5)
    m1, m2 = td.maps(g.stations, g.handles)
    assert_close(m1.get(), cell_centres(nx, ny), atol=2e-4, name="identity map1")
    assert_close(m2.get(), cell_centres(nx, ny), atol=2e-4, name="identity map2")
    out = td.frame(d, d, g, 0.5).get()
    assert_close(out, d.get(), atol=2e-3, rtol=2e-3, name="identity frame")
    bent = frame_geometry(c, _curve(nx, ny, 15.0), w, w, 0.5)
    changed = td.frame(d, d, bent, 0.5).get()
    assert np.abs(changed - d.get()).max() > 0.1


def test_curve_stations_land_on_the_source_stations(rt, td_factory):
    """Cells on the in-between curve read the inputs exactly at the same stations."""
    nx, ny = 30, 40
    td = td_factory((2, ny, nx))
    ys = np.arange(4, 36) + 0.5
    r = np.stack([np.full(ys.size, 10.5), ys], axis=1)          # through cell centres
    p = r + np.stack([0.02 * (ys - 4.5) ** 2, np.zeros(ys.size)], axis=1)
    q = 2.0 * r - p                                               # r = (p + q) / 2
    w = np.full(ys.size, 2.0)
    g = frame_geometry(p, q, w, w, 0.5)
    assert_close(g.r, r, atol=1e-12, name="r")
    m1, m2 = (m.get() for m in td.maps(g.stations, g.handles))
    rows = (ys - 0.5).astype(int)
    assert_close(m1[rows, 10], p, atol=1e-4, name="r -> p")
    assert_close(m2[rows, 10], q, atol=1e-4, name="r -> q")


def test_map_weights_match_numpy_gradient_determinant(rt, rng, td_factory):
    nx, ny = 21, 14
    td = td_factory((1, ny, nx))
    base = cell_centres(nx, ny).astype(np.float64)
    yy, xx = base[..., 1], base[..., 0]
    m1 = base + np.stack([2.0 * np.sin(yy / 3.0), 1.5 * np.cos(xx / 4.0)], axis=-1)
    m2 = np.stack([-xx + 30.0, yy], axis=-1)                      # a mirror: det = -1, folded
    w1, w2, fold = td.weights(_dev(rt, m1.astype(np.float32)), _dev(rt, m2.astype(np.float32)), 0.3)
    assert_close(w1.get(), 0.7 * np.abs(ref.jacobian_det(m1)), atol=1e-5, rtol=1e-4, name="w1")
    assert_close(w2.get(), 0.3 * np.abs(ref.jacobian_det(m2)), atol=1e-5, rtol=1e-4, name="w2")
    assert np.all(fold.get() == 1), "a mirrored map folds every column"
    _, _, fold1 = td.weights(_dev(rt, m1.astype(np.float32)), _dev(rt, m1.astype(np.float32)), 0.3)
    assert_close(fold1.get(), (ref.jacobian_det(m1) <= 0).astype(np.uint8), atol=0, name="fold flags")
    # t = 1: the first map has weight 0 and cannot fold the frame
    _, _, fold2 = td.weights(_dev(rt, m2.astype(np.float32)), _dev(rt, m1.astype(np.float32)), 1.0)
    assert not np.any(fold2.get() & (ref.jacobian_det(m1) > 0))


def test_weighted_blend_matches_reference_and_equals_warp_blend_with_constant_weights(rt, rng):
    nx, ny, nz = 33, 17, 13
    sw = SliceWarp(rt)
    f1, f2 = (random_field(rng, (nz, ny, nx), 0.0, 1.0) for _ in range(2))
    m1 = (cell_centres(nx, ny) + rng.uniform(-2, 2, (ny, nx, 2))).astype(np.float32)
    m2 = (cell_centres(nx, ny) + rng.uniform(-2, 2, (ny, nx, 2))).astype(np.float32)
    w1, w2 = (rng.uniform(0.0, 2.0, (ny, nx)).astype(np.float32) for _ in range(2))
    got = sw.warp_blend_weighted(_dev(rt, f1), _dev(rt, m1), _dev(rt, w1), _dev(rt, f2), _dev(rt, m2),
                                 _dev(rt, w2)).get()
    exp = w1 * ref_warp.warp(f1, m1) + w2 * ref_warp.warp(f2, m2)
    assert_close(got, exp, atol=5e-6, name="weighted blend")
    t = np.float32(0.3)
    c1, c2 = np.full((ny, nx), np.float32(1.0) - t), np.full((ny, nx), t)
    a = sw.warp_blend_weighted(_dev(rt, f1), _dev(rt, m1), _dev(rt, c1), _dev(rt, f2), _dev(rt, m2), _dev(rt, c2)).get()
    b = sw.warp_blend(_dev(rt, f1), _dev(rt, m1), _dev(rt, f2), _dev(rt, m2), float(t)).get()
    assert np.array_equal(a, b)


def _plume(nx, ny, nz, curve, width):
    """A tube of smoke of Gaussian cross-section ``width`` along ``curve``."""
    pts = ref.cell_centres((ny, nx))
    _, _, d2 = ref.foot_points(pts, curve)
    img = np.exp(-0.5 * d2 / width ** 2).reshape(ny, nx)
    return np.repeat(img[None], nz, axis=0).astype(np.float32)


def test_mass_is_conserved_with_the_jacobian_weights(rt, td_factory):
    nx, ny, nz = 60, 70, 4
    td = td_factory((nz, ny, nx))
    p, q = _curve(nx, ny, 0.0), _curve(nx, ny, 25.0)
    d1, d2 = _plume(nx, ny, nz, p, 2.0), _plume(nx, ny, nz, q, 3.0)
    w1, w2 = np.full(len(p), 2.0), np.full(len(p), 3.0)
    g = frame_geometry(p, q, w1, w2, 0.5)
    kept = td.frame(_dev(rt, d1), _dev(rt, d2), g, 0.5, conserve_mass=True).get()
    plain = td.frame(_dev(rt, d1), _dev(rt, d2), g, 0.5, conserve_mass=False).get()
    target = 0.5 * d1.sum() + 0.5 * d2.sum()
    assert abs(kept.sum() / target - 1.0) < 0.03
    assert abs(plain.sum() / target - 1.0) > abs(kept.sum() / target - 1.0)
    assert fold_fraction(kept, td.fold_host) == 0.0 and td.unfold_steps == 0


def test_tube_interpolation_of_two_synthetic_plumes_beats_a_cross_fade(rt, td_factory):
    """The in-between of a straight and a bent plume, against a plume on the halfway curve."""
    nx, ny, nz = 64, 64, 4
    td = td_factory((nz, ny, nx))
    p, q = _curve(nx, ny, 0.0), _curve(nx, ny, 30.0)
    mid = 0.5 * p + 0.5 * q
    d1, d2, truth = (_plume(nx, ny, nz, c, 2.5) for c in (p, q, mid))
    w = np.full(len(p), 2.5)
    out = td.frame(_dev(rt, d1), _dev(rt, d2), frame_geometry(p, q, w, w, 0.5), 0.5).get()
    l1 = np.abs(out - truth).sum() / truth.sum()
    fade = np.abs(0.5 * d1 + 0.5 * d2 - truth).sum() / truth.sum()
    assert l1 < 0.25 * fade, (l1, fade)


def test_fold_fraction_counts_smoke_cells_in_folded_columns():
    v = np.zeros((4, 3, 5), np.float32)
    v[:, 1, 1] = 1.0          # 4 smoke cells in column (1, 1)
    v[:2, 2, 3] = 1.0         # 2 in column (2, 3)
    fold = np.zeros((3, 5), np.uint8)
    assert fold_fraction(v, fold) == 0.0
    fold[2, 3] = 1
    assert fold_fraction(v, fold) == pytest.approx(2 / 6)
    fold[0, 0] = 1            # a folded column without smoke changes nothing
    assert fold_fraction(v, fold) == pytest.approx(2 / 6)


def test_far_handles_follow_the_tube_rule_on_the_curve():
    p = _curve(40, 40, 0.0)
    q = _curve(40, 40, 12.0)
    w = np.full(len(p), 2.0)
    h = far_handles(0.5 * p + 0.5 * q, p, q, w, 1.0, 1.0)
    n = h.shape[0] // 3
    hr, h1, h2 = h[:n], h[n:2 * n], h[2 * n:]
    k = n // 3                                        # the stations themselves come first
    assert_close(0.5 * h1[:k] + 0.5 * h2[:k], hr[:k], atol=1e-4, name="stations")
    # side handles sit FAR_OFFSET widths off the curve on both sides
    assert_close(np.linalg.norm(hr[k:2 * k] - hr[:k], axis=1), np.full(k, 4.0), atol=1e-4, name="offsets")


def test_bad_arguments_are_refused(rt, td_factory):
    td = td_factory((2, 10, 10))
    c = _curve(10, 10, 1.0)
    with pytest.raises(ValueError, match="stations"):
        td.maps(np.zeros((1, 16), np.float32))
    with pytest.raises(ValueError, match="q: expected"):
        pack_stations(c, c, c[:, :1])
    with pytest.raises(ValueError, match="handles"):
        td.far_maps(np.zeros((4, 2), np.float32))
    with pytest.raises(ValueError, match="t"):
        frame_geometry(c, c, np.ones(len(c)), np.ones(len(c)), 1.5)


def _folded_map(nx, ny):
    """A smooth map with a fold: a displacement bump strong enough to turn cells over."""
    base = cell_centres(nx, ny).astype(np.float64)
    yy, xx = base[..., 1], base[..., 0]
    bump = 6.0 * np.exp(-((xx - 0.5 * nx) ** 2 + (yy - 0.5 * ny) ** 2) / (2 * 2.0 ** 2))
    return base + np.stack([bump * np.sign(xx - 0.5 * nx) * -1.0, np.zeros_like(bump)], axis=-1)


def test_unfold_step_matches_reference_and_leaves_fold_free_maps_alone(rt, td_factory):
    nx, ny = 29, 23
    td = td_factory((1, ny, nx))
    folded = _folded_map(nx, ny)
    assert np.any(ref.jacobian_det(folded) <= 0), "the test map must fold"
    td.map1.set(folded.astype(np.float32))
    td.map2.set(cell_centres(nx, ny))
    td.unfold(2)
    want = ref.unfold_step(ref.unfold_step(folded.astype(np.float32), 0.05), 0.05)
    assert_close(td.map1.get(), want, atol=2e-5, name="two unfold steps")
    assert np.array_equal(td.map2.get(), cell_centres(nx, ny)), "a map without folds is unchanged"


def _two_folded_maps(td_factory, nx, ny):
    """A TubeDeform whose map1, map2 hold two maps folded in different places."""
    td = td_factory((1, ny, nx))
    a = _folded_map(nx, ny).astype(np.float32)
    b = np.roll(a - cell_centres(nx, ny), 6, axis=1) + cell_centres(nx, ny)   # the fold moved right
    td.map1.set(a)
    td.map2.set(b)
    return td, a, b


def _check_unfold_steps(td, a, b, steps):
    """td.unfold(steps) of maps a, b (already in td.map1, td.map2) against as many
    reference steps of each; both maps fold, so both must change."""
    td.unfold(steps)
    for got, m, name in ((td.map1.get(), a, "map1"), (td.map2.get(), b, "map2")):
        want = m
        for _ in range(steps):
            want = ref.unfold_step(want, 0.05)
        assert_close(got, want, atol=2e-5, name=f"{steps} unfold steps, {name}")
        assert not np.array_equal(got, m), f"{name}: a folded map must change"


def test_unfolding_a_fold_at_the_edge_matches_the_reference(rt, td_factory):
    """The worked box reaches the plane's edge (and is clipped there): a fold in a corner."""
    nx, ny = 29, 23
    td = td_factory((1, ny, nx))
    a = (np.roll(_folded_map(nx, ny) - cell_centres(nx, ny), (-10, -13), axis=(0, 1)) + cell_centres(nx, ny))
    a = a.astype(np.float32)
    assert np.any(ref.jacobian_det(a)[:4, :4] <= 0), "the test map must fold at the corner"
    b = a[::-1].copy()                 # mirrored: the fold in the top corner
    b[..., 1] = ny - b[..., 1]
    td.map1.set(a)
    td.map2.set(b)
    _check_unfold_steps(td, a, b, 6)


def test_unfolding_smooths_both_maps_each_around_its_own_folds(rt, td_factory):
    nx, ny = 29, 23
    td, a, b = _two_folded_maps(td_factory, nx, ny)
    _check_unfold_steps(td, a, b, 4)


def test_fold_free_weights_unfold_until_no_column_folds(rt, td_factory):
    nx, ny = 29, 23
    td = td_factory((1, ny, nx))
    folded = _folded_map(nx, ny)
    td.map1.set(folded.astype(np.float32))
    td.map2.set(folded.astype(np.float32))
    w1, w2, fold, steps = td.fold_free_weights(0.5)
    assert steps > 0 and not fold.any()
    assert np.all(ref.jacobian_det(td.map1.get()) > 0)
    fixed, ref_steps = ref.unfold(folded, 0.05, 64)
    assert np.all(ref.jacobian_det(fixed) > 0) and ref_steps <= steps
    far = np.hypot(*(cell_centres(nx, ny) - [0.5 * nx, 0.5 * ny]).transpose(2, 0, 1)) > 12
    assert np.array_equal(td.map1.get()[far], folded.astype(np.float32)[far]), "only the fold's surroundings change"


def test_a_frame_matches_the_numpy_frame_unfolding_included(rt, td_factory):
    """The whole frame (far field, tube maps, unfolding, weights, blend) against
    clfluid.reference.tube.view_plane_frame, on curves whose bend folds the map."""
    nx, ny, nz = 40, 48, 3
    td = td_factory((nz, ny, nx))
    p, q = _curve(nx, ny, 0.0), _curve(nx, ny, 35.0)
    d1, d2 = _plume(nx, ny, nz, p, 2.0), _plume(nx, ny, nz, q, 2.0)
    w = np.full(len(p), 2.0)
    g = frame_geometry(p, q, w, w, 0.5, falloff=(1.0, 1.5))     # a short fall-off: the blend zone folds
    got = td.frame(_dev(rt, d1), _dev(rt, d2), g, 0.5).get()
    want, fold = ref.view_plane_frame(d1, d2, g.stations, g.handles, 0.5)
    assert td.unfold_steps > 0, "the test geometry should need unfolding"
    assert not fold.any() and not td.fold_host.any()
    assert np.abs(got - want).sum() / want.sum() < 1e-3


def test_a_frame_without_waiting_reads_its_folds_back_behind_the_warp(rt, td_factory):
    nx, ny, nz = 40, 48, 3
    td = td_factory((nz, ny, nx))
    p, q = _curve(nx, ny, 0.0), _curve(nx, ny, 35.0)
    d1, d2 = _dev(rt, _plume(nx, ny, nz, p, 2.0)), _dev(rt, _plume(nx, ny, nz, q, 2.0))
    w = np.full(len(p), 2.0)
    g = frame_geometry(p, q, w, w, 0.5, falloff=(1.0, 1.5))     # folds: the steps are not 0
    want = td.frame(d1, d2, g, 0.5).get()
    want_steps, want_fold = td.unfold_steps, td.fold_host.copy()
    got = td.frame(d1, d2, g, 0.5, wait=False)
    td.fold_event.wait()
    assert want_steps > 0 and int(td.unfold_steps) == want_steps
    assert np.array_equal(td.fold_host, want_fold)
    assert np.array_equal(got.get(), want)
