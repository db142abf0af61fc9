"""Advection kernels versus the NumPy reference, plus invariants of advection."""

import numpy as np
import pyopencl.array as cla
import pytest

from clfluid.reference import advect as ref
from clfluid.sim.advect import Advector
from clfluid.sim.grid import Boundaries, Grid
from clfluid.testing import assert_close, random_field

from tests.conftest import AWKWARD

SCHEMES = ["semi-lagrangian", "maccormack"]
H = 0.05  # cell size (m)
DT = 0.04  # s; with |U| < 1.5 m/s the departure points are up to 1.2 cells away


def _dev(rt, a):
    return cla.to_device(rt.queue, np.ascontiguousarray(a, dtype=np.float32))


def _velocity(rng, grid, scale=1.5):
    shapes = (grid.u_shape, grid.v_shape, grid.w_shape)
    return tuple(random_field(rng, s, -scale, scale) for s in shapes)


def _limiter_ambiguous(u, v, w, shape, offset, dt_h):
    """Samples whose departure point lies within 1e-4 of a lattice plane: there the
    MacCormack limiter's 8 samples (and hence the clamp) may differ between the float32
    kernel and the float64 reference, a jump rather than a rounding error."""
    pos = ref.sample_positions(shape, offset)
    src = ref.backtrace(u, v, w, pos, dt_h)
    amb = np.zeros(shape, bool)
    for c, o, n in zip(src, offset, (shape[2], shape[1], shape[0])):
        lc = c - o
        m = np.round(lc)
        amb |= (np.abs(lc - m) < 1e-4) & (m >= 1) & (m <= n - 1)
    return amb


def _compare(actual, expected, name, ambiguous=None, atol=5e-5):
    if ambiguous is not None:
        assert ambiguous.mean() < 0.01, f"{name}: too many ambiguous samples"
        actual = np.where(ambiguous, expected, actual)
    assert_close(actual, expected, rtol=1e-5, atol=atol, name=name)


# ------------------------------------------------------------------ kernels vs reference

@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("res", AWKWARD)
def test_scalar_matches_reference(rt, rng, res, scheme):
    g = Grid(*res, h=H)
    q = random_field(rng, g.shape)
    u, v, w = _velocity(rng, g)
    adv = Advector(rt, g, Boundaries(), scheme=scheme)
    got = adv.advect_scalar(_dev(rt, q), _dev(rt, u), _dev(rt, v), _dev(rt, w), DT).get()
    exp = ref.advect_scalar(q, u, v, w, DT, H, scheme=scheme)
    amb = None
    if scheme == "maccormack":
        amb = _limiter_ambiguous(u, v, w, g.shape, ref.OFFSETS["scalar"], DT / H)
    _compare(got, exp, f"{scheme} scalar {res}", amb)


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("res", AWKWARD)
def test_two_scalars_match_reference_and_single_calls(rt, rng, res, scheme):
    g = Grid(*res, h=H)
    q1 = random_field(rng, g.shape)
    q2 = random_field(rng, g.shape, 0.0, 300.0)
    vel = _velocity(rng, g)
    dvel = [_dev(rt, c) for c in vel]
    adv = Advector(rt, g, Boundaries(), scheme=scheme)
    d1, d2 = _dev(rt, q1), _dev(rt, q2)
    o1, o2 = adv.advect_scalars(d1, d2, *dvel, DT)
    o1, o2 = o1.get(), o2.get()
    amb = None
    if scheme == "maccormack":
        amb = _limiter_ambiguous(*vel, g.shape, ref.OFFSETS["scalar"], DT / H)
    _compare(o1, ref.advect_scalar(q1, *vel, DT, H, scheme=scheme), "q1", amb)
    _compare(o2, ref.advect_scalar(q2, *vel, DT, H, scheme=scheme), "q2", amb, atol=300 * 5e-5)
    # the fused kernel shares the trace, so it agrees with the single-field kernel
    assert_close(o1, adv.advect_scalar(d1, *dvel, DT).get(), rtol=0, atol=1e-7, name="q1 fused")
    assert_close(o2, adv.advect_scalar(d2, *dvel, DT).get(), rtol=1e-7, atol=0, name="q2 fused")


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("res", AWKWARD)
def test_velocity_matches_reference(rt, rng, res, scheme):
    g = Grid(*res, h=H)
    vel = _velocity(rng, g)
    adv = Advector(rt, g, Boundaries(), scheme=scheme)
    got = [a.get() for a in adv.advect_velocity(*(_dev(rt, c) for c in vel), DT)]
    exp = ref.advect_velocity(*vel, DT, H, scheme=scheme)
    for name, a, e, shape in zip("uvw", got, exp, (g.u_shape, g.v_shape, g.w_shape)):
        amb = None
        if scheme == "maccormack":
            amb = _limiter_ambiguous(*vel, shape, ref.OFFSETS[name], DT / H)
        _compare(a, e, f"{scheme} {name} {res}", amb)


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("as_numpy", [True, False])
def test_solid_cells_stay_zero(rt, rng, scheme, as_numpy):
    g = Grid(13, 11, 7, h=H)
    flags = (rng.random(g.shape) < 0.15).astype(np.uint8)
    q1 = random_field(rng, g.shape, 0.5, 1.0)
    q2 = random_field(rng, g.shape, 0.5, 1.0)
    vel = _velocity(rng, g)
    dflags = flags if as_numpy else cla.to_device(rt.queue, flags)
    adv = Advector(rt, g, Boundaries(), scheme=scheme, flags=dflags)
    dvel = [_dev(rt, c) for c in vel]
    single = adv.advect_scalar(_dev(rt, q1), *dvel, DT).get()
    o1, o2 = (a.get() for a in adv.advect_scalars(_dev(rt, q1), _dev(rt, q2), *dvel, DT))
    solid = flags == 1
    for name, a, q in (("single", single, q1), ("q1", o1, q1), ("q2", o2, q2)):
        assert np.all(a[solid] == 0.0), name
        assert np.all(a[~solid] > 0.0), name
        exp = ref.advect_scalar(q, *vel, DT, H, scheme=scheme, flags=flags)
        amb = None
        if scheme == "maccormack":
            amb = _limiter_ambiguous(*vel, g.shape, ref.OFFSETS["scalar"], DT / H)
        _compare(a, exp, f"{scheme} flags {name}", amb)


