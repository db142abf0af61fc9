"""The validation metrics against independent computations and values their definitions predict."""

import math

import numpy as np
import pytest

from clfluid.validation import metrics as M

SHAPE = (7, 13, 11)     # (nz, ny, nx), awkward sizes


def _box(shape, z, y, x, value=1.0):
    d = np.zeros(shape)
    d[z[0]:z[1], y[0]:y[1], x[0]:x[1]] = value
    return d


def _loops_rel_l1(a, r):
    """Plain loops, no NumPy reductions: the definition written out."""
    num = den = 0.0
    for idx in np.ndindex(r.shape):
        num += abs(float(a[idx]) - float(r[idx]))
        den += abs(float(r[idx]))
    return num / den


def test_a_field_against_itself_scores_zero_distance_and_full_overlap():
    rng = np.random.default_rng(11)
    d = rng.random(SHAPE) ** 3
    got = M.frame_metrics(d, d)
    assert got == {"image_l1": 0.0, "volume_l1": 0.0, "iou": 1.0, "centroid_cells": 0.0, "mass_ratio": 1.0,
                   "detail": 1.0}


def test_relative_l1_matches_the_definition_written_as_loops():
    rng = np.random.default_rng(12)
    r = rng.random(SHAPE).astype(np.float32)
    a = r + rng.normal(0, 0.2, SHAPE).astype(np.float32)
    assert M.volume_rel_l1(a, r) == pytest.approx(_loops_rel_l1(a, r), rel=1e-9)
    img_a = np.array([[sum(a[k, j, i] for k in range(SHAPE[0])) for i in range(SHAPE[2])] for j in range(SHAPE[1])])
    img_r = np.array([[sum(r[k, j, i] for k in range(SHAPE[0])) for i in range(SHAPE[2])] for j in range(SHAPE[1])])
    assert M.image_rel_l1(a, r) == pytest.approx(_loops_rel_l1(img_a, img_r), rel=1e-6)
    # depth integration lets opposite errors on one line of sight cancel: image <= 3D
    assert M.image_rel_l1(a, r) < M.volume_rel_l1(a, r)


def test_crossfade_of_two_disjoint_blobs_gives_the_distances_its_definition_predicts():
    a = _box(SHAPE, (1, 5), (2, 6), (1, 4))            # D1 = the reference
    b = _box(SHAPE, (1, 5), (2, 6), (6, 9))            # D2: the same box 5 cells to the right
    fade = M.crossfade(a, b, 0.5)
    np.testing.assert_array_equal(fade, 0.5 * a + 0.5 * b)
    got = M.frame_metrics(fade, a)
    # half of the reference missing (0.5) plus half a box where there is none (0.5)
    assert got["volume_l1"] == pytest.approx(1.0)
    assert got["image_l1"] == pytest.approx(1.0)       # the boxes do not overlap along z either
    # both half-density boxes are above 5 % of the reference's peak: mask A u B against A
    assert got["iou"] == pytest.approx(0.5)
    assert got["centroid_cells"] == pytest.approx(2.5)  # the mid-point of the two box centres
    assert got["mass_ratio"] == pytest.approx(1.0)
    # t = 0.2: |0.8 - 1| + 0.2 of a box against one box
    assert M.volume_rel_l1(M.crossfade(a, b, 0.2), a) == pytest.approx(0.4)
    assert M.centroid_distance(M.crossfade(a, b, 0.2), a) == pytest.approx(1.0)


def test_centroid_is_the_centre_of_a_box_in_cells_x_y_z():
    d = _box(SHAPE, (2, 5), (3, 10), (1, 6))
    np.testing.assert_allclose(M.centroid(d), [3.0, 6.0, 3.0])
    assert M.centroid_distance(np.roll(d, 2, axis=1), d) == pytest.approx(2.0)   # y
    assert M.centroid_distance(np.roll(d, 1, axis=0), d) == pytest.approx(1.0)   # z
    assert np.isnan(M.centroid(np.zeros(SHAPE))).all()


def test_the_mask_threshold_is_relative_to_the_reference():
    ref = _box(SHAPE, (0, 7), (1, 5), (1, 5)) + _box(SHAPE, (0, 7), (7, 9), (6, 10), value=0.08)
    # 16 pixels dense, 8 faint (0.08 of the peak) in the reference image
    assert M.iou(ref, ref) == 1.0
    half = 0.5 * ref            # faint part at 0.04 of the reference's peak: under 5 %, not smoke
    assert M.iou(half, ref) == pytest.approx(16 / 24)
    assert M.iou(half, ref, fraction=0.01) == 1.0
    # the candidate's own peak does not move the threshold
    assert M.iou(10 * ref, ref) == 1.0
    assert M.mass_ratio(half, ref) == pytest.approx(0.5)


def test_an_empty_reference_has_no_relative_distance():
    d = _box(SHAPE, (1, 3), (1, 3), (1, 3))
    z = np.zeros(SHAPE)
    got = M.frame_metrics(d, z)
    assert math.isnan(got["image_l1"]) and math.isnan(got["volume_l1"]) and math.isnan(got["iou"])
    assert math.isnan(got["mass_ratio"]) and math.isnan(got["centroid_cells"])


