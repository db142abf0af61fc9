"""kernels/mls.cl (clfluid.deform.mls) against clfluid.reference.mls, and the MLS map's
invariants: handles land on their targets, identity, reproduction of rigid /
similarity / affine motions, and a non-trivial map moves points."""

import numpy as np
import pyopencl.array as cla
import pytest

from clfluid.deform.mls import MLSMap, grid
from clfluid.reference.mls import mls as ref_mls
from clfluid.testing import assert_close

VARIANTS = ["rigid", "similarity", "affine"]


@pytest.fixture(scope="module")
def mlsmap(rt):
    return MLSMap(rt)


def _handles(rng, n, size=(40.0, 30.0), move=4.0):
    """n handles in a size[0] x size[1] plane, moved by a rotation and random jitter."""
    p = rng.uniform((0, 0), size, (n, 2))
    c = np.array(size) / 2
    th = 0.2
    rot = np.array([[np.cos(th), np.sin(th)], [-np.sin(th), np.cos(th)]])
    q = (p - c) @ rot + c + rng.uniform(-move, move, (n, 2)) + (1.5, -2.0)
    return p.astype(np.float32), q.astype(np.float32)


def _rigid(th, t):
    return np.array([[np.cos(th), np.sin(th)], [-np.sin(th), np.cos(th)]]), np.asarray(t)


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("n", [2, 5, 33])
@pytest.mark.parametrize("alpha", [1.0, 1.5])
def test_points_match_reference(mlsmap, rng, variant, n, alpha):
    p, q = _handles(rng, n)
    pts = rng.uniform((-5, -5), (45, 35), (1000, 2)).astype(np.float32)
    got = mlsmap.evaluate(pts, p, q, variant=variant, alpha=alpha).get()
    assert_close(got, ref_mls(pts, p, q, variant, alpha), rtol=1e-4, atol=2e-4,
                 name=f"mls {variant}")


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("n", [2, 5, 33])
@pytest.mark.parametrize("alpha", [1.0, 1.5])
def test_grid_matches_reference_on_awkward_plane(mlsmap, rng, variant, n, alpha):
    nx, ny = 13, 11  # not a multiple of the 8 lanes of a work-item
    p, q = _handles(rng, n, size=(nx, ny), move=1.5)
    got = mlsmap.evaluate_grid(nx, ny, p, q, variant=variant, alpha=alpha).get()
    assert got.shape == (ny, nx, 2)
    expected = ref_mls(grid(nx, ny), p, q, variant, alpha).reshape(ny, nx, 2)
    assert_close(got, expected, rtol=1e-4, atol=2e-4, name=f"mls grid {variant}")
    # the same points through mls_points, given as a device array, 13*11 of them
    pts = cla.to_device(mlsmap.rt.queue, grid(nx, ny))
    assert_close(mlsmap.evaluate(pts, p, q, variant=variant, alpha=alpha).get(),
                 got.reshape(-1, 2), rtol=1e-6, atol=1e-5, name="points vs grid")


def test_grid_helper_is_cell_centres_x_fastest():
    g = grid(3, 2)
    assert g.dtype == np.float32 and g.shape == (6, 2)
    np.testing.assert_array_equal(g[:4], [[0.5, 0.5], [1.5, 0.5], [2.5, 0.5], [0.5, 1.5]])


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("n", [2, 5, 33])
@pytest.mark.parametrize("alpha", [1.0, 1.5])
def test_handles_map_onto_targets(mlsmap, rng, variant, n, alpha):
    p, q = _handles(rng, n)
    got = mlsmap.evaluate(p, p, q, variant=variant, alpha=alpha).get()
    assert np.all(np.isfinite(got))
    assert_close(got, q, rtol=0, atol=1e-4, name="f(p_i)")
    # and just off a handle the map is finite and close to q_i (continuity)
    off = p + np.float32(1e-3)
    near = mlsmap.evaluate(off, p, q, variant=variant, alpha=alpha).get()
    assert np.all(np.isfinite(near))
    assert np.abs(near - q).max() < 0.05


