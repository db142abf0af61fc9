"""clfluid.deform.curves: centre curves tracked from the source in any direction, their
widths and ends, and the station-by-station correspondence of two curves."""

import numpy as np
import pytest

from clfluid.deform import curves as cv
from clfluid.deform.centre_line import CentreLineError


def ridge_image(path, shape, sigma):
    """A Gaussian ridge of cross-section ``sigma`` along the polyline ``path``."""
    ny, nx = shape
    yy, xx = np.mgrid[0:ny, 0:nx] + 0.5
    pts = np.stack([xx.ravel(), yy.ravel()], axis=1)
    d2 = np.full(len(pts), np.inf)
    for a, b in zip(path[:-1], path[1:]):
        e = b - a
        u = np.clip(((pts - a) @ e) / (e @ e), 0.0, 1.0)
        d2 = np.minimum(d2, np.sum((pts - (a + u[:, None] * e)) ** 2, axis=1))
    return np.exp(-0.5 * d2 / sigma ** 2).reshape(ny, nx)


def arc(centre, radius, a0, a1, n=400):
    a = np.linspace(a0, a1, n)
    return np.stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)], axis=1)


def distance_to(points, path):
    dense = cv.resample_stations(path, 0.05)
    return np.min(np.linalg.norm(points[:, None, :] - dense[None], axis=2), axis=1)


def test_a_plume_bent_past_horizontal_is_followed_to_its_end():
    # up from (20, 10), then a quarter turn of radius 25 to the right and on downwards
    rise = np.array([[20.0, 10.0], [20.0, 40.0]])
    path = np.concatenate([rise, arc((45.0, 40.0), 25.0, np.pi, 0.25 * np.pi)[1:]])
    img = ridge_image(path, (90, 90), 2.0)
    c = cv.track(img, path[0], half_width=10.0, max_turn=0.1)
    assert c.end == "ended"
    true_len = np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1))
    along = np.arange(len(c.points)) * c.step
    assert np.max(distance_to(c.points[along <= true_len], path)) < 1.0
    # it went past horizontal: the last stations head downwards
    assert c.points[-1, 1] < c.points[-10, 1] - 3.0
    # and ends where the smoke thins out below 10 % of its line density: ~2 sigma past the ridge's end
    assert true_len - 1.0 < c.length < true_len + 2.5 * 2.0
    np.testing.assert_allclose(np.median(c.width), 2.0, rtol=0.15)
    spacing = np.linalg.norm(np.diff(c.points, axis=0), axis=1)
    np.testing.assert_allclose(spacing[:-1], c.step, atol=1e-3)   # chords of equal arcs


def test_a_plume_through_the_edge_is_leaving_not_ended():
    path = np.array([[10.0, 10.0], [70.0, 40.0]])             # crosses x = 50
    img = ridge_image(path, (60, 50), 1.5)
    c = cv.track(img, path[0], half_width=8.0)
    assert c.end == "leaving"
    assert c.points[-1, 0] > 47.0
    inside = ridge_image(np.array([[10.0, 10.0], [35.0, 22.5]]), (60, 50), 1.5)
    assert cv.track(inside, (10.0, 10.0), half_width=8.0).end == "ended"


def test_empty_or_unrisen_smoke_gives_a_stub_and_bad_starts_are_refused():
    stub = cv.track(np.zeros((20, 20)), (10.0, 5.0), half_width=4.0)
    assert len(stub.points) == 3 and stub.info.get("stub")
    with pytest.raises(CentreLineError, match="outside the view plane"):
        cv.track(np.ones((20, 20)), (25.0, 5.0), half_width=4.0)
    with pytest.raises(CentreLineError, match="2D depth-integrated image"):
        cv.track(np.ones((2, 20, 20)), (5.0, 5.0), half_width=4.0)


def _curve(points, end="ended", width=2.0):
    pts = cv.resample_stations(np.asarray(points, float), 1.0)
    return cv.Curve(pts, np.full(len(pts), width), np.ones(len(pts)), end, 1.0)


