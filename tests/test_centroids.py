"""kernels/centroids.cl (and the frame blend) against clfluid.reference.centroids."""

import numpy as np
import pyopencl.array as cla
import pytest

from clfluid.deform.centroids import FrameKernels, frame_lerp, row_centroids
from clfluid.reference import centroids as ref
from clfluid.testing import assert_close, random_field
from tests.conftest import AWKWARD


@pytest.fixture(scope="module")
def fk(rt):
    return FrameKernels(rt)


def _field_with_empty_lines(rng, res):
    """Random field in [-1, 1) (negatives must be clipped) with a few rows and columns
    holding no smoke at all (zero or negative in every slice)."""
    nx, ny, nz = res
    f = random_field(rng, (nz, ny, nx))
    f[:, 0, :] = 0.0                      # empty bottom row
    f[:, ny // 2, :] = -np.abs(f[:, ny // 2, :]) - 0.1   # only negative: mass 0
    f[:, :, nx - 1] = 0.0                 # empty last column
    f[:, :, 1] = -0.5
    return f


@pytest.mark.parametrize("axis", ["y", "x"])
@pytest.mark.parametrize("res", AWKWARD)
def test_row_centroids_match_reference(rt, fk, rng, res, axis):
    host = _field_with_empty_lines(rng, res)
    mass, centroid = fk.row_centroids(cla.to_device(rt.queue, host), axis)
    emass, ecentroid = ref.row_centroids(host, axis)
    n = res[1] if axis == "y" else res[0]
    assert mass.shape == centroid.shape == (n,)
    assert mass.dtype == centroid.dtype == np.float64
    assert_close(mass, emass, rtol=1e-5, atol=1e-5, name="mass")
    assert_close(centroid, ecentroid, rtol=1e-5, atol=1e-5, name="centroid")
    empty = emass == 0
    assert empty.sum() >= 2                      # the test really has empty lines
    assert np.all(mass[empty] == 0) and np.all(centroid[empty] == 0)


def test_depth_integral_matches_reference(rt, fk, rng):
    host = random_field(rng, (7, 11, 13))
    got = fk.depth_integral(cla.to_device(rt.queue, host)).get()
    assert_close(got, ref.depth_integral(host), name="image")


def test_row_centroids_full_size_accuracy(rt, fk, rng):
    """200 x 200 x 100 of non-negative smoke: the float32 sums match float64 to 1e-5
    relative (the error bound of kernels/centroids.cl at this depth)."""
    host = rng.uniform(0.0, 1.0, size=(100, 200, 200)).astype(np.float32)
    dev = cla.to_device(rt.queue, host)
    for axis in ("y", "x"):
        mass, centroid = fk.row_centroids(dev, axis)
        emass, ecentroid = ref.row_centroids(host, axis)
        assert_close(mass, emass, rtol=1e-5, atol=0, name=f"mass ({axis})")
        assert_close(centroid, ecentroid, rtol=1e-5, atol=0, name=f"centroid ({axis})")


@pytest.mark.parametrize("axis", ["y", "x"])
def test_centroids_recover_a_gaussian_line(rt, fk, axis):
    """Every slice holds a Gaussian ridge along the line x = x0 + a y (axis "y"), or
    y = y0 + a x (axis "x"); the centroids give the line back."""
    nx, ny, nz = 64, 48, 5
    x = np.arange(nx) + 0.5
    y = np.arange(ny) + 0.5
    xx, yy = np.meshgrid(x, y)                   # (ny, nx)
    if axis == "y":
        expected = 20.0 + 0.4 * y                # x of the ridge on each row
        dist = xx - (20.0 + 0.4 * yy)
    else:
        expected = 12.0 + 0.3 * x                # y of the ridge on each column
        dist = yy - (12.0 + 0.3 * xx)
    ridge = np.exp(-0.5 * (dist / 2.0) ** 2)
    host = np.broadcast_to(ridge, (nz, ny, nx)).astype(np.float32)
    host = np.ascontiguousarray(host * np.linspace(0.5, 1.5, nz, dtype=np.float32)[:, None, None])
    _, centroid = fk.row_centroids(cla.to_device(rt.queue, host), axis)
    assert np.max(np.abs(centroid - expected)) < 0.05


def test_module_function_matches_class(rt, fk, rng):
    dev = cla.to_device(rt.queue, random_field(rng, (7, 11, 13)))
    for a, b in zip(row_centroids(dev, axis="x", rt=rt), fk.row_centroids(dev, "x")):
        np.testing.assert_array_equal(a, b)


def test_row_centroids_device_out_is_written(rt, fk, rng):
    host = random_field(rng, (7, 11, 13))
    out = (cla.zeros(rt.queue, (11,), np.float32), cla.zeros(rt.queue, (11,), np.float32))
    mass, centroid = fk.row_centroids_device(cla.to_device(rt.queue, host), "y", out=out)
    assert mass is out[0] and centroid is out[1]
    emass, ecentroid = ref.row_centroids(host, "y")
    assert_close(mass.get(), emass, name="mass")
    assert_close(centroid.get(), ecentroid, name="centroid")


@pytest.mark.parametrize("res", AWKWARD)
def test_frame_lerp_ends_exact_and_middle_matches(rt, fk, rng, res):
    nx, ny, nz = res
    a = random_field(rng, (nz, ny, nx))
    b = random_field(rng, (nz, ny, nx), 0.0, 3.0)
    da, db = cla.to_device(rt.queue, a), cla.to_device(rt.queue, b)
    np.testing.assert_array_equal(fk.frame_lerp(da, db, 0.0).get(), a)
    np.testing.assert_array_equal(fk.frame_lerp(da, db, 1.0).get(), b)
    mid = frame_lerp(da, db, 0.3, rt=rt).get()
    assert_close(mid, ref.frame_lerp(a, b, 0.3), name="lerp")
    assert not np.array_equal(mid, a)


def test_validation_messages(rt, fk):
    q = rt.queue
    good = cla.zeros(q, (3, 4, 5), np.float32)
    with pytest.raises(TypeError, match="field: expected a pyopencl.array.Array, got ndarray"):
        fk.row_centroids(np.zeros((3, 4, 5), np.float32))
    with pytest.raises(TypeError, match="field: expected dtype float32, got float64"):
        fk.row_centroids(cla.zeros(q, (3, 4, 5), np.float64))
    with pytest.raises(ValueError, match=r"field: expected a 3D array \(nz, ny, nx\), got shape \(4, 5\)"):
        fk.row_centroids(cla.zeros(q, (4, 5), np.float32))
    with pytest.raises(ValueError, match="axis: expected 'x' or 'y', got 'z'"):
        fk.row_centroids(good, "z")
    with pytest.raises(ValueError, match=r"out\[0\] \(mass\): expected shape \(4,\), got \(5,\)"):
        fk.row_centroids_device(good, "y", out=(cla.zeros(q, (5,), np.float32),
                                               cla.zeros(q, (4,), np.float32)))
    with pytest.raises(ValueError, match=r"out: expected shape \(4, 5\), got \(5, 4\)"):
        fk.depth_integral(good, out=cla.zeros(q, (5, 4), np.float32))
    with pytest.raises(ValueError, match="s: expected 0 <= s <= 1, got 1.5"):
        fk.frame_lerp(good, good, 1.5)
    with pytest.raises(ValueError, match="b: expected shape"):
        frame_lerp(good, cla.zeros(q, (3, 4, 6), np.float32), 0.5, rt=rt)


def test_depth_integral_marks_the_rows_holding_smoke(rt, rng):
    """occupied[z, y]: the row field[z, y, :] has a value whose bits are not all zero
    (a negative zero and a denormal count; only +0 is empty); row_occupancy gives the
    same flags alone; the image is unchanged by asking for them."""
    from clfluid.deform.centroids import FrameKernels

    nz, ny, nx = 6, 7, 9
    f = np.zeros((nz, ny, nx), np.float32)
    f[1, 2, 3] = 0.5
    f[2, 0, 8] = -0.0
    f[3, 6, 0] = np.float32(1e-40)                 # a denormal
    f[4, 3] = rng.uniform(0, 1, nx)
    f[5, 5, 4] = -2.0
    fk = FrameKernels(rt)
    d = cla.to_device(rt.queue, f)
    occ = cla.empty(rt.queue, (nz, ny), np.uint8)
    image = fk.depth_integral(d, occupied=occ).get()
    want = (f.view(np.uint32) != 0).any(axis=2)
    assert want.sum() == 5
    np.testing.assert_array_equal(occ.get(), want)
    np.testing.assert_array_equal(fk.row_occupancy(d).get(), want)
    np.testing.assert_array_equal(image, fk.depth_integral(d).get())
    np.testing.assert_allclose(image, np.maximum(f, 0).sum(axis=0), rtol=1e-6, atol=1e-37)   # denormals flushed
