"""kernels/depth_curve.cl against clfluid.reference.depth_curve, and the lift of a
view-plane curve to 3D on smoke whose depth is known."""

import numpy as np
import pyopencl.array as cla
import pytest

from clfluid.deform.depth_curve import DepthCurve, lift_from_moments, resample_3d
from clfluid.reference import depth_curve as ref
from clfluid.testing import assert_close
from tests.conftest import AWKWARD


def _tube(shape, curve_xyz, width=2.0):
    """Smoke along a 3D curve: a Gaussian of the distance to its nearest station."""
    nz, ny, nx = shape
    z, y, x = np.meshgrid(np.arange(nz) + 0.5, np.arange(ny) + 0.5, np.arange(nx) + 0.5, indexing="ij")
    pts = np.stack([x, y, z], -1).reshape(-1, 3)
    d2 = np.full(len(pts), np.inf)
    for c in curve_xyz:
        d2 = np.minimum(d2, np.sum((pts - c) ** 2, axis=1))
    return np.exp(-0.5 * d2 / width ** 2).reshape(shape).astype(np.float32)


@pytest.mark.parametrize("res", AWKWARD)
def test_moments_match_reference(rt, rng, res):
    nx, ny, nz = res
    f = rng.standard_normal((nz, ny, nx)).astype(np.float32)     # negatives count as 0
    mass, moment = DepthCurve(rt).moments(cla.to_device(rt.queue, f))
    em, e1 = ref.depth_moments(f)
    assert_close(mass.get(), em, rtol=1e-5, atol=1e-5, name="mass")
    assert_close(moment.get(), e1, rtol=1e-5, atol=1e-4, name="moment")


def test_moments_of_a_single_slice_give_its_depth(rt):
    f = np.zeros((7, 11, 13), np.float32)
    f[4, 3:8, 2:9] = 2.5
    mass, moment = DepthCurve(rt).moments(cla.to_device(rt.queue, f))
    m0, m1 = mass.get(), moment.get()
    assert np.all(m0[3:8, 2:9] == 2.5) and np.count_nonzero(m0) == 5 * 7
    assert np.all(m1[3:8, 2:9] == 2.5 * 4.5)


def test_lift_recovers_the_depth_of_a_plume_bent_towards_the_camera(rt):
    shape = (24, 40, 30)
    y = np.linspace(4.0, 36.0, 60)
    truth = np.stack([10.0 + 0.2 * y, y, 18.0 - 0.3 * y], axis=1)      # z from 16.8 to 7.2
    f = _tube(shape, truth)
    lifted = DepthCurve(rt).lift(cla.to_device(rt.queue, f), truth[:, :2], resample=False)
    assert np.array_equal(lifted[:, :2], truth[:, :2])
    # away from the ends (where the window sees only one side of the plume)
    inner = slice(8, -8)
    assert np.max(np.abs(lifted[inner, 2] - truth[inner, 2])) < 0.3
    # the same with 3D resampling: equal 3D spacing, the same line
    res = DepthCurve(rt).lift(cla.to_device(rt.queue, f), truth[:, :2])
    step = np.linalg.norm(np.diff(res, axis=0), axis=1)
    assert np.ptp(step) < 1e-3 * step.mean()      # equal arc length; chords of a gentle bend
    assert np.max(np.abs(res[inner, 2] - (18.0 - 0.3 * res[inner, 1]))) < 0.3


def test_stations_without_smoke_lean_on_their_neighbours():
    ny, nx, nz = 20, 16, 12
    mass = np.zeros((ny, nx))
    moment = np.zeros((ny, nx))
    mass[:10, :] = 1.0
    moment[:10, :] = 3.5                      # depth 3.5 where there is smoke (rows < 10)
    curve = np.stack([np.full(20, 8.0), np.arange(20) + 0.5], axis=1)
    z = lift_from_moments(mass, moment, curve, depth=nz, smooth=0.0, resample=False)[:, 2]
    assert np.allclose(z, 3.5)                # the smokeless top holds the last depth seen
    empty = lift_from_moments(0 * mass, 0 * moment, curve, depth=nz, resample=False)[:, 2]
    assert np.all(empty == nz / 2.0)


def test_resample_3d_equal_spacing_and_ends():
    c = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 3.0, 4.0]])
    r = resample_3d(c, 7)
    assert np.allclose(np.linalg.norm(np.diff(r, axis=0), axis=1), 1.0)
    assert np.array_equal(r[0], c[0]) and np.allclose(r[-1], c[-1])


def test_lift_validates(rt):
    f = cla.zeros(rt.queue, (5, 6, 7), np.float32)
    d = DepthCurve(rt)
    with pytest.raises(ValueError, match="curve: expected an \\(m, 2\\)"):
        d.lift(f, np.zeros((5, 3)))
    with pytest.raises(ValueError, match="radius"):
        d.lift(f, np.ones((5, 2)), radius=0.0)
    with pytest.raises(ValueError, match="field: expected a 3D"):
        d.moments(cla.zeros(rt.queue, (5, 6), np.float32))
