"""kernels/tube_volume.cl against clfluid.reference.tube / tube_volume, and the
invariants of the volume tube deformation: identity, control points, mass, folds, and
a 3D in-between closer to the truth than a cross-fade."""

import numpy as np
import pyopencl.array as cla
import pytest

from clfluid.deform.tube_volume import VolumeTubeDeform, cell_centres_3d
from clfluid.reference import tube as ref_tube
from clfluid.reference import tube_volume as ref
from clfluid.testing import assert_close
from tests.conftest import AWKWARD
from tests.test_depth_curve import _tube

#: the reference's rays setting to compare against: False (the default of both) where
#: clfluid.reference.tube has the option, else True (its only behaviour then)
REF_RAYS = not ref.HAS_RAYS_OPTION


def _curves(nx, ny, nz, m=12):
    """A target curve rising through the grid and two bent, shifted sources."""
    s = np.linspace(0.0, 1.0, m)
    r = np.stack([0.3 * nx + 0.3 * nx * s, 0.1 * ny + 0.8 * ny * s, 0.4 * nz + 0.2 * nz * s ** 2], 1)
    p = r + np.stack([0.1 * nx * np.sin(2.0 * s), 0.05 * ny * s, 0.15 * nz * s], 1)
    q = r + np.stack([-0.1 * nx * s, 0.04 * ny * s ** 2, -0.2 * nz * s], 1)
    return r, p, q


def _dev(rt, *arrays):
    return [cla.to_device(rt.queue, np.ascontiguousarray(a, np.float32)) for a in arrays]


@pytest.mark.parametrize("res", AWKWARD)
@pytest.mark.parametrize("falloff", [False, True])
@pytest.mark.parametrize("rays", [False, True])
def test_exact_lattice_matches_reference(rt, rng, res, falloff, rays):
    if not rays and not ref.HAS_RAYS_OPTION:
        pytest.skip("this clfluid.reference.tube has no rays=False (added on main)")
    nx, ny, nz = res
    r, p, q = _curves(nx, ny, nz)
    kw = dict(scale_p=np.linspace(0.8, 1.3, len(r)), scale_q=1.2, rays=rays)
    if falloff:
        kw.update(inner=2.0, outer=np.linspace(5.0, 9.0, len(r)))
    d1, d2 = rng.random((nz, ny, nx)), rng.random((nz, ny, nx))
    t = 0.35
    eo, ef, m1, m2 = ref.volume_frame(d1, d2, r, p, q, t, **kw)
    v = VolumeTubeDeform(rt, (nz, ny, nx), lattice=1)
    out, frac = v.frame(*_dev(rt, d1, d2), r, p, q, t, **kw)
    a, b = v.maps_xyz()
    # float32 against float64: a cell tens of cells from r whose two nearest segments
    # are within float32 rounding of each other (the fan beyond a vertex) may take the
    # other one, a foot a few thousandths of a cell away: so the bound is 2e-2 cells,
    # and 2e-3 for 99.9 % of the cells
    for name, got, want in (("map1", a, m1), ("map2", b, m2)):
        assert_close(got, want, rtol=0, atol=2e-2, name=name)
        err = np.abs(got - want).max(axis=-1)
        assert np.mean(err > 2e-3) < 1e-3, (name, np.mean(err > 2e-3))
    assert_close(out.get(), eo, rtol=1e-3, atol=2e-2, name="out")
    assert np.abs(out.get() - eo).sum() / np.abs(eo).sum() < 1e-4
    assert abs(frac - ef) < 1e-3


@pytest.mark.parametrize("res", AWKWARD)
def test_lattice_2_within_its_stated_tolerance(rt, rng, res):
    """The default lattice (maps at every 2nd cell, trilinear between) against the exact
    reference, at the bounds stated in clfluid/deform/tube_volume.py ("Lattice"): map
    error 90th percentile under 0.2 cells and 99th under 0.4 cells on these short,
    sharply bent curves; exact on the nodes; the frame of smooth fields within 4 %
    (3D relative L1)."""
    from scipy.ndimage import gaussian_filter

    nx, ny, nz = res
    r, p, q = _curves(nx, ny, nz)
    d1, d2 = (gaussian_filter(rng.random((nz, ny, nx)), 2.0, mode="nearest") for _ in range(2))
    eo, _, m1, m2 = ref.volume_frame(d1, d2, r, p, q, 0.5, inner=3.0, outer=8.0, rays=REF_RAYS)
    v = VolumeTubeDeform(rt, (nz, ny, nx), lattice=2)
    out, _ = v.frame(*_dev(rt, d1, d2), r, p, q, 0.5, inner=3.0, outer=8.0, rays=REF_RAYS)
    a, b = v.maps_xyz()
    for got, want in ((a, m1), (b, m2)):
        err = np.linalg.norm(got - want, axis=-1)
        assert np.percentile(err, 90) < 0.2, np.percentile(err, 90)
        assert np.percentile(err, 99) < 0.4, np.percentile(err, 99)
        node = err[::2, ::2, ::2][:-1, :-1, :-1]        # nodes away from the shorter last step
        assert np.mean(node > 2e-3) < 1e-3
    assert np.abs(out.get() - eo).sum() / np.abs(eo).sum() < 0.04


