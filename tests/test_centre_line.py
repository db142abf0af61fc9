"""Centre lines: arc-length resampling, key frames, extraction from a density field."""

import numpy as np
import pytest

from clfluid.deform.centre_line import (CentreLineError, KeyframedLine, arc_length, check_inside, extract,
                                        resample)


def test_resample_spaces_points_equally_in_arc_length_and_keeps_the_ends():
    line = [(0.0, 0.0), (3.0, 0.0), (3.0, 4.0)]          # an L of length 7
    pts = resample(line, 8)
    assert pts.shape == (8, 2)
    np.testing.assert_allclose(pts[0], (0, 0))
    np.testing.assert_allclose(pts[-1], (3, 4))
    np.testing.assert_allclose(np.diff(arc_length(pts)), 1.0, atol=1e-12)  # exact on this L
    np.testing.assert_allclose(pts[3], (3.0, 0.0))


def test_two_lines_correspond_by_arc_length_fraction():
    a = resample([(10, 0), (10, 40)], 5)
    b = resample([(10, 0), (20, 10), (30, 20)], 5)
    fa = arc_length(a) / arc_length(a)[-1]
    fb = arc_length(b) / arc_length(b)[-1]
    np.testing.assert_allclose(fa, fb, atol=1e-12)


@pytest.mark.parametrize("line, n, message", [
    ([(1, 1)], 4, "at least 2 points"),
    ([(1, 1), (1, 1)], 4, "zero length"),
    ([(0, 0), (1, np.nan)], 4, "finite"),
    ([(0, 0), (1, 1)], 1, "integer >= 2"),
    ([(0, 0, 0), (1, 1, 1)], 4, r"shape \(m, 2\)"),
])
def test_bad_lines_are_refused(line, n, message):
    with pytest.raises(CentreLineError, match=message):
        resample(line, n)


def test_lines_leaving_the_view_plane_are_refused():
    check_inside([(0, 0), (10, 20)], 10, 20)
    with pytest.raises(CentreLineError, match=r"point 1 = \(11, 5\) leaves the view plane \[0, 10\] x \[0, 20\]"):
        check_inside([(1, 1), (11, 5)], 10, 20)


def test_key_frames_interpolate_linearly_and_hold_outside():
    line = KeyframedLine([(0, [(10, 0), (10, 20)]), (10, [(20, 0), (30, 20)])])
    np.testing.assert_allclose(line.at(-3, 3), resample([(10, 0), (10, 20)], 3))
    np.testing.assert_allclose(line.at(5, 3), [(15, 0), (17.5, 10), (20, 20)])
    np.testing.assert_allclose(line.at(99, 3), resample([(20, 0), (30, 20)], 3))
    with pytest.raises(CentreLineError, match="increase strictly"):
        KeyframedLine([(5, [(0, 0), (1, 1)]), (5, [(0, 0), (1, 2)])])


def tilted_plume(shape=(8, 40, 48), x0=12.0, slope=0.5, width=2.0, top=30):
    nz, ny, nx = shape
    y = np.arange(ny)[:, None] + 0.5
    x = np.arange(nx)[None, :] + 0.5
    centre = x0 + slope * (y - 0.5)
    img = np.exp(-0.5 * ((x - centre) / width) ** 2) * (y < top)
    return np.broadcast_to(img, shape).astype(np.float32) * np.linspace(0.5, 1.5, nz)[:, None, None]


def test_extract_recovers_a_tilted_plume_axis():
    d = tilted_plume()
    line = extract(d, smooth=0.0)
    assert line[0, 1] == 0.5 and line[-1, 1] == 29.5        # rows 0..29 carry smoke
    expected = 12.0 + 0.5 * (line[:, 1] - 0.5)
    assert np.abs(line[:, 0] - expected).max() < 0.05
    smooth = extract(d, smooth=2.0)                          # smoothing keeps a straight line straight
    assert np.abs(smooth[:, 0] - expected).max() < 0.05
    wiggly = d.copy()
    wiggly[:, ::2, :] = np.roll(d[:, ::2, :], 2, axis=2)     # every other row shifted by 2 cells
    raw, smoothed = extract(wiggly, smooth=0.0), extract(wiggly, smooth=2.0)
    assert np.abs(np.diff(raw[:, 0], 2)).max() > 3.0           # the raw centroid zig-zags
    assert np.abs(np.diff(smoothed[:, 0], 2)).max() < 0.5      # smoothing irons it out


def test_extract_along_x_for_trailing_smoke():
    d = np.transpose(tilted_plume(shape=(6, 48, 40)), (0, 2, 1))   # smoke trailing along x
    line = extract(d, axis="x", smooth=0.0)
    expected_y = 12.0 + 0.5 * (line[:, 0] - 0.5)
    assert np.abs(line[:, 1] - expected_y).max() < 0.05


def test_extract_refuses_an_empty_field():
    with pytest.raises(CentreLineError, match="no smoke"):
        extract(np.zeros((4, 5, 6)))
    with pytest.raises(CentreLineError, match="3D array"):
        extract(np.zeros((5, 6)))
