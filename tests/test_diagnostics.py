"""kernels/diagnostics.cl against clfluid.reference.diagnostics."""

import numpy as np
import pyopencl.array as cla
import pytest

from clfluid.reference import diagnostics as ref
from clfluid.sim.diagnostics import Diagnostics
from clfluid.sim.grid import Grid
from clfluid.testing import assert_close, random_field
from tests.conftest import AWKWARD


def _velocity(rt, rng, g):
    host = [random_field(rng, s) for s in (g.u_shape, g.v_shape, g.w_shape)]
    return host, [cla.to_device(rt.queue, a) for a in host]


@pytest.mark.parametrize("res", AWKWARD)
def test_cell_centred_velocity_matches_reference(rt, rng, res):
    g = Grid(*res)
    host, dev = _velocity(rt, rng, g)
    got = Diagnostics(rt, g).cell_centred_velocity(*dev)
    for name, a, e in zip("xyz", got, ref.cell_centred_velocity(*host)):
        assert_close(a.get(), e, name=f"v{name}")


@pytest.mark.parametrize("res", AWKWARD)
def test_probe_speed_matches_reference_at_corners_and_inside(rt, rng, res):
    g = Grid(*res)
    host, dev = _velocity(rt, rng, g)
    cells = [(0, 0, 0), (g.nx - 1, g.ny - 1, g.nz - 1), (g.nx // 2, g.ny // 3, g.nz - 2)]
    record = cla.zeros(rt.queue, len(cells), np.float32)
    diag = Diagnostics(rt, g)
    for slot, cell in enumerate(cells):
        diag.probe_speed(*dev, cell, record, slot)
    assert_close(record.get(), [ref.probe_speed(*host, c) for c in cells], name="probe")


def test_uniform_flow_probe_reads_its_speed_and_rejects_outside_cells(rt):
    g = Grid(13, 11, 7)
    u = cla.to_device(rt.queue, np.full(g.u_shape, 3.0, np.float32))
    v = cla.to_device(rt.queue, np.full(g.v_shape, 4.0, np.float32))
    w = cla.zeros(rt.queue, g.w_shape, np.float32)
    record = cla.zeros(rt.queue, 1, np.float32)
    diag = Diagnostics(rt, g)
    diag.probe_speed(u, v, w, (5, 5, 3), record, 0)
    assert record.get()[0] == pytest.approx(5.0)
    with pytest.raises(ValueError, match="probe cell"):
        diag.probe_speed(u, v, w, (13, 0, 0), record, 0)