@pytest.mark.parametrize("lattice", [1, 2])
def test_identity_curves_change_nothing_and_a_bend_does(rt, rng, lattice):
    shape = (13, 11, 7)[::-1]
    nz, ny, nx = shape
    r, p, _ = _curves(nx, ny, nz)
    d = rng.random(shape).astype(np.float32)
    d2 = rng.random(shape).astype(np.float32)
    v = VolumeTubeDeform(rt, shape, lattice=lattice)
    dd, dd2 = _dev(rt, d, d2)
    out, frac = v.frame(dd, dd, r, r, r.copy(), 0.5)
    assert np.array_equal(out.get(), d) and frac == 0.0
    assert np.array_equal(v.maps_xyz()[0], cell_centres_3d(shape))
    t = 0.3
    out, _ = v.frame(dd, dd2, r, r, r, t)
    assert np.array_equal(out.get(), np.float32(1 - t) * d + np.float32(t) * d2)
    out, _ = v.frame(dd, dd2, p, p, r, 0.0)        # t = 0: the target is input 1's own curve
    assert np.array_equal(out.get(), d)
    bent, _ = v.frame(dd, dd, r, p, p, 0.5)
    assert np.abs(bent.get() - d).max() > 0.1


def test_stations_of_r_land_on_p(rt):
    """Along r the offset is 0, so the map sends r's stations to p's exactly."""
    shape = (9, 24, 11)
    m = 24
    r = np.stack([np.full(m, 5.5), np.arange(m) + 0.5, np.full(m, 4.5)], 1)   # on cell centres
    s = np.linspace(0.0, 1.0, m)
    p = np.stack([5.5 + 3.0 * s ** 2, 1.0 + 20.0 * s, 4.5 - 2.5 * s], 1)
    v = VolumeTubeDeform(rt, shape, lattice=1)
    a, _ = v.maps(r, p, p, inner=2.0, outer=6.0)
    a = np.moveaxis(a.get(), 0, -1)
    got = a[4, np.arange(m), 5]                     # cells (5, j, 4)
    assert_close(got, p, rtol=0, atol=2e-4, name="map at r's stations")


def test_mass_is_conserved_with_the_jacobian_weighting(rt):
    """A blob along a curve, well inside the grid, read from a source curve that is
    bent and 30 % narrower (scale 0.7: the target is wider): with |det J| the mass is
    kept; without it the stretched blob gains ~1 / 0.7^2."""
    shape = (30, 40, 36)
    nz, ny, nx = shape
    s = np.linspace(0.0, 1.0, 40)
    p = np.stack([14.0 + 6.0 * s ** 2, 12.0 + 16.0 * s, 15.0 - 3.0 * s], 1)
    r = np.stack([18.0 + 0 * s, 12.0 + 16.0 * s, 15.0 + 0 * s], 1)
    d = _tube(shape, p[5:-5], width=1.5)                       # ends well inside the tube
    dd, = _dev(rt, d)
    v = VolumeTubeDeform(rt, shape, lattice=1)
    out, frac = v.frame(dd, dd, r, p, p, 0.0, scale_p=0.7)
    ratio = out.get().sum(dtype=np.float64) / d.sum(dtype=np.float64)
    assert abs(ratio - 1.0) < 0.02, ratio
    assert frac == 0.0
    plain, _ = v.frame(dd, dd, r, p, p, 0.0, scale_p=0.7, conserve_mass=False)
    assert plain.get().sum(dtype=np.float64) / d.sum(dtype=np.float64) > 1.6
    # the same through the default lattice
    v2 = VolumeTubeDeform(rt, shape)
    out2, _ = v2.frame(dd, dd, r, p, p, 0.0, scale_p=0.7)
    assert abs(out2.get().sum(dtype=np.float64) / d.sum(dtype=np.float64) - 1.0) < 0.02