def test_fraction_correspondence_matches_fronts_whether_a_curve_ends_or_leaves():
    short = _curve([[0, 0], [0, 30]])
    long = _curve([[0, 0], [40, 40]])                        # length 56.6
    p, q, w1, w2 = cv.correspond(short, long)
    assert len(p) == len(q) == len(w1) == len(w2)
    np.testing.assert_allclose(p[-1], short.points[-1], atol=1e-9)    # front meets front
    np.testing.assert_allclose(q[-1], long.points[-1], atol=1e-9)
    # a curve leaving the grid is matched over its own length too
    p2, q2, _, _ = cv.correspond(_curve([[0, 0], [0, 30]], "leaving"), long)
    np.testing.assert_allclose(p2, p, atol=1e-12)
    np.testing.assert_allclose(q2, q, atol=1e-12)
    # arc rule: the same distance from the source on both
    pa, qa, _, _ = cv.correspond(short, long, rule="arc")
    k = 20
    assert np.linalg.norm(pa[k]) == pytest.approx(np.linalg.norm(qa[k]), abs=1e-6)
    with pytest.raises(CentreLineError, match="rule"):
        cv.correspond(short, long, rule="nearest")


def test_a_given_polyline_is_measured_in_the_image():
    path = np.array([[10.0, 5.0], [10.0, 39.5]])
    img = ridge_image(path, (40, 30), 3.0)
    c = cv.measured(img, path, half_width=12.0)
    assert c.end == "leaving"                                 # its last point is at the top edge
    np.testing.assert_allclose(np.median(c.width[5:-5]), 3.0, rtol=0.1)
    assert cv.measured(img, path[:, :] * [1, 0.5] + [0, 2], half_width=12.0).end == "ended"


def test_records_round_trip():
    c = _curve([[1, 2], [5, 9]], "leaving", 1.5)
    back = cv.Curve.from_record(c.to_record())
    np.testing.assert_allclose(back.points, c.points, atol=1e-4)
    assert back.end == "leaving" and back.step == c.step


def test_leaving_degree_grows_continuously_towards_the_edge():
    near = _curve([[10, 10], [10, 37]])          # ends 3 cells below the top of a 40-high plane
    far = _curve([[10, 10], [10, 20]])
    assert cv.leaving_degree(far, 30, 40, reach=6.0) == 0.0
    assert cv.leaving_degree(near, 30, 40, reach=6.0) == pytest.approx(0.5)
    assert cv.leaving_degree(_curve([[10, 10], [10, 20]], "leaving"), 30, 40, reach=6.0) == 1.0


def test_stretch_scales_the_in_between_curve_to_the_blended_length():
    from clfluid.deform.tube import frame_geometry

    up = cv.resample_stations(np.array([[0.0, 0.0], [0.0, 40.0]]), 1.0)
    side = cv.resample_stations(np.array([[0.0, 0.0], [40.0, 0.0]]), 1.0)
    w = np.ones(len(up))
    length = lambda c: np.sum(np.linalg.norm(np.diff(c, axis=0), axis=1))  # noqa: E731
    plain = frame_geometry(up, side, w, w, 0.5).r
    assert length(plain) == pytest.approx(40.0 / np.sqrt(2.0), rel=1e-6)       # the chord of the two
    full = frame_geometry(up, side, w, w, 0.5, stretch=1.0).r
    assert length(full) == pytest.approx(40.0, rel=1e-6)
    np.testing.assert_allclose(full[0], plain[0])
    half = frame_geometry(up, side, w, w, 0.5, stretch=0.5).r
    assert length(plain) < length(half) < length(full)


@pytest.mark.parametrize("pad", [1, 5])
def test_the_sampler_is_bilinear_with_zeros_outside(pad):
    """_Sampler against SciPy's linear map_coordinates of the zero-padded image, at
    random positions inside, near and beyond the edges (both the clamped path and the
    tracker's unclamped one within the padding)."""
    from scipy.ndimage import map_coordinates

    rng = np.random.default_rng(7)
    img = rng.random((13, 17))
    s = cv._Sampler(img, pad=pad)
    x = rng.uniform(-6.0, 23.0, 400)
    y = rng.uniform(-6.0, 19.0, 400)
    want = map_coordinates(img, [y - 0.5, x - 0.5], order=1, mode="grid-constant", cval=0.0)
    # far outside, positions are clamped 1e-9 short of the outer zero ring
    np.testing.assert_allclose(s(x, y), want, rtol=0, atol=1e-8)
    near = (x > 1.5 - pad) & (x < 17 + pad - 1.5) & (y > 1.5 - pad) & (y < 13 + pad - 1.5)
    got = s.unclamped(x[near] + s.shift, y[near] + s.shift)
    np.testing.assert_allclose(got, want[near], rtol=0, atol=1e-12)
    assert near.sum() > 50 and np.abs(want).max() > 0.5