@pytest.mark.parametrize("variant", VARIANTS)
def test_identity_handles_give_identity(mlsmap, rng, variant):
    p, _ = _handles(rng, 7, size=(50, 40))
    got = mlsmap.evaluate_grid(50, 40, p, p, variant=variant).get()
    assert_close(got.reshape(-1, 2), grid(50, 40), rtol=0, atol=1e-4, name="identity")


@pytest.mark.parametrize("variant", VARIANTS)
def test_rigid_motion_is_reproduced_over_the_plane(mlsmap, rng, variant):
    # every variant contains the rigid motions, so all must reproduce one exactly
    p = rng.uniform(20, 80, (9, 2))
    rot, t = _rigid(0.6, (7.0, -4.5))
    q = p @ rot + t
    got = mlsmap.evaluate_grid(100, 100, p.astype(np.float32), q.astype(np.float32),
                               variant=variant).get()
    expected = grid(100, 100).astype(np.float64) @ rot + t
    assert_close(got.reshape(-1, 2), expected, rtol=0, atol=1e-3, name=f"{variant} rigid motion")


@pytest.mark.parametrize("variant", ["similarity", "affine"])
def test_similarity_is_reproduced(mlsmap, rng, variant):
    p = rng.uniform(10, 40, (6, 2))
    rot, t = _rigid(-0.9, (3.0, 12.0))
    q = 1.7 * p @ rot + t
    got = mlsmap.evaluate_grid(50, 50, p.astype(np.float32), q.astype(np.float32),
                               variant=variant, alpha=1.5).get()
    expected = 1.7 * grid(50, 50).astype(np.float64) @ rot + t
    assert_close(got.reshape(-1, 2), expected, rtol=0, atol=1e-3, name=f"{variant} similarity")


def test_affine_is_reproduced(mlsmap, rng):
    p = rng.uniform(10, 40, (6, 2))
    M = np.array([[1.3, 0.4], [-0.2, 0.7]])  # shear + anisotropic scale, row-vector form
    t = np.array([-5.0, 2.0])
    q = p @ M + t
    got = mlsmap.evaluate_grid(50, 50, p.astype(np.float32), q.astype(np.float32),
                               variant="affine").get()
    expected = grid(50, 50).astype(np.float64) @ M + t
    assert_close(got.reshape(-1, 2), expected, rtol=0, atol=1e-3, name="affine")
    # the rigid map of the same handles is not affine: it must differ somewhere
    rigid = mlsmap.evaluate_grid(50, 50, p.astype(np.float32), q.astype(np.float32)).get()
    assert np.abs(rigid - got).max() > 0.5


@pytest.mark.parametrize("variant", VARIANTS)
def test_nontrivial_handles_move_points(mlsmap, rng, variant):
    p, q = _handles(rng, 5, size=(30, 30))
    got = mlsmap.evaluate_grid(30, 30, p, q, variant=variant).get().reshape(-1, 2)
    moved = np.linalg.norm(got - grid(30, 30), axis=1)
    assert np.median(moved) > 1.0


def test_degenerate_targets_stay_finite(mlsmap, rng):
    # all targets on one point: rigid F has no direction -> translation, never NaN
    p, _ = _handles(rng, 4)
    pts = rng.uniform(0, 40, (100, 2)).astype(np.float32)
    for centre in ([10.0, 10.0], [13.37, 7.1]):
        q = np.tile(np.float32([centre]), (4, 1))
        for variant in VARIANTS:
            got = mlsmap.evaluate(pts, p, q, variant=variant).get()
            assert np.all(np.isfinite(got)), variant
            assert_close(got, ref_mls(pts, p, q, variant), rtol=1e-4, atol=1e-3, name=variant)


