"""kernels/track.cl (curve tracking on the device) against the host's steps
(clfluid.deform.curves._follow, plain NumPy), and the tracked curves' invariants."""

import numpy as np
import pytest

from clfluid.deform import curves as cv
from clfluid.deform.track import DeviceTracker
from tests.test_curves import arc, distance_to, ridge_image


@pytest.fixture(scope="module")
def tracker(rt):
    return DeviceTracker(rt)


def _cases():
    rise = np.array([[20.0, 10.0], [20.0, 40.0]])
    bent = np.concatenate([rise, arc((45.0, 40.0), 25.0, np.pi, 0.25 * np.pi)[1:]])   # past horizontal
    curl = np.concatenate([rise, arc((30.0, 40.0), 10.0, np.pi, -0.9 * np.pi)[1:]])    # comes back on itself
    edge = np.array([[10.0, 10.0], [70.0, 40.0]])                                       # leaves at x = 50
    return {
        "bent": (ridge_image(bent, (90, 90), 2.0), bent[0], dict(half_width=10.0, max_turn=0.1)),
        "curl": (ridge_image(curl, (70, 61), 1.5), curl[0], dict(half_width=6.0, max_turn=0.3, step=1.0)),
        "leaving": (ridge_image(edge, (60, 50), 1.5), edge[0], dict(half_width=8.0, step=2.0, threshold=0.1)),
        "empty": (np.zeros((20, 23)), (10.0, 5.0), dict(half_width=4.0)),
        "given direction": (ridge_image(edge, (60, 50), 1.5), edge[0], dict(half_width=8.0, direction=(1.0, 0.2))),
    }


@pytest.mark.parametrize("case", ["bent", "curl", "leaving", "empty", "given direction"])
def test_device_tracking_matches_the_host_steps(tracker, case):
    img, start, kw = _cases()[case]
    host = cv.track(img, start, **kw)
    dev = cv.track(img, start, device=tracker, **kw)
    assert dev.end == host.end and dev.points.shape == host.points.shape, case
    np.testing.assert_allclose(dev.points, host.points, rtol=0, atol=1e-9)
    np.testing.assert_allclose(dev.width, host.width, rtol=0, atol=1e-9)
    np.testing.assert_allclose(dev.mass, host.mass, rtol=1e-9, atol=1e-12)
    assert dev.info == host.info


def test_device_curves_follow_the_ridge_and_end_as_the_smoke_does(tracker):
    cases = _cases()
    img, start, kw = cases["bent"]
    c = cv.track(img, start, device=tracker, **kw)
    assert c.end == "ended" and len(c.points) > 40
    assert np.max(distance_to(c.points[:-4], np.concatenate([[start], c.points[-1:]]))) > 10, "it bends"
    img, start, kw = cases["leaving"]
    c = cv.track(img, start, device=tracker, **kw)
    assert c.end == "leaving" and c.points[-1, 0] > 47.0
    assert np.max(distance_to(c.points, np.array([[10.0, 10.0], [70.0, 40.0]]))) < 0.5
    img, start, kw = cases["curl"]
    c = cv.track(img, start, device=tracker, **kw)
    # it stops before running into its own rising part
    assert np.min(np.hypot(c.points[-1, 0] - 20.0, c.points[-1, 1] - np.linspace(10, 40, 31))) > 2.0
    assert cv.track(*cases["empty"][:2], device=tracker, **cases["empty"][2]).info.get("stub")


def test_the_tracker_reuses_its_buffers_across_image_sizes(tracker):
    small, start, kw = _cases()["leaving"]
    big, bstart, bkw = _cases()["bent"]
    for img, s, k in ((small, start, kw), (big, bstart, bkw), (small, start, kw)):
        np.testing.assert_allclose(cv.track(img, s, device=tracker, **k).points, cv.track(img, s, **k).points,
                                   rtol=0, atol=1e-9)


def test_curves_tracked_side_by_side_in_one_launch_match_each_tracked_alone(tracker):
    bent_img, start, kw = _cases()["bent"]
    other = ridge_image(np.array([[30.0, 10.0], [60.0, 80.0]]), bent_img.shape, 2.5)
    images, starts = [bent_img, other, np.zeros_like(bent_img)], [start, (30.0, 10.0), (40.0, 5.0)]
    together = cv.track_many(images, starts, device=tracker, **kw)
    alone = [cv.track(im, s, **kw) for im, s in zip(images, starts)]
    assert [c.end for c in together] == [c.end for c in alone] and together[2].info.get("stub")
    for a, b in zip(together, alone):
        np.testing.assert_allclose(a.points, b.points, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.width, b.width, rtol=0, atol=1e-9)
    assert not np.allclose(together[0].points[:10], together[1].points[:10]), "each curve its own image"
    # images of different shapes: one launch each, the same curves
    mixed = cv.track_many([bent_img, bent_img[:60]], [start, start], device=tracker, **kw)
    np.testing.assert_allclose(mixed[0].points, alone[0].points, rtol=0, atol=1e-9)