# ------------------------------------------------------------------------- invariants

@pytest.mark.parametrize("scheme", SCHEMES)
def test_zero_velocity_is_identity_and_nonzero_is_not(rt, rng, scheme):
    g = Grid(13, 11, 7, h=H)
    q = random_field(rng, g.shape)
    vel = _velocity(rng, g)
    zeros = [np.zeros(s, np.float32) for s in (g.u_shape, g.v_shape, g.w_shape)]
    adv = Advector(rt, g, Boundaries(), scheme=scheme)
    dq, dvel, dzero = _dev(rt, q), [_dev(rt, c) for c in vel], [_dev(rt, c) for c in zeros]
    assert np.array_equal(adv.advect_scalar(dq, *dzero, DT).get(), q)
    o1, o2 = adv.advect_scalars(dq, _dev(rt, -q), *dzero, DT)
    assert np.array_equal(o1.get(), q) and np.array_equal(o2.get(), -q)
    # self-advection: a zero velocity stays zero; a zero dt is the identity
    for got in adv.advect_velocity(*dzero, DT):
        assert not np.any(got.get())
    for got, c in zip(adv.advect_velocity(*dvel, 0.0), vel):
        assert np.array_equal(got.get(), c)
    # a real velocity and dt do change the fields
    assert np.abs(adv.advect_scalar(dq, *dvel, DT).get() - q).max() > 0.1
    for got, c in zip(adv.advect_velocity(*dvel, DT), vel):
        assert np.abs(got.get() - c).max() > 0.1


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_one_cell_per_step_shifts_by_one_cell(rt, rng, scheme, axis):
    g = Grid(13, 11, 7, h=0.25)
    dt = 0.5
    speed = g.h / dt  # exactly one cell per step
    q = random_field(rng, g.shape)
    comps = {"x": 0, "y": 1, "z": 2}
    vel = [np.zeros(s, np.float32) for s in (g.u_shape, g.v_shape, g.w_shape)]
    vel[comps[axis]][...] = speed
    adv = Advector(rt, g, Boundaries(), scheme=scheme)
    got = adv.advect_scalar(_dev(rt, q), *(_dev(rt, c) for c in vel), dt).get()
    ax = 2 - comps[axis]  # NumPy axis of x, y, z
    n = q.shape[ax]
    # interior: cell i receives cell i-1 (MacCormack: except the last cell, whose
    # backward step is clamped at the edge)
    dst = [slice(None)] * 3
    src = [slice(None)] * 3
    dst[ax], src[ax] = slice(1, n - 1), slice(0, n - 2)
    assert np.array_equal(got[tuple(dst)], q[tuple(src)])
    # the inflow cell reads the edge (clamp-to-edge)
    dst[ax] = src[ax] = 0
    assert np.array_equal(got[tuple(dst)], q[tuple(src)])


