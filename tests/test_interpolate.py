"""clfluid.deform.interpolate: in-between frames through backward MLS maps and the warp."""

import numpy as np
import pyopencl.array as cla
import pytest

from clfluid.deform.interpolate import Interpolator, intermediate_line
from clfluid.deform.warp import cell_centres
from clfluid.testing import assert_close, random_field

NX, NY, NZ = 37, 29, 5  # awkward sizes


def _dev(rt, a):
    return cla.to_device(rt.queue, np.ascontiguousarray(a, dtype=np.float32))


def _line(a, b, n=16):
    s = np.linspace(0.0, 1.0, n)[:, None]
    return ((1 - s) * np.asarray(a, float) + s * np.asarray(b, float)).astype(np.float32)


@pytest.fixture(scope="module")
def interp(rt):
    return Interpolator(rt, (NZ, NY, NX))


def _lines():
    # D1's line vertical, D2's tilted and shifted
    return _line((10.0, 4.0), (11.0, 25.0)), _line((24.0, 5.0), (30.0, 24.0))


def test_intermediate_line_is_the_convex_combination():
    p, q = _lines()
    np.testing.assert_array_equal(intermediate_line(p, q, 0.0), p)
    np.testing.assert_array_equal(intermediate_line(p, q, 1.0), q)
    assert_close(intermediate_line(p, q, 0.25), 0.75 * p.astype(float) + 0.25 * q, name="r")


@pytest.mark.parametrize("t", [0.0, 1.0])
def test_end_points_reproduce_the_inputs(rt, rng, interp, t):
    p, q = _lines()
    a = random_field(rng, (NZ, NY, NX), 0.0, 1.0)
    b = random_field(rng, (NZ, NY, NX), 0.0, 1.0)
    # the map of the reproduced field is the identity to <= 1e-5 relative
    maps = interp.maps(p, q, t)
    ident = cell_centres(NX, NY)
    m = (maps[0] if t == 0.0 else maps[1]).get()
    assert np.abs(m - ident).max() <= 1e-5 * np.abs(ident).max()
    got = interp.frame(_dev(rt, a), _dev(rt, b), p, q, t).get()
    expected = a if t == 0.0 else b
    assert_close(got, expected, rtol=0, atol=1e-4 * expected.max(), name=f"t={t}")
    # and the other end differs: the no-op cannot pass
    other = b if t == 0.0 else a
    assert np.abs(got - other).max() > 0.1


@pytest.mark.parametrize("t", [0.0, 0.3, 0.5, 1.0])
def test_field_blended_with_itself_on_the_same_line_is_unchanged(rt, rng, interp, t):
    p, _ = _lines()
    d = random_field(rng, (NZ, NY, NX), 0.0, 1.0)
    dd = _dev(rt, d)
    got = interp.frame(dd, _dev(rt, d), p, p.copy(), t).get()
    assert_close(got, d, rtol=0, atol=1e-4 * d.max(), name="self blend")


def test_maps_are_exact_at_the_control_points(interp):
    """Backward map r -> p sends the intermediate handle r_i (a cell centre here) to p_i."""
    y = np.arange(4, 25, 2, dtype=np.float32) + 0.5
    p = np.stack([np.full_like(y, 8.5), y], axis=1)
    q = np.stack([np.full_like(y, 20.5), y + 0.0], axis=1)  # r at t=0.5: x = 14.5
    map1, map2 = (m.get() for m in interp.maps(p, q, 0.5))
    rows = (y - 0.5).astype(int)
    assert_close(map1[rows, 14], p, atol=1e-4, name="map1 at r_i")
    assert_close(map2[rows, 14], q, atol=1e-4, name="map2 at r_i")


def _plume(x_of_y, sigma=1.3):
    """A thin plume: Gaussian in x around x_of_y(y) in every row and slice."""
    xc = np.arange(NX) + 0.5
    yc = np.arange(NY) + 0.5
    img = np.exp(-0.5 * ((xc[None, :] - x_of_y(yc)[:, None]) / sigma) ** 2)
    return img.astype(np.float32)