def test_shapes_are_checked_with_both_shapes_in_the_message():
    with pytest.raises(ValueError, match=r"candidate has shape \(7, 13, 10\), the reference \(7, 13, 11\)"):
        M.volume_rel_l1(np.zeros((7, 13, 10)), np.ones(SHAPE))
    with pytest.raises(ValueError, match=r"3 dimensions\), got shape \(13, 11\)"):
        M.image_rel_l1(np.ones((13, 11)), np.ones(SHAPE))


def test_mass_loss_floor_follows_its_formula():
    m1, m2, mr = np.array([10.0, 10.0, 8.0]), np.array([10.0, 4.0, 0.0]), np.array([10.0, 10.0, 0.0])
    got = M.mass_loss_floor(m1, m2, mr, 0.5)
    assert got[0] == 0.0                       # the blend has all the reference's smoke
    assert got[1] == pytest.approx(1 - 7 / 10)  # D2 lost 60 % of its smoke: the blend has 70 %
    assert np.isnan(got[2])
    assert M.mass_loss_floor(10.0, 4.0, 10.0, 1.0) == pytest.approx(0.6)


def test_window_median_picks_the_inclusive_frame_range_and_skips_missing_values():
    frames = list(range(10))
    values = [float(f) for f in frames]
    assert M.window_median(values, frames, (2, 5)) == 3.5
    assert M.window_median(values, frames, (3, 3)) == 3.0
    values[4] = float("nan")
    values[5] = None
    assert M.window_median(values, frames, (2, 6)) == 3.0     # median of 2, 3, 6
    assert M.window_median(values, frames, (20, 30)) is None
    with pytest.raises(ValueError, match="3 values for 10 frames"):
        M.window_median([1, 2, 3], frames, (0, 9))


def test_frame_metrics_with_a_cached_reference_equal_the_single_metric_functions():
    rng = np.random.default_rng(13)
    z, y, x = np.indices(SHAPE)
    r = np.exp(-((x - 4.0) ** 2 + (y - 6.0) ** 2 + (z - 3.0) ** 2) / 6.0) * (1 + 0.1 * rng.random(SHAPE))
    a = np.roll(r, 3, axis=2) * 0.7 + 0.01 * rng.random(SHAPE)
    got = M.frame_metrics(a, M.Reference(r))
    want = {"image_l1": M.image_rel_l1(a, r), "volume_l1": M.volume_rel_l1(a, r), "iou": M.iou(a, r),
            "centroid_cells": M.centroid_distance(a, r), "mass_ratio": M.mass_ratio(a, r),
            "detail": M.detail(a, r)}
    assert got == pytest.approx(want, rel=1e-12)
    assert 0 < got["iou"] < 1 and got["centroid_cells"] > 1 and got["mass_ratio"] < 1


def _blur_by_loops(img, sigma):
    """The Gaussian blur written out: a normalised kernel to 4 sigma, edges mirrored
    (d c b a | a b c d), one axis after the other."""
    radius = int(4 * sigma + 0.5)
    k = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    k /= k.sum()
    out = np.asarray(img, np.float64)
    for axis in (0, 1):
        pad = [(0, 0), (0, 0)]
        pad[axis] = (radius, radius)
        p = np.pad(out, pad, mode="symmetric")
        res = np.zeros_like(out)
        for idx in np.ndindex(out.shape):
            acc = 0.0
            for o in range(-radius, radius + 1):
                src = list(idx)
                src[axis] += radius + o
                acc += k[o + radius] * p[tuple(src)]
            res[idx] = acc
        out = res
    return out


def test_detail_is_the_share_of_fine_structure_against_the_references():
    rng = np.random.default_rng(14)
    z, y, x = np.indices(SHAPE)
    smooth = np.exp(-((x - 5.0) ** 2 + (y - 6.0) ** 2) / 40.0)
    r = smooth * (0.5 + rng.random(SHAPE[1:]))          # the same grain on every slice: in the image
    img = r.sum(axis=0)
    want = np.abs(img - _blur_by_loops(img, M.DETAIL_SIGMA)).sum() / img.sum()
    assert M.high_frequency(img) == pytest.approx(want, rel=1e-9)
    # a blurred candidate has less, a flat one none, a sharper one more
    assert M.detail(smooth, r) < 0.5
    assert M.detail(np.ones(SHAPE), r) == pytest.approx(0.0, abs=1e-12)
    sharper = r.copy()
    sharper[:, ::2, ::2] = 0.0
    assert M.detail(sharper, r) > 1.2
    assert M.detail(3.0 * r, r) == pytest.approx(1.0)  # a scale change is no detail
    assert math.isnan(M.detail(r, np.zeros(SHAPE)))
    with pytest.raises(ValueError, match="expected a 2D image"):
        M.high_frequency(r)