@pytest.mark.parametrize("scheme", SCHEMES)
def test_constant_fields_stay_constant(rt, rng, scheme):
    g = Grid(33, 17, 65, h=H)
    vel = _velocity(rng, g)
    adv = Advector(rt, g, Boundaries(), scheme=scheme)
    c = np.full(g.shape, 0.7317, np.float32)
    got = adv.advect_scalar(_dev(rt, c), *(_dev(rt, a) for a in vel), DT).get()
    assert np.array_equal(got, c)
    # a uniform velocity is carried by itself unchanged
    shapes = (g.u_shape, g.v_shape, g.w_shape)
    uni = [np.full(s, val, np.float32) for s, val in zip(shapes, (1.1, -0.6, 0.3))]
    for got, a in zip(adv.advect_velocity(*(_dev(rt, a) for a in uni), DT), uni):
        assert np.array_equal(got.get(), a)


@pytest.mark.parametrize("res", AWKWARD)
def test_maccormack_creates_no_new_extrema(rt, rng, res):
    g = Grid(*res, h=H)
    q = random_field(rng, g.shape, -2.0, 3.0)
    vel = _velocity(rng, g)
    dvel = [_dev(rt, a) for a in vel]
    mc = Advector(rt, g, Boundaries(), scheme="maccormack")
    sl = Advector(rt, g, Boundaries(), scheme="semi-lagrangian")
    got = mc.advect_scalar(_dev(rt, q), *dvel, DT).get()
    assert got.min() >= q.min() and got.max() <= q.max()
    # the correction does act (otherwise this would be SL)
    assert np.abs(got - sl.advect_scalar(_dev(rt, q), *dvel, DT).get()).max() > 1e-3
    for out, a in zip(mc.advect_velocity(*dvel, DT), vel):
        out = out.get()
        assert out.min() >= a.min() and out.max() <= a.max()


def _blob(grid, centre, sigma):
    nz, ny, nx = grid.shape
    z, y, x = np.meshgrid(np.arange(nz) + 0.5, np.arange(ny) + 0.5, np.arange(nx) + 0.5,
                          indexing="ij")
    r2 = (x - centre[0]) ** 2 + (y - centre[1]) ** 2 + (z - centre[2]) ** 2
    return np.exp(-r2 / (2 * sigma**2))


def test_maccormack_is_more_accurate_than_sl_on_a_translated_blob(rt):
    g = Grid(40, 17, 15, h=0.1)
    dt, steps = 0.1, 12
    cells_per_step = (0.31, 0.17, -0.11)  # fractional: SL smears, MacCormack less so
    vel = [np.full(s, c * g.h / dt, np.float32)
           for s, c in zip((g.u_shape, g.v_shape, g.w_shape), cells_per_step)]
    start = np.array([12.0, 7.5, 8.0])
    q0 = _blob(g, start, 2.5).astype(np.float32)
    exact = _blob(g, start + steps * np.array(cells_per_step), 2.5)
    dvel = [_dev(rt, a) for a in vel]
    err = {}
    for scheme in SCHEMES:
        adv = Advector(rt, g, Boundaries(), scheme=scheme)
        a, b = _dev(rt, q0), cla.empty(rt.queue, g.shape, np.float32)
        for _ in range(steps):
            adv.advect_scalar(a, *dvel, dt, out=b)
            a, b = b, a
        err[scheme] = np.sqrt(np.mean((a.get() - exact) ** 2))
    assert err["maccormack"] < 0.5 * err["semi-lagrangian"], err


# ---------------------------------------------------------------------------- argument checks