@pytest.mark.parametrize("t", [0.25, 0.5, 0.75])
def test_plumes_meet_on_the_intermediate_line(rt, interp, t):
    y0, y1 = 3.0, 26.0
    x1, x2a, x2b = 9.0, 22.0, 30.0
    p = _line((x1, y0), (x1, y1))
    q = _line((x2a, y0), (x2b, y1))
    d1 = _plume(lambda y: np.full_like(y, x1))
    d2 = _plume(lambda y: x2a + (x2b - x2a) * (y - y0) / (y1 - y0))
    got = interp.frame(_dev(rt, np.broadcast_to(d1, (NZ, NY, NX))),
                       _dev(rt, np.broadcast_to(d2, (NZ, NY, NX))), p, q, t).get()
    plain = (1 - t) * d1 + t * d2
    xc = np.arange(NX) + 0.5
    rows = np.arange(int(y0) + 2, int(y1) - 2)
    yc = rows + 0.5
    r_x = (1 - t) * x1 + t * (x2a + (x2b - x2a) * (yc - y0) / (y1 - y0))
    for k in range(NZ):
        img = got[k, rows]
        centroid = (img * xc).sum(axis=1) / img.sum(axis=1)
        assert np.abs(centroid - r_x).max() < 0.5, f"slice {k}: centroid off the line r"
        # one peak at nearly full height, where the plain blend has two lower ghosts
        assert np.all(img.max(axis=1) > 0.85)
        if t == 0.5:
            assert np.all(img.max(axis=1) > 1.6 * plain[rows].max(axis=1))
    assert plain[rows].max() < max(t, 1 - t) + 0.05


def test_the_same_map_applies_to_every_slice(rt, rng, interp):
    p, q = _lines()
    img1 = random_field(rng, (NY, NX), 0.0, 1.0)
    img2 = random_field(rng, (NY, NX), 0.0, 1.0)
    scale = np.array([1.0, 0.5, 2.0, 0.0, 3.0], np.float32)[:, None, None]
    got = interp.frame(_dev(rt, img1 * scale), _dev(rt, img2 * scale), p, q, 0.4).get()
    base = got[0]
    assert np.abs(base - (0.6 * img1 + 0.4 * img2)).max() > 0.1, "the warp must move the field"
    for k in range(NZ):
        assert_close(got[k], scale[k] * base, rtol=1e-5, atol=1e-6, name=f"slice {k}")


def test_out_is_written_in_place(rt, rng, interp):
    p, q = _lines()
    a = _dev(rt, random_field(rng, (NZ, NY, NX)))
    out = cla.empty(rt.queue, (NZ, NY, NX), np.float32)
    assert interp.frame(a, a, p, q, 0.5, out=out) is out
    with pytest.raises(ValueError, match="out: must not be the same array as input d[12]"):
        interp.frame(a, a, p, q, 0.5, out=a)


