"""kernels/boundary.cl against clfluid.reference.boundary, and what apply() may touch."""

import numpy as np
import pyopencl.array as cla
import pytest

from clfluid.reference import boundary as ref
from clfluid.sim.boundary import BoundaryConditions
from clfluid.sim.grid import Boundaries, Grid
from clfluid.testing import assert_close, random_field
from tests.conftest import AWKWARD

MIXED = Boundaries(xlo="wall", xhi="open", ylo="wall", yhi="open", zlo="open", zhi="wall")


def _flags(rng, g, p=0.15):
    return (rng.random(g.shape) < p).astype(np.uint8)


def _velocity(rt, rng, g):
    # offset away from 0 so that "set to 0" is always a visible change
    host = [random_field(rng, s, 1.0, 2.0) for s in (g.u_shape, g.v_shape, g.w_shape)]
    return host, [cla.to_device(rt.queue, a) for a in host]


@pytest.mark.parametrize("res", AWKWARD)
@pytest.mark.parametrize("bounds", [Boundaries(), MIXED], ids=["walls", "mixed"])
def test_fixed_face_masks_match_reference(rt, rng, res, bounds):
    g = Grid(*res)
    flags = _flags(rng, g)
    got = BoundaryConditions(rt, g, bounds, flags).fixed_face_masks()
    for name, a, e in zip("uvw", got, ref.fixed_face_masks(g, bounds, flags)):
        assert a.dtype == bool and a.shape == e.shape, name
        assert np.array_equal(a, e), f"{name}: {np.argwhere(a != e)[:5].tolist()}"


@pytest.mark.parametrize("res", AWKWARD)
@pytest.mark.parametrize("inflow", [0.0, 2.5])
def test_apply_matches_reference(rt, rng, res, inflow):
    g = Grid(*res)
    flags = _flags(rng, g)
    host, dev = _velocity(rt, rng, g)
    BoundaryConditions(rt, g, MIXED, flags).apply(*dev, inflow_u=inflow)
    for name, a, e in zip("uvw", dev, ref.apply(*host, g, MIXED, flags, inflow_u=inflow)):
        assert_close(a.get(), e, rtol=0, atol=0, name=name)


@pytest.mark.parametrize("bounds", [Boundaries(), MIXED], ids=["walls", "mixed"])
def test_apply_zeroes_exactly_the_fixed_faces(rt, rng, bounds):
    g = Grid(13, 11, 7)
    flags = _flags(rng, g)
    bc = BoundaryConditions(rt, g, bounds, flags)
    host, dev = _velocity(rt, rng, g)
    bc.apply(*dev)
    for name, before, after, fixed in zip("uvw", host, dev, bc.fixed_face_masks()):
        after = after.get()
        assert fixed.any(), name
        assert np.all(after[fixed] == 0.0), name
        assert np.array_equal(after[~fixed], before[~fixed]), f"{name}: a free face changed"


def test_masks_without_obstacles_are_the_wall_planes(rt):
    g = Grid(13, 11, 7)
    mu, mv, mw = BoundaryConditions(rt, g, MIXED).fixed_face_masks()
    assert mu[:, :, 0].all() and not mu[:, :, 1:].any()        # xlo wall, xhi open
    assert mv[:, 0, :].all() and not mv[:, 1:, :].any()        # floor wall, ceiling open
    assert mw[-1].all() and not mw[:-1].any()                  # zlo open, zhi wall


def test_solid_cell_fixes_its_six_faces(rt):
    g = Grid(13, 11, 7)
    flags = np.zeros(g.shape, np.uint8)
    flags[3, 4, 5] = 1  # cell (x=5, y=4, z=3)
    bc = BoundaryConditions(rt, g, Boundaries(*(["open"] * 6)), flags)
    mu, mv, mw = bc.fixed_face_masks()
    assert np.argwhere(mu).tolist() == [[3, 4, 5], [3, 4, 6]]
    assert np.argwhere(mv).tolist() == [[3, 4, 5], [3, 5, 5]]
    assert np.argwhere(mw).tolist() == [[3, 4, 5], [4, 4, 5]]


def test_inflow_sets_exactly_the_xlo_faces_of_fluid_cells(rt, rng):
    g = Grid(13, 11, 7)
    flags = np.zeros(g.shape, np.uint8)
    flags[2, 3, 0] = 1  # a solid cell on the inflow wall blocks its face
    bc = BoundaryConditions(rt, g, MIXED, flags)
    host, dev = _velocity(rt, rng, g)
    bc.apply(*dev, inflow_u=3.0)
    u = dev[0].get()
    expected = np.full(g.shape[:2], 3.0, np.float32)
    expected[2, 3] = 0.0
    assert np.array_equal(u[:, :, 0], expected)
    fixed = bc.fixed_face_masks()[0]
    inner = fixed.copy()
    inner[:, :, 0] = False
    assert np.all(u[inner] == 0.0)                        # other fixed faces: 0
    assert np.array_equal(u[~fixed], host[0][~fixed])     # free faces untouched


def test_inflow_needs_a_wall_and_shapes_are_checked(rt):
    g = Grid(13, 11, 7)
    bc = BoundaryConditions(rt, g, Boundaries(xlo="open"))
    u, v, w = (cla.zeros(rt.queue, s, np.float32) for s in (g.u_shape, g.v_shape, g.w_shape))
    with pytest.raises(ValueError, match="inflow_u.*xlo"):
        bc.apply(u, v, w, inflow_u=1.0)
    bc.apply(u, v, w)  # no inflow on an open xlo is fine
    with pytest.raises(ValueError, match="v: expected shape"):
        bc.apply(u, w, w)
    with pytest.raises(ValueError, match="flags"):
        BoundaryConditions(rt, g, Boundaries(), np.zeros((7, 11, 12), np.uint8))