def test_arguments_are_checked(rt, rng):
    g = Grid(13, 11, 7, h=H)
    adv = Advector(rt, g, Boundaries())
    q = _dev(rt, random_field(rng, g.shape))
    u, v, w = (_dev(rt, a) for a in _velocity(rng, g))
    with pytest.raises(ValueError, match=r"u: expected shape \(7, 11, 14\), got \(7, 11, 13\)"):
        adv.advect_scalar(q, q, v, w, DT)
    with pytest.raises(TypeError, match="q: expected dtype float32, got float64"):
        adv.advect_scalar(cla.zeros(rt.queue, g.shape, np.float64), u, v, w, DT)
    with pytest.raises(TypeError, match="q: expected a pyopencl.array.Array, got ndarray"):
        adv.advect_scalar(np.zeros(g.shape, np.float32), u, v, w, DT)
    with pytest.raises(ValueError, match="out: must not be the same array as input q"):
        adv.advect_scalar(q, u, v, w, DT, out=q)
    with pytest.raises(ValueError, match="out_v: must not be the same array as input v"):
        adv.advect_velocity(u, v, w, DT, out_v=v)
    with pytest.raises(ValueError, match="out2: must not be the same array as input out1"):
        o = cla.empty_like(q)
        adv.advect_scalars(q, _dev(rt, np.zeros(g.shape)), u, v, w, DT, out1=o, out2=o)
    with pytest.raises(ValueError, match="dt: expected a finite number"):
        adv.advect_scalar(q, u, v, w, float("nan"))
    with pytest.raises(ValueError, match="scheme: expected one of"):
        Advector(rt, g, Boundaries(), scheme="upwind")
    with pytest.raises(ValueError, match=r"flags: expected shape \(7, 11, 13\)"):
        Advector(rt, g, Boundaries(), flags=np.zeros((7, 11, 12), np.uint8))
    with pytest.raises(TypeError, match="flags: expected dtype uint8, got int32"):
        Advector(rt, g, Boundaries(), flags=np.zeros(g.shape, np.int32))


# ------------------------------------------------------------------ vector widths

def _smooth_velocity(grid):
    """A drift of a fraction of a cell per step plus a gentle shear: the back-traced
    corners of most vectors of VW samples are consecutive (the kernels' whole-vector
    loads), those where a vector straddles a cell edge are not (gathers)."""
    out = []
    for axis, (shape, drift) in enumerate(zip((grid.u_shape, grid.v_shape, grid.w_shape), (0.9, -0.6, 0.4))):
        z, y, x = np.meshgrid(*(np.arange(n, dtype=np.float64) for n in shape), indexing="ij")
        speed = drift + 0.3 * np.sin(0.2 * x + 0.3 * y + 0.1 * z + axis)  # m/s, DT / H = 0.8 cells per m/s
        out.append(speed.astype(np.float32))
    return tuple(out)


@pytest.mark.parametrize("res, scheme, flow", [(r, s, f) for r, s in zip(AWKWARD, SCHEMES)
                                               for f in ("random", "smooth")])
def test_every_vector_width_gives_the_same_bits(rt, rng, res, scheme, flow):
    """A work-item advects VW samples of a row; the tail of a row (nx, nx + 1 not
    multiples of VW: 5 and 6 lanes at 13, 1 and 2 at 33) is clamped and not stored. Every width
    does the same arithmetic per sample, so the fields agree bit for bit, with
    obstacles, and match the reference: in a random flow (every trilinear lookup
    gathered) and a smooth one (most read as whole vectors, kernels/advect.cl LOAD8)."""
    from clfluid.cl.launch import VECTOR_WIDTHS

    g = Grid(*res, h=H)
    flags = (rng.random(g.shape) < 0.1).astype(np.uint8)
    q1, q2 = random_field(rng, g.shape), random_field(rng, g.shape, 0.0, 300.0)
    vel = _velocity(rng, g) if flow == "random" else _smooth_velocity(g)
    dvel = [_dev(rt, c) for c in vel]
    results = {}
    for vw in (1, max(VECTOR_WIDTHS)):  # every build compiles per local size: the two ends
        adv = Advector(rt, g, Boundaries(), scheme=scheme, flags=flags, vector_width=vw)
        assert adv.vector_width == vw
        scal = [a.get() for a in adv.advect_scalars(_dev(rt, q1), _dev(rt, q2), *dvel, DT)]
        results[vw] = scal + [a.get() for a in adv.advect_velocity(*dvel, DT)]
    for vw, fields in results.items():
        for name, a, b in zip(("q1", "q2", "u", "v", "w"), fields, results[1]):
            assert np.array_equal(a, b), f"VW={vw} {name} differs from VW=1 by {np.abs(a - b).max()}"
    if scheme == "semi-lagrangian":  # and they are the advection (MacCormack: the tests above)
        _compare(results[8][0], ref.advect_scalar(q1, *vel, DT, H, scheme=scheme, flags=flags), "q1 VW=8")
        for name, a, e in zip("uvw", results[8][2:], ref.advect_velocity(*vel, DT, H, scheme=scheme)):
            _compare(a, e, f"{name} VW=8")