def test_argument_errors_are_clear(mlsmap):
    p = np.float32([[0, 0], [1, 0], [0, 1]])
    pts = np.float32([[0.5, 0.5]])
    with pytest.raises(ValueError, match=r"p: expected at least 2 points, got 1"):
        mlsmap.evaluate(pts, p[:1], p[:1])
    with pytest.raises(ValueError, match=r"q: expected the shape of p \(3, 2\), got \(2, 2\)"):
        mlsmap.evaluate(pts, p, p[:2])
    with pytest.raises(ValueError, match=r"p: expected shape \(n, 2\), got \(3, 3\)"):
        mlsmap.evaluate(pts, np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"variant: expected one of .*got 'bogus'"):
        mlsmap.evaluate(pts, p, p, variant="bogus")
    for bad in (0.0, -1.0):
        with pytest.raises(ValueError, match=r"alpha: expected > 0"):
            mlsmap.evaluate_grid(4, 4, p, p, alpha=bad)
    with pytest.raises(ValueError, match=r"p: expected at least 2 distinct"):
        mlsmap.evaluate(pts, np.ones((3, 2)), p)
    with pytest.raises(ValueError, match=r"points: expected shape \(n, 2\)"):
        mlsmap.evaluate(np.zeros(4, np.float32), p, p)
    with pytest.raises(ValueError, match=r"out: expected shape \(4, 5, 2\)"):
        mlsmap.evaluate_grid(5, 4, p, p, out=cla.empty(mlsmap.rt.queue, (5, 4, 2), np.float32))
    with pytest.raises(ValueError, match=r"nx: expected >= 1"):
        mlsmap.evaluate_grid(0, 4, p, p)


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("alpha", [1.0, 1.5])
def test_grid_pair_matches_reference_and_two_single_maps(mlsmap, rng, variant, alpha):
    """mls_grid_pair: both maps r -> a and r -> b in one pass, against the NumPy
    reference, against two mls_grid calls, and exact at the shared handles."""
    nx, ny = 13, 11
    r, a = _handles(rng, 7, size=(nx, ny), move=1.5)
    _, b = _handles(rng, 7, size=(nx, ny), move=2.5)
    got_a, got_b = (m.get() for m in mlsmap.evaluate_grid_pair(nx, ny, r, a, b, variant=variant, alpha=alpha))
    for got, target, name in ((got_a, a, "a"), (got_b, b, "b")):
        expected = ref_mls(grid(nx, ny), r, target, variant, alpha).reshape(ny, nx, 2)
        assert_close(got, expected, rtol=1e-4, atol=2e-4, name=f"pair map {name} {variant}")
        single = mlsmap.evaluate_grid(nx, ny, r, target, variant=variant, alpha=alpha).get()
        assert_close(got, single, rtol=1e-6, atol=1e-5, name=f"pair vs single {name}")
    assert np.abs(got_a - got_b).max() > 0.5   # two different maps, not one twice
    # handles on cell centres map exactly onto their targets (the map interpolates)
    on = np.array([[2.5, 3.5], [9.5, 7.5], [5.5, 1.5]], np.float32)
    ta, tb = on + (1.0, 0.5), on - (0.5, 1.0)
    ma, mb = (m.get() for m in mlsmap.evaluate_grid_pair(nx, ny, on, ta, tb, variant=variant, alpha=alpha))
    ij = (on - 0.5).astype(int)
    assert_close(ma[ij[:, 1], ij[:, 0]], ta, atol=1e-4, name="map a at its handles")
    assert_close(mb[ij[:, 1], ij[:, 0]], tb, atol=1e-4, name="map b at its handles")


def test_grid_pair_from_one_buffer_of_many_frames(mlsmap, rng):
    """Every frame's handles uploaded once (pack_pair rows, offset 3 n k) give the maps
    the per-frame host path gives, bit for bit; a buffer too short is refused."""
    from clfluid.deform.mls import pack_pair

    nx, ny, n = 21, 9, 6
    frames = [tuple(_handles(rng, n, size=(nx, ny), move=1.0)) + (_handles(rng, n, size=(nx, ny))[1],)
              for _ in range(3)]
    dev = cla.to_device(mlsmap.rt.queue, np.concatenate([pack_pair(*f) for f in frames]))
    for k, (r, a, b) in enumerate(frames):
        got = [m.get() for m in mlsmap.evaluate_grid_pair_device(nx, ny, dev, 3 * n * k, n)]
        want = [m.get() for m in mlsmap.evaluate_grid_pair(nx, ny, r, a, b)]
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
    with pytest.raises(ValueError, match="handles: rows"):
        mlsmap.evaluate_grid_pair_device(nx, ny, dev, 3 * n * 2 + 1, n)
    with pytest.raises(ValueError, match="q: expected the shape"):
        mlsmap.evaluate_grid_pair(nx, ny, frames[0][0], frames[0][1], frames[0][2][:4])
