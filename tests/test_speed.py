"""clfluid.deform.speed: playback schedules for speed matching and fractional sampling."""

import numpy as np
import pyopencl.array as cla
import pytest

from clfluid.deform.speed import playback_indices, sample


def _reads_within(s, n1, n2):
    assert s.index1.shape == s.index2.shape == (s.n_out,)
    assert s.index1[0] == 0 and s.index2[0] == 0
    assert s.index1.max() <= n1 - 1 and s.index2.max() <= n2 - 1
    assert np.all(np.diff(s.index1) > 0) and np.all(np.diff(s.index2) > 0)


@pytest.mark.parametrize("v1, v2, n1, n2", [
    (2.0, 1.0, 40, 60), (1.0, 3.0, 90, 20), (0.7, 1.3, 50, 50), (3.0, 1.0, 4, 100),
])
def test_paper_mode_plays_d1_at_v2_over_v1(v1, v2, n1, n2):
    s = playback_indices(n1, n2, v1, v2)
    k = np.arange(s.n_out)
    np.testing.assert_array_equal(s.index1, k * (v2 / v1))
    np.testing.assert_array_equal(s.index2, k)
    np.testing.assert_array_equal(s.rate1, v2 / v1)
    assert s.t is None and s.mode == "paper"
    _reads_within(s, n1, n2)
    # maximal: the next output frame would read past one input's last frame
    nxt = s.n_out
    assert nxt * (v2 / v1) > n1 - 1 + 1e-9 or nxt > n2 - 1
    assert s.limited_by == ("D1" if nxt * (v2 / v1) > n1 - 1 + 1e-9 else "D2")


def test_paper_mode_exact_end_is_kept():
    # 9 * (1/3) lands on the last frame of a 4-frame D1 (up to rounding): 10 frames
    s = playback_indices(4, 100, 3.0, 1.0)
    assert s.n_out == 10 and s.index1[-1] == 3.0 and s.limited_by == "D1"


def test_equal_speeds_give_the_identity_schedule():
    s = playback_indices(30, 25, 1.7, 1.7)
    np.testing.assert_array_equal(s.index1, np.arange(25))
    np.testing.assert_array_equal(s.index2, np.arange(25))
    assert s.n_out == 25 and s.limited_by == "D2"
    si = playback_indices(30, 25, 1.7, 1.7, mode="interpolated", t=0.3)
    np.testing.assert_allclose(si.index1, np.arange(25), rtol=0, atol=1e-12)
    np.testing.assert_allclose(si.index2, np.arange(25), rtol=0, atol=1e-12)


def test_n_out_caps_the_length():
    s = playback_indices(100, 100, 1.0, 2.0, n_out=7)
    assert s.n_out == 7 and s.limited_by == "n_out"
    np.testing.assert_array_equal(s.index1, 2.0 * np.arange(7))


def test_interpolated_mode_at_the_end_points_is_each_sequence_at_its_own_speed():
    v1, v2, n1, n2 = 2.0, 0.5, 40, 70
    s0 = playback_indices(n1, n2, v1, v2, mode="interpolated", t=0.0)
    np.testing.assert_array_equal(s0.index1, np.arange(s0.n_out))  # D1 at its own speed
    np.testing.assert_allclose(s0.index2, np.arange(s0.n_out) * v1 / v2, rtol=1e-12)
    assert s0.n_out == 18 and s0.limited_by == "D2"  # 17 * 4 = 68 <= 69 < 72
    s1 = playback_indices(n1, n2, v1, v2, mode="interpolated", t=1.0)
    np.testing.assert_array_equal(s1.index2, np.arange(s1.n_out))  # D2 at its own speed
    np.testing.assert_allclose(s1.index1, np.arange(s1.n_out) * v2 / v1, rtol=1e-12)
    assert s1.n_out == n2 and s1.limited_by == "D2"