def test_vector_width_is_checked_and_chosen_from_the_device(rt):
    from clfluid.cl.launch import VECTOR_WIDTHS, device_vector_width

    g = Grid(13, 11, 7, h=H)
    with pytest.raises(ValueError, match="vector_width"):
        Advector(rt, g, Boundaries(), vector_width=3)
    assert device_vector_width(rt.device) in VECTOR_WIDTHS
    assert Advector(rt, g, Boundaries()).vector_width == device_vector_width(rt.device)


# ------------------------------------------------------------------ velocity_trace "cells"

def _cells_fields(rt, g, vel, q1, q2, flags=None, vector_width=None):
    """advect_fields under velocity_trace="cells": the scalars and the velocity (NumPy)."""
    adv = Advector(rt, g, Boundaries(), velocity_trace="cells", flags=flags,
                   vector_width=vector_width)
    dvel = [_dev(rt, c) for c in vel]
    outs = dict(out1=cla.empty(rt.queue, g.shape, np.float32),
                out2=cla.empty(rt.queue, g.shape, np.float32),
                out_u=cla.empty(rt.queue, g.u_shape, np.float32),
                out_v=cla.empty(rt.queue, g.v_shape, np.float32),
                out_w=cla.empty(rt.queue, g.w_shape, np.float32))
    got = adv.advect_fields(_dev(rt, q1), _dev(rt, q2), *dvel, DT, **outs)
    return adv, dvel, [a.get() for a in got]


@pytest.mark.parametrize("res", AWKWARD)
@pytest.mark.parametrize("flow", ["random", "smooth"])
def test_cells_trace_matches_reference_and_keeps_the_scalars_bits(rt, rng, res, flow):
    """The faces depart along the mean of their two cells' midpoint velocities (the
    reference pads the cells by their edges, the kernels clamp indices); the scalars'
    launch that stores those midpoint velocities gives the scalars of velocity_trace
    "faces" bit for bit, and advect_velocity alone (its own midpoint launch) the same
    velocity as advect_fields."""
    g = Grid(*res, h=H)
    q1, q2 = random_field(rng, g.shape), random_field(rng, g.shape, 0.0, 300.0)
    vel = _velocity(rng, g) if flow == "random" else _smooth_velocity(g)
    adv, dvel, (o1, o2, *uvw) = _cells_fields(rt, g, vel, q1, q2)
    exp = ref.advect_velocity(*vel, DT, H, velocity_trace="cells")
    for name, a, e in zip("uvw", uvw, exp):
        _compare(a, e, f"cells {name} {res} {flow}")
    faces = Advector(rt, g, Boundaries())
    s1, s2 = faces.advect_scalars(_dev(rt, q1), _dev(rt, q2), *dvel, DT)
    assert np.array_equal(o1, s1.get()) and np.array_equal(o2, s2.get())
    for a, b in zip(uvw, adv.advect_velocity(*dvel, DT)):
        assert np.array_equal(a, b.get())
    # a different trace from the faces' own: the velocity does change
    own = [a.get() for a in faces.advect_velocity(*dvel, DT)]
    assert max(np.abs(a - b).max() for a, b in zip(uvw, own)) > 1e-3