def test_fold_fraction_zero_for_a_gentle_bend_positive_for_a_folded_map(rt):
    shape = (20, 40, 30)
    nz, ny, nx = shape
    m = 40
    s = np.linspace(0.0, 1.0, m)
    r = np.stack([15.0 + 0 * s, 4.0 + 32.0 * s, 10.0 + 0 * s], 1)
    gentle = np.stack([15.0 + 4.0 * s ** 2, 4.0 + 32.0 * s, 10.0 - 3.0 * s], 1)
    d = _tube(shape, r, width=2.0)
    dd, = _dev(rt, d)
    v = VolumeTubeDeform(rt, shape, lattice=1)
    _, frac = v.frame(dd, dd, r, gentle, gentle, 0.5, inner=4.0, outer=10.0)
    assert frac == 0.0
    # the source stations run backwards over the middle third: the map reverses the
    # tube's direction there (d sigma_p / d sigma_r < 0), a fold by construction
    y = 4.0 + 32.0 * s
    y_fold = np.where(s < 1 / 3, y, np.where(s < 2 / 3, y[m // 3] - (y - y[m // 3]), y - 2 * (y[2 * m // 3] - y[m // 3])))
    folded = np.stack([15.0 + 0 * s, y_fold, 10.0 + 0 * s], 1)
    out, frac = v.frame(dd, dd, r, folded, folded, 0.5, inner=4.0, outer=10.0)
    a, _ = v.maps_xyz()
    det = ref_tube.jacobian_det(a.astype(np.float64))
    o = out.get()
    smoke = o > 1e-3 * o.max()
    assert frac > 0.05
    assert abs(frac - np.count_nonzero(smoke & (det <= 0)) / np.count_nonzero(smoke)) < 1e-3


def test_inbetween_of_a_plume_bent_towards_the_camera_beats_a_cross_fade(rt):
    """Input 1: smoke along a straight vertical curve; input 2: along a curve bent
    towards the camera (-z) and to the right; the truth at t = 0.5: along the mean curve.
    The volume tube in-between is at least 2x closer (3D relative L1) than the
    cross-fade 0.5 D1 + 0.5 D2."""
    shape = (32, 48, 40)
    nz, ny, nx = shape
    m = 60
    s = np.linspace(0.0, 1.0, m)
    p = np.stack([14.0 + 0 * s, 4.0 + 38.0 * s, 20.0 + 0 * s], 1)
    q = np.stack([14.0 + 12.0 * s ** 2, 4.0 + 36.0 * s, 20.0 - 14.0 * s ** 1.5], 1)
    r = 0.5 * (p + q)
    d1, d2, truth = (_tube(shape, c, width=2.0) for c in (p, q, r))
    v = VolumeTubeDeform(rt, shape)
    out, frac = v.frame(*_dev(rt, d1, d2), r, p, q, 0.5, inner=6.0, outer=14.0)
    o = out.get().astype(np.float64)

    def rel_l1(a):
        return np.abs(a - truth).sum() / truth.sum()

    cross = 0.5 * d1.astype(np.float64) + 0.5 * d2
    assert rel_l1(o) < 0.5 * rel_l1(cross), (rel_l1(o), rel_l1(cross))
    assert frac == 0.0


def test_validation(rt):
    shape = (7, 11, 13)
    v = VolumeTubeDeform(rt, shape)
    r, p, q = _curves(13, 11, 7)
    d, = _dev(rt, np.zeros(shape))
    with pytest.raises(ValueError, match="p: expected 12 stations"):
        v.frame(d, d, r, p[:5], q, 0.5)
    with pytest.raises(ValueError, match="r: expected an \\(m, 3\\)"):
        v.frame(d, d, r[:, :2], p, q, 0.5)
    with pytest.raises(ValueError, match="inner, outer: expected both or neither"):
        v.frame(d, d, r, p, q, 0.5, inner=2.0)
    with pytest.raises(ValueError, match="outer: expected outer >= inner"):
        v.frame(d, d, r, p, q, 0.5, inner=5.0, outer=2.0)
    with pytest.raises(ValueError, match="scale_p: expected values > 0"):
        v.frame(d, d, r, p, q, 0.5, scale_p=0.0)
    with pytest.raises(ValueError, match="t: expected 0 <= t <= 1"):
        v.frame(d, d, r, p, q, 1.5)
    bad, = _dev(rt, np.zeros((7, 11, 12)))
    with pytest.raises(ValueError, match="d2: expected shape"):
        v.frame(d, bad, r, p, q, 0.5)
    with pytest.raises(ValueError, match="shape: expected every extent >= 2"):
        VolumeTubeDeform(rt, (1, 11, 13))
    with pytest.raises(ValueError, match="lattice"):
        VolumeTubeDeform(rt, shape, lattice=0)
    with pytest.raises(ValueError, match="out: must not be"):
        v.frame(d, bad if False else d, r, p, q, 0.5, out=d)


def test_default_lattice_on_a_plume_scale_case(rt):
    """The default lattice (3) on the bench's case at half the paper's grid (a vertical
    plume and one bent towards the camera, 150 stations, fall-off 5 -> 15 cells):
    map error 99th percentile under 0.25 cells (0.17 measured: the bends are twice as
    sharp in cells as at the full grid), the frame within 0.5 % (3D relative L1; 0.1 %
    measured) of the float64 reference (the bench: 0.09 cells and 0.03 % at the full grid)."""
    from clfluid.bench.deform_volume import case_curves, case_fields
    from clfluid.deform.tube_volume import DEFAULT_LATTICE

    assert DEFAULT_LATTICE == 3
    shape = (25, 50, 50)
    r, p, q = case_curves(shape, 150)
    h1, h2 = case_fields(shape, p, q, width=2.0)
    eo, ef, m1, _ = ref.volume_frame(h1, h2, r, p, q, 0.5, inner=5.0, outer=15.0, rays=REF_RAYS)
    v = VolumeTubeDeform(rt, shape)
    out, frac = v.frame(*_dev(rt, h1, h2), r, p, q, 0.5, inner=5.0, outer=15.0, rays=REF_RAYS)
    err = np.linalg.norm(v.maps_xyz()[0] - m1, axis=-1)
    assert np.percentile(err, 99) < 0.25, np.percentile(err, 99)
    assert np.abs(out.get() - eo).sum() / np.abs(eo).sum() < 0.005
    assert frac == ef == 0.0


@pytest.mark.parametrize("res", AWKWARD)
@pytest.mark.parametrize("lattice", [2, 3])
def test_upsampling_is_the_trilinear_interpolation_of_the_nodes(rt, res, lattice):
    """upsample_x/y/z against NumPy: the node maps (kernel output, checked against the
    reference above) interpolated linearly along z, y and x between node cells
    0, L, 2L, ... and the last cell."""
    nx, ny, nz = res
    r, p, q = _curves(nx, ny, nz)
    v = VolumeTubeDeform(rt, (nz, ny, nx), lattice=lattice)
    v.maps(r, p, q, inner=2.0, outer=7.0)
    nodes = v._node1.get().astype(np.float64)            # (3, nnz, nny, nnx)
    for axis, n in zip((1, 2, 3), (nz, ny, nx)):
        cells = np.minimum(np.arange(nodes.shape[axis]) * lattice, n - 1)
        nodes = np.apply_along_axis(lambda col: np.interp(np.arange(n), cells, col), axis, nodes)
    assert_close(v.map1.get(), nodes, rtol=0, atol=2e-5, name="upsampled map1")
    assert v.nodes == tuple(-(-(n - 1) // lattice) + 1 for n in (nz, ny, nx))


def _brute_foot_d2(x, r, rays):
    """Squared distance of points x (N, 3) to the polyline r (its end segments as rays
    if ``rays``), by trying every segment: independent of the kernel and the reference."""
    best = np.full(len(x), np.inf)
    m = len(r)
    for k in range(m - 1):
        a, e = r[k], r[k + 1] - r[k]
        u = (x - a) @ e / (e @ e)
        u = np.clip(u, -np.inf if (rays and k == 0) else 0.0, np.inf if (rays and k == m - 2) else 1.0)
        best = np.minimum(best, np.sum((x - a - u[:, None] * e) ** 2, axis=1))
    return best


@pytest.mark.parametrize("res", AWKWARD)
@pytest.mark.parametrize("rays", [False, True])
def test_tile_pruning_keeps_the_nearest_segment(rt, res, rays):
    """tube_tiles drops segments (a long wiggly curve, 80 stations), yet every node's
    foot distance is the brute-force minimum over all segments."""
    nx, ny, nz = res
    m = 80
    s = np.linspace(0.0, 1.0, m)
    r = np.stack([0.5 * nx + 0.3 * nx * np.sin(6 * s), 0.05 * ny + 0.9 * ny * s,
                  0.5 * nz + 0.3 * nz * np.cos(5 * s)], 1)
    v = VolumeTubeDeform(rt, (nz, ny, nx), lattice=1)
    v.maps(r, r + 1.0, r - 1.0, rays=rays)
    ncand = v._ncand.get()
    assert ncand.min() < m - 1                      # the pruning really prunes
    pts = cell_centres_3d((nz, ny, nx)).reshape(-1, 3).astype(np.float64)
    assert_close(v._fd2.get(), _brute_foot_d2(pts, r, rays), rtol=1e-4, atol=1e-4, name="foot distance^2")
    if ref.HAS_RAYS_OPTION or rays:
        _, _, d2 = ref.foot_points(pts, r, rays)
        assert_close(v._fd2.get(), d2, rtol=1e-4, atol=1e-4, name="foot distance^2 (reference)")