def test_interpolated_mode_with_t_per_frame():
    v1, v2 = 1.0, 3.0
    t = np.linspace(0.0, 1.0, 12)
    s = playback_indices(200, 200, v1, v2, mode="interpolated", t=t)
    assert s.n_out == 12 and s.limited_by == "t"
    vt = (1 - t) * v1 + t * v2
    # independent of the implementation: index[k] = sum over m < k of v_t[m] / v
    expect1 = np.array([sum(vt[:k]) / v1 for k in range(12)])
    expect2 = np.array([sum(vt[:k]) / v2 for k in range(12)])
    np.testing.assert_allclose(s.index1, expect1, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(s.index2, expect2, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(s.t, t)


@pytest.mark.parametrize("t", [0.2, 0.5, np.linspace(1.0, 0.0, 500)])
@pytest.mark.parametrize("v1, v2, n1, n2", [(1.0, 2.5, 60, 35), (1.9, 0.4, 20, 200)])
def test_interpolated_never_reads_past_and_is_maximal(t, v1, v2, n1, n2):
    s = playback_indices(n1, n2, v1, v2, mode="interpolated", t=t)
    _reads_within(s, n1, n2)
    ts = np.broadcast_to(np.asarray(t, float), (s.n_out + 1,)) if np.ndim(t) == 0 else t
    vt = (1 - ts[: s.n_out]) * v1 + ts[: s.n_out] * v2
    nxt1 = s.index1[-1] + vt[-1] / v1
    nxt2 = s.index2[-1] + vt[-1] / v2
    assert nxt1 > n1 - 1 or nxt2 > n2 - 1, "one more frame would still fit"
    assert s.limited_by == ("D1" if nxt1 > n1 - 1 + 1e-9 else "D2")


def test_single_frame_inputs():
    s = playback_indices(1, 1, 1.0, 2.0)
    assert s.n_out == 1 and s.index1.tolist() == [0.0] and s.index2.tolist() == [0.0]


def test_sample_is_linear_between_neighbours_and_exact_at_integers(rng):
    frames = [rng.standard_normal((3, 4, 5)).astype(np.float32) for _ in range(6)]
    calls = []

    def getter(i):
        calls.append(i)
        return frames[i]

    for i in range(6):
        assert sample(getter, float(i)) is frames[i]  # the frame itself, no arithmetic
    got = sample(getter, 2.25)
    assert got.dtype == np.float32
    np.testing.assert_allclose(got, 0.75 * frames[2].astype(float) + 0.25 * frames[3], rtol=1e-6, atol=1e-6)
    # a sequence clamps at its last frame
    assert sample(frames, 7.5) is frames[5]
    assert sample(getter, 9.0, n_frames=6) is frames[5]


def test_sample_device_frames(rt, rng):
    host = [rng.standard_normal((4, 7)).astype(np.float32) for _ in range(3)]
    dev = [cla.to_device(rt.queue, h) for h in host]
    got = sample(dev, 1.6)
    assert isinstance(got, cla.Array) and got.dtype == np.float32
    np.testing.assert_allclose(got.get(), 0.4 * host[1].astype(float) + 0.6 * host[2], rtol=1e-6, atol=1e-6)
    assert sample(dev, 1.0) is dev[1]


def test_schedule_drives_sample(rng):
    frames = np.cumsum(np.ones((10, 2), np.float32), axis=0) - 1  # frame i is all i
    s = playback_indices(10, 10, 2.0, 0.75)
    for x in s.index1:
        np.testing.assert_allclose(sample(frames, x), [x, x], rtol=1e-6)


def test_argument_errors_are_clear():
    with pytest.raises(ValueError, match="v1: expected a speed > 0, got 0"):
        playback_indices(10, 10, 0, 1.0)
    with pytest.raises(ValueError, match="v2: expected a speed > 0"):
        playback_indices(10, 10, 1.0, -2.0)
    with pytest.raises(ValueError, match="v2: expected a finite number"):
        playback_indices(10, 10, 1.0, float("inf"))
    with pytest.raises(ValueError, match="n_frames_1: expected >= 1, got 0"):
        playback_indices(0, 10, 1.0, 1.0)
    with pytest.raises(TypeError, match="n_frames_2: expected an int"):
        playback_indices(10, 2.5, 1.0, 1.0)
    with pytest.raises(ValueError, match=r"mode: expected one of \['paper', 'interpolated'\], got 'fast'"):
        playback_indices(10, 10, 1.0, 1.0, mode="fast")
    with pytest.raises(ValueError, match="t: expected a number or an array"):
        playback_indices(10, 10, 1.0, 1.0, mode="interpolated")
    with pytest.raises(ValueError, match="t: expected 0 <= t <= 1, got 1.5"):
        playback_indices(10, 10, 1.0, 1.0, mode="interpolated", t=1.5)
    with pytest.raises(ValueError, match=r"t: expected finite values in \[0, 1\]"):
        playback_indices(10, 10, 1.0, 1.0, mode="interpolated", t=[0.0, 2.0])
    with pytest.raises(ValueError, match="t: only used with mode='interpolated'"):
        playback_indices(10, 10, 1.0, 1.0, t=0.5)
    with pytest.raises(ValueError, match="n_out: expected >= 1"):
        playback_indices(10, 10, 1.0, 1.0, n_out=0)
    with pytest.raises(ValueError, match="index: expected >= 0"):
        sample([np.zeros(2)], -0.5)
    with pytest.raises(TypeError, match="frames_getter: expected a callable"):
        sample(3, 0.0)