def test_argument_errors_are_clear(rt, interp):
    p, q = _lines()
    d = cla.zeros(rt.queue, (NZ, NY, NX), np.float32)
    small = cla.zeros(rt.queue, (NZ, NY, NX - 1), np.float32)
    with pytest.raises(ValueError, match=r"q: expected as many control points as p \(16\), got 15"):
        interp.frame(d, d, p, q[:15], 0.5)
    with pytest.raises(ValueError, match=r"q: expected as many control points"):
        intermediate_line(p, q[:3], 0.5)
    with pytest.raises(ValueError, match=r"d2: expected shape \(5, 29, 37\), got \(5, 29, 36\)"):
        interp.frame(d, small, p, q, 0.5)
    with pytest.raises(ValueError, match=r"d1: expected shape"):
        interp.frame(small, d, p, q, 0.5)
    for bad in (-0.1, 1.5):
        with pytest.raises(ValueError, match=r"t: expected 0 <= t <= 1"):
            interp.frame(d, d, p, q, bad)
    with pytest.raises(ValueError, match="t: expected a finite number"):
        intermediate_line(p, q, float("nan"))
    with pytest.raises(ValueError, match=r"p: expected shape \(n, 2\)"):
        interp.frame(d, d, p[:, :1], q, 0.5)
    with pytest.raises(TypeError, match="d1: expected a pyopencl.array.Array"):
        interp.frame(np.zeros((NZ, NY, NX), np.float32), d, p, q, 0.5)
    # a line matched to itself reversed: r collapses to its midpoint at t = 0.5
    rev = np.array([[10, 4], [12, 8], [14, 12]], np.float32)
    with pytest.raises(ValueError, match="t: the intermediate line .* collapses"):
        interp.maps(rev, rev[::-1], 0.5)
    with pytest.raises(ValueError, match=r"shape: expected \(nz, ny, nx\)"):
        Interpolator(rt, (NY, NX))
    with pytest.raises(ValueError, match="variant: expected one of"):
        Interpolator(rt, (NZ, NY, NX), variant="bendy")


def test_backward_map_is_close_to_the_inverse_of_the_forward_map(rt):
    """How close MLS(r -> p) is to the inverse of MLS(p -> r): composing them, measured
    with the kernel on a 100 x 100 plane (numbers quoted in clfluid/deform/interpolate.py)."""
    from clfluid.deform.centre_line import resample
    from clfluid.deform.mls import MLSMap, grid

    mls = MLSMap(rt)
    p = resample([(30, 5), (30, 90)], 32)
    r = resample([(30, 5), (55, 50), (90, 90)], 32)
    pts = grid(100, 100)
    back = mls.evaluate(pts, r, p)                        # where each output cell reads
    there_and_back = mls.evaluate(back, p, r).get()      # carried forward again
    err = np.hypot(*(there_and_back - pts).T)
    near = np.min(np.hypot(pts[:, None, 0] - r[None, :, 0], pts[:, None, 1] - r[None, :, 1]), axis=1)
    at_handles = mls.evaluate(mls.evaluate(r, r, p), p, r).get()
    assert np.abs(at_handles - r).max() < 1e-3          # exact at the control points
    assert np.median(err[near < 2]) < 0.05               # measured 0.021 cells
    assert np.median(err[near < 10]) < 0.1               # measured 0.065 cells
    assert err.max() < 1.5                               # measured 0.90 cells, far from the line
    assert err.max() > 0.1                               # and it is not an exact inverse


def test_frame_device_with_every_frames_handles_in_one_buffer_matches_frame(rt, rng, interp):
    """The runner's batched path (frame_handles of all frames stacked, one upload) gives
    Interpolator.frame's result bit for bit, frame by frame."""
    from clfluid.deform.interpolate import frame_handles

    p, q = _lines()
    a = _dev(rt, random_field(rng, (NZ, NY, NX), 0.0, 1.0))
    b = _dev(rt, random_field(rng, (NZ, NY, NX), 0.0, 1.0))
    ts = [0.0, 0.35, 0.8]
    qs = [q + np.float32(k) for k in range(len(ts))]          # a line that drifts per frame
    handles = cla.to_device(rt.queue, np.concatenate([frame_handles(p, qk, t) for qk, t in zip(qs, ts)]))
    n = p.shape[0]
    outs = []
    for k, (qk, t) in enumerate(zip(qs, ts)):
        got = interp.frame_device(a, b, handles, 3 * n * k, n, t).get()
        np.testing.assert_array_equal(got, interp.frame(a, b, p, qk, t).get())
        outs.append(got)
    assert np.abs(outs[1] - outs[2]).max() > 0.1      # the frames differ: offsets are used
    with pytest.raises(ValueError, match="collapses to one point"):
        frame_handles(p, np.repeat(p[:1], n, axis=0), 1.0)