def test_cells_trace_is_second_order_in_a_smooth_flow(rt):
    """In a smooth rotating flow the cells' trace departs from the faces' own by O(h^2):
    halving h (same flow in metres, dt scaled with h) shrinks the gap between the two
    self-advections by about 4 (at least 3), while each still moves the velocity."""
    gaps, moves = [], []
    for n in (16, 32):
        g = Grid(n, n, n, h=1.0 / n)
        dt = 0.5 * g.h  # 0.5 cells per step at 1 m/s
        vel = []
        for name, shape in zip("uvw", (g.u_shape, g.v_shape, g.w_shape)):
            x, y, z = (c * g.h for c in ref.sample_positions(shape, ref.OFFSETS[name]))
            comp = {"u": np.sin(2 * np.pi * y) * np.cos(2 * np.pi * z),
                    "v": np.sin(2 * np.pi * z) * np.cos(2 * np.pi * x),
                    "w": np.sin(2 * np.pi * x) * np.cos(2 * np.pi * y)}[name]
            vel.append(comp.astype(np.float32))
        dvel = [_dev(rt, c) for c in vel]
        own = [a.get() for a in Advector(rt, g, Boundaries()).advect_velocity(*dvel, dt)]
        cells = [a.get() for a in Advector(rt, g, Boundaries(), velocity_trace="cells")
                 .advect_velocity(*dvel, dt)]
        inner = (slice(2, -2),) * 3  # away from the clamped domain faces
        gaps.append(max(np.abs(a - b)[inner].max() for a, b in zip(cells, own)))
        moves.append(max(np.abs(a - c)[inner].max() for a, c in zip(own, vel)))
    assert gaps[1] < gaps[0] / 3, gaps
    assert min(moves) > 20 * max(gaps), (moves, gaps)


def test_cells_trace_invariants(rt, rng):
    """A uniform velocity carries itself unchanged, a zero one stays zero, dt = 0 is the
    identity; every vector width gives the same bits, with obstacles."""
    from clfluid.cl.launch import VECTOR_WIDTHS

    g = Grid(33, 17, 13, h=H)
    shapes = (g.u_shape, g.v_shape, g.w_shape)
    adv = Advector(rt, g, Boundaries(), velocity_trace="cells")
    uni = [np.full(s, val, np.float32) for s, val in zip(shapes, (1.1, -0.6, 0.3))]
    for got, a in zip(adv.advect_velocity(*(_dev(rt, a) for a in uni), DT), uni):
        assert np.array_equal(got.get(), a)
    zero = [_dev(rt, np.zeros(s, np.float32)) for s in shapes]
    assert not any(np.any(got.get()) for got in adv.advect_velocity(*zero, DT))
    vel = _velocity(rng, g)
    for got, c in zip(adv.advect_velocity(*(_dev(rt, a) for a in vel), 0.0), vel):
        assert np.array_equal(got.get(), c)
    flags = (rng.random(g.shape) < 0.1).astype(np.uint8)
    q1, q2 = random_field(rng, g.shape), random_field(rng, g.shape, 0.0, 300.0)
    for flow in (vel, _smooth_velocity(g)):
        runs = [_cells_fields(rt, g, flow, q1, q2, flags=flags, vector_width=vw)[2]
                for vw in (1, max(VECTOR_WIDTHS))]
        for name, a, b in zip(("q1", "q2", "u", "v", "w"), *runs):
            assert np.array_equal(a, b), f"{name} differs between vector widths"


def test_cells_trace_arguments_are_checked(rt, rng):
    g = Grid(13, 11, 7, h=H)
    with pytest.raises(ValueError, match="velocity_trace: expected one of"):
        Advector(rt, g, Boundaries(), velocity_trace="centres")
    with pytest.raises(ValueError, match="velocity_trace: 'cells' needs scheme 'semi-lagrangian'"):
        Advector(rt, g, Boundaries(), scheme="maccormack", velocity_trace="cells")
    adv = Advector(rt, g, Boundaries(), velocity_trace="cells")
    q = _dev(rt, random_field(rng, g.shape))
    vel = [_dev(rt, a) for a in _velocity(rng, g)]
    outs = dict(out1=cla.empty_like(q), out2=cla.empty_like(q), out_u=cla.empty_like(vel[0]),
                out_v=cla.empty_like(vel[1]), out_w=cla.empty_like(vel[2]))
    with pytest.raises(ValueError, match="out_u: must not be the same array as input u"):
        adv.advect_fields(q, q, *vel, DT, **dict(outs, out_u=vel[0]))
    with pytest.raises(ValueError, match=r"out_w: expected shape \(8, 11, 13\)"):
        adv.advect_fields(q, q, *vel, DT, **dict(outs, out_w=vel[1]))
