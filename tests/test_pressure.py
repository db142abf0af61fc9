"""Pressure projection (kernels/pressure.cl, clfluid/sim/pressure.py).

Every kernel against the NumPy/SciPy reference on the awkward sizes, for three
boundary sets and with or without an obstacle box; then the solver's properties:
divergence-free output within the stated bound, fixed faces untouched, agreement with
a sparse direct solve, a manufactured solution, a symmetric positive preconditioner,
multigrid far ahead of plain CG, warm start, the pure-Neumann case.
"""

import math

import numpy as np
import pyopencl.array as cla
import pytest

from clfluid.reference import pressure as ref
from clfluid.sim.grid import Boundaries, Grid
from clfluid.sim.pressure import (
    COARSEST_CELLS,
    PressureSolver,
    SolveStats,
    level_resolutions,
)
from clfluid.cl.constants import (CG_ALPHA, CG_BETA, CG_SKIP, CG_SLOTS, CG_ZMEAN, CGS_BREAKDOWN, CGS_CONVERGED,
                                  CGS_ITERATIONS, CGS_PENDING, CGS_RR, CGS_RZ, CGS_SLOTS, CGS_TARGET)
from clfluid.cl.launch import work_group
from clfluid.testing import assert_close, random_field
from tests.conftest import AWKWARD

BOUNDARIES = {
    "walls": Boundaries(),
    "open_top": Boundaries(yhi="open"),
    "open_top_right": Boundaries(yhi="open", xhi="open"),
}
CASES = [(res, bc, obst) for res in AWKWARD for bc in BOUNDARIES for obst in (False, True)]
CASE_IDS = [f"{r[0]}x{r[1]}x{r[2]}-{bc}-{'box' if o else 'empty'}" for r, bc, o in CASES]


def obstacle_flags(res, obstacle):
    """uint8 flags with (optionally) a solid box touching no domain face."""
    nx, ny, nz = res
    flags = np.zeros((nz, ny, nx), np.uint8)
    if obstacle:
        flags[nz // 4: nz // 4 + max(2, nz // 3), ny // 3: ny // 3 + 3, nx // 3: nx // 3 + 4] = 1
    return flags


_SOLVERS = {}


def solver_for(rt, res, bc, obstacle, **kw):
    """Solvers are cached per configuration (building masks and levels is not free)."""
    key = (res, bc, obstacle, tuple(sorted(kw.items())))
    if key not in _SOLVERS:
        _SOLVERS[key] = PressureSolver(rt, Grid(*res), BOUNDARIES[bc], obstacle_flags(res, obstacle), **kw)
    s = _SOLVERS[key]
    s.reset()
    return s


def fluid_of(res, obstacle):
    return obstacle_flags(res, obstacle) == 0


def random_velocity(rng, grid):
    return tuple(random_field(rng, shape) for shape in (grid.u_shape, grid.v_shape, grid.w_shape))


def on_system(rng, shape, system):
    """A random cell field that is 0 outside the system (what the kernels assume)."""
    return (random_field(rng, shape) * system).astype(np.float32)


def launch(s, name, nd, *args):
    getattr(s._ks, name)(s.rt.queue, nd, work_group(nd), *args)


def dev(rt, a):
    return cla.to_device(rt.queue, np.ascontiguousarray(a, dtype=np.float32))


def set_scalars(s, alpha=0.0, beta=0.0, zmean=0.0, skip=0.0):
    """CG's float scalars, as the update kernels read them (kernels/pressure.cl)."""
    vec = np.zeros(CG_SLOTS, np.float32)
    vec[CG_ALPHA], vec[CG_BETA], vec[CG_ZMEAN], vec[CG_SKIP] = alpha, beta, zmean, skip
    s._cg.set(vec)


def update_solution(s, alpha) -> float:
    """phi += alpha p, r -= alpha q by the solver's kernels; r.r from their partials."""
    set_scalars(s, alpha=alpha)
    s._enqueue_update_solution()
    return float(s._upd_part.get().astype(np.float64).sum())


# --- setup kernels ---------------------------------------------------------------

@pytest.mark.parametrize("res,bc,obst", CASES, ids=CASE_IDS)
def test_masks_and_level_arrays_match_the_reference(rt, res, bc, obst):
    s = solver_for(rt, res, bc, obst)
    fluid = fluid_of(res, obst)
    for li, lev in enumerate(s.levels):
        if li > 0:  # coarsen_flags
            fluid = ref.coarsen_fluid(fluid)
        assert np.array_equal(lev.flags.get() == 0, fluid), f"level {li} flags"
        fu, fv, fw = ref.free_faces(fluid, BOUNDARIES[bc])
        mask = lev.mask.get()  # build_masks
        for bit, faces in ((0, fu[:, :, :-1]), (1, fu[:, :, 1:]), (2, fv[:, :-1, :]), (3, fv[:, 1:, :]),
                           (4, fw[:-1]), (5, fw[1:])):
            assert np.array_equal((mask >> bit) & 1, faces), f"level {li} face bit {bit}"
        assert np.array_equal((mask >> 6) & 1, fluid)
        d = ref.diagonal(fluid, BOUNDARIES[bc])  # level_weights
        assert_close(lev.winv.get(), np.where(d > 0, s.smoother_weight / np.maximum(d, 1), 0),
                     rtol=1e-6, name=f"winv {li}")
        assert np.array_equal(lev.sysf.get(), (d > 0).astype(np.float32))
        if li + 1 < len(s.levels):  # parent_weights: the parent's entry of P
            p = ref.prolongation_matrix(fluid, BOUNDARIES[bc]).tocsr()
            _, cy, cx = ref.coarse_shape(fluid.shape)
            k, j, i = np.indices(fluid.shape)
            parent = ((k // 2) * cy + j // 2) * cx + i // 2
            expected = np.asarray(p[np.arange(fluid.size), parent.ravel()]).reshape(fluid.shape)
            assert_close(lev.pw.get(), expected, atol=1e-7, name=f"pw {li}")


def test_level_resolutions_halve_rounding_up():
    assert level_resolutions((100, 100, 50)) == [(100, 100, 50), (50, 50, 25), (25, 25, 13), (13, 13, 7), (7, 7, 4)]
    levels = level_resolutions((33, 17, 65))
    assert levels[1] == (17, 9, 33) and math.prod(levels[-1]) <= COARSEST_CELLS < math.prod(levels[-2])
    assert level_resolutions((4, 4, 4)) == [(4, 4, 4)]


# --- velocity side ---------------------------------------------------------------

@pytest.mark.parametrize("res,bc,obst", CASES, ids=CASE_IDS)
def test_divergence_and_first_residual_match_the_reference(rt, rng, res, bc, obst):
    s = solver_for(rt, res, bc, obst)
    g, fluid, b = s.grid, fluid_of(res, obst), BOUNDARIES[bc]
    u, v, w = random_velocity(rng, g)
    du, dv, dw = (dev(rt, a) for a in (u, v, w))
    assert_close(s.divergence(du, dv, dw).get(), ref.divergence(u, v, w, fluid), atol=1e-5, name="div")
    assert s.max_divergence(du, dv, dw) == pytest.approx(np.abs(ref.divergence(u, v, w, fluid)).max(), abs=1e-5)
    # the per-work-item maxima (divergence_max) give the maximum of the stored divergence, exactly
    assert s.max_divergence(du, dv, dw) == float(np.abs(s.divergence(du, dv, dw).get()).max())
    # as the reducer's max_abs: a NaN is skipped, an infinity counts
    k, j, i = (n // 2 for n in g.shape)
    un = u.copy()
    un[k, j, i] = np.nan
    got = s.max_divergence(dev(rt, un), dv, dw)
    assert np.isfinite(got) and got == float(np.nanmax(np.abs(s.divergence(dev(rt, un), dv, dw).get())))
    un[k, j, i] = np.inf
    assert s.max_divergence(dev(rt, un), dv, dw) == np.inf or not fluid[k, j, i]
    # divergence_residual: b = -div on system cells, r = b - L phi
    system = ref.system_cells(fluid, b)
    phi = on_system(rng, g.shape, system)
    s.phi.set(phi)
    launch(s, "divergence_residual_dots", s._rnd, du.data, dv.data, dw.data, s.levels[0].mask.data, s.phi.data,
           s._b.data, s._r.data, s._bb_items.data, s._rr_items.data, *s._res)
    rhs = -ref.divergence(u, v, w, fluid) * system
    assert_close(s._b.get(), rhs, atol=1e-5, name="b")
    assert_close(s._r.get(), rhs - ref.apply_operator(phi, fluid, b), atol=1e-5, name="r")


@pytest.mark.parametrize("res,bc,obst", CASES, ids=CASE_IDS)
def test_subtract_gradient_matches_the_reference_and_keeps_fixed_faces(rt, rng, res, bc, obst):
    s = solver_for(rt, res, bc, obst)
    g, fluid, b = s.grid, fluid_of(res, obst), BOUNDARIES[bc]
    u, v, w = random_velocity(rng, g)
    phi = on_system(rng, g.shape, ref.system_cells(fluid, b))
    du, dv, dw = (dev(rt, a) for a in (u, v, w))
    s.phi.set(phi)
    launch(s, "subtract_gradient", s._nd, du.data, dv.data, dw.data, s.levels[0].mask.data, s.phi.data, *s._res)
    eu, ev, ew = ref.subtract_gradient(u, v, w, phi, fluid, b)
    for name, got, exp, orig, free in zip("uvw", (du, dv, dw), (eu, ev, ew), (u, v, w), ref.free_faces(fluid, b)):
        got = got.get()
        assert_close(got, exp, atol=1e-5, name=name)
        assert np.array_equal(got[~free], orig[~free]), f"{name}: a fixed face changed"
        assert np.abs(got[free] - orig[free]).max() > 0.01, f"{name}: no free face changed"


# --- operator and CG vector kernels ----------------------------------------------

@pytest.mark.parametrize("res,bc,obst", CASES, ids=CASE_IDS)
def test_operator_and_cg_updates_match_the_reference(rt, rng, res, bc, obst):
    s = solver_for(rt, res, bc, obst)
    g, fluid, b = s.grid, fluid_of(res, obst), BOUNDARIES[bc]
    system = ref.system_cells(fluid, b)
    x = on_system(rng, g.shape, system)
    assert_close(s.apply_operator(dev(rt, x)).get(), ref.apply_operator(x, fluid, b), atol=1e-5, name="Lx")
    mask = s.levels[0].mask.data
    # update_search_dot: p = (z - zmean) + beta p on the system, q = L z + beta q
    z, p, qv = (on_system(rng, g.shape, system) for _ in range(3))
    dz, dp, dq = dev(rt, z), dev(rt, p), dev(rt, qv)
    set_scalars(s, beta=0.7, zmean=0.25)
    launch(s, "update_search_dot", s._rnd, dz.data, mask, dp.data, dq.data, s._pq_items.data, s._cg.data, 0, *s._res)
    assert_close(dp.get(), ((z - 0.25) + 0.7 * p) * system, atol=1e-6, name="p")
    assert_close(dq.get(), ref.apply_operator(z, fluid, b) + 0.7 * qv, atol=1e-5, name="q")
    dp.fill(np.float32(np.nan))  # first iteration: old p and q are never read
    dq.fill(np.float32(np.nan))
    set_scalars(s, beta=0.7)
    launch(s, "update_search_dot", s._rnd, dz.data, mask, dp.data, dq.data, s._pq_items.data, s._cg.data, 1, *s._res)
    assert_close(dp.get(), z, atol=0, name="p (first)")
    assert_close(dq.get(), ref.apply_operator(z, fluid, b), atol=1e-5, name="q (first)")
    # once CG has stopped (cg's skip flag) the update leaves p and q alone
    before = dp.get(), dq.get()
    set_scalars(s, beta=0.7, skip=1.0)
    launch(s, "update_search_dot", s._rnd, dz.data, mask, dp.data, dq.data, s._pq_items.data, s._cg.data, 0, *s._res)
    assert np.array_equal(dp.get(), before[0]) and np.array_equal(dq.get(), before[1])
    # update_solution: phi += alpha p, r -= alpha q, returns r.r
    phi, r = (on_system(rng, g.shape, system) for _ in range(2))
    s.phi.set(phi)
    s._r.set(r)
    s._p.set(p)
    s._q.set(qv)
    rr = update_solution(s, 0.3)
    assert_close(s.phi.get(), phi + 0.3 * p, atol=1e-6, name="phi")
    assert_close(s._r.get(), r - 0.3 * qv, atol=1e-6, name="r")
    r_new = (r - 0.3 * qv).astype(np.float64)
    assert rr == pytest.approx(np.sum(r_new * r_new), rel=1e-5)
    # add_on_system, jacobi_precondition
    launch(s, "add_on_system", s._nd, s._r.data, mask, 0.5, *s._res)
    assert_close(s._r.get(), r_new + 0.5 * system, atol=1e-6, name="r + c")
    d = ref.diagonal(fluid, b)
    launch(s, "jacobi_precondition", s._nd, dev(rt, r).data, mask, dz.data, *s._res)
    assert_close(dz.get(), np.where(d > 0, r / np.maximum(d, 1), 0), atol=1e-6, name="z jacobi")


@pytest.mark.parametrize("vw", [8, 4, 2, 1])
def test_the_fused_dots_match_numpy_at_every_vector_width(rt, rng, monkeypatch, vw):
    """The partials' lane sums and maxima of every width (a GPU builds VW = 1)."""
    import clfluid.sim.pressure as pressure

    monkeypatch.setattr(pressure, "device_vector_width", lambda device: vw)
    res, bc, obst = CASES[-1]
    s = PressureSolver(rt, Grid(*res), BOUNDARIES[bc], obstacle_flags(res, obst))   # not the cached ones
    assert s._vw == vw
    _check_fused_dots(rt, rng, s, res, bc, obst)
    u, v, w = random_velocity(rng, s.grid)
    fluid = fluid_of(res, obst)
    assert s.max_divergence(*(dev(rt, a) for a in (u, v, w))) == pytest.approx(
        np.abs(ref.divergence(u, v, w, fluid)).max(), abs=1e-5)


@pytest.mark.parametrize("res,bc,obst", CASES, ids=CASE_IDS)
def test_the_fused_dots_match_numpy(rt, rng, res, bc, obst):
    """divergence_residual_dots, update_search_dot and jacobi_sweep_dots write a partial
    per work-item whose sum is the dot product (the lanes past a row's end, copies of its
    last cell, left out: the grids' rows are not multiples of 8); jacobi_sweep_dots'
    z is jacobi_sweep's, bit for bit."""
    _check_fused_dots(rt, rng, solver_for(rt, res, bc, obst), res, bc, obst)


def _check_fused_dots(rt, rng, s, res, bc, obst):
    g, fluid, b = s.grid, fluid_of(res, obst), BOUNDARIES[bc]
    system = ref.system_cells(fluid, b)
    mask = s.levels[0].mask.data
    items = int(np.prod(s._rnd))
    part = [cla.empty(rt.queue, (items,), np.float32) for _ in range(2)]

    def total(a):
        return float(a.get().astype(np.float64).sum())

    def dot(x, y):
        return float(np.sum(x.astype(np.float64) * y.astype(np.float64)))

    # b = -div u, r = b - L phi (their values: test_divergence_and_first_residual_match_the_reference), and b.b, r.r
    du, dv, dw = (dev(rt, a) for a in random_velocity(rng, g))
    s.phi.set(on_system(rng, g.shape, system))
    launch(s, "divergence_residual_dots", s._rnd, du.data, dv.data, dw.data, mask, s.phi.data, s._b.data,
           s._r.data, part[0].data, part[1].data, *s._res)
    bvec, rvec = s._b.get(), s._r.get()
    assert total(part[0]) == pytest.approx(dot(bvec, bvec), rel=1e-5)
    assert total(part[1]) == pytest.approx(dot(rvec, rvec), rel=1e-5)
    assert dot(rvec, rvec) > 0
    # p = (z - zmean) + beta p, q = L z + beta q (test_operator_and_cg_updates_match_the_reference), and p.q
    z, p, qv = (on_system(rng, g.shape, system) for _ in range(3))
    set_scalars(s, beta=0.7, zmean=0.25)
    dz, dp, dq = dev(rt, z), dev(rt, p), dev(rt, qv)
    launch(s, "update_search_dot", s._rnd, dz.data, mask, dp.data, dq.data, part[0].data, s._cg.data, 0, *s._res)
    pn, qn = dp.get(), dq.get()
    assert_close(pn, ((z - 0.25) + 0.7 * p) * system, atol=1e-6, name="p")
    assert total(part[0]) == pytest.approx(dot(pn, qn), rel=1e-5, abs=1e-6 * math.sqrt(dot(pn, pn) * dot(qn, qn)))
    # the preconditioner's last sweep z = x + winv (r - L x), and r.z, sum(z)
    fine = s.levels[0]
    x, r = on_system(rng, g.shape, system), on_system(rng, g.shape, system)
    dx, dr = dev(rt, x), dev(rt, r)
    zs = {}
    for name, extra in (("jacobi_sweep", ()), ("jacobi_sweep_dots", (part[0].data, part[1].data))):
        dzz = dev(rt, np.full(g.shape, np.nan))
        launch(s, name, s._rnd, dx.data, dr.data, fine.winv.data, mask, dzz.data, *extra, *s._res)
        zs[name] = dzz.get()
    assert np.array_equal(zs["jacobi_sweep"], zs["jacobi_sweep_dots"])
    zz = zs["jacobi_sweep_dots"]
    assert_close(zz, ref.jacobi_sweep(x, r, fluid, b, s.smoother_weight), atol=1e-5, name="z")
    assert total(part[0]) == pytest.approx(dot(r, zz), rel=1e-5, abs=1e-6 * math.sqrt(dot(r, r) * dot(zz, zz)))
    assert total(part[1]) == pytest.approx(float(zz.astype(np.float64).sum()), rel=1e-4, abs=1e-4 * float(np.abs(zz).sum()))


def test_cg_takes_its_dots_from_the_fused_partials_and_solves_as_before(rt, rng):
    """The projection with the fused dots (the partials of the vector kernels) converges
    to the tolerance in the iterations of the same solve with each dot a pass of its own."""
    res = (37, 21, 19)
    s = solver_for(rt, res, "open_top_right", True, tolerance=1e-5)
    assert s._fused_rz
    g = s.grid
    vel = random_velocity(rng, g)
    a = [dev(rt, x) for x in vel]
    fused = s.project(*a)
    s.reset()
    s._fused_rz = False      # r.z and sum(z) by passes of their own (update_search_dot's p.q stays)
    s._schedule = None
    b_ = [dev(rt, x) for x in vel]
    plain = s.project(*b_)
    assert fused.converged and plain.converged and fused.residual <= 1e-5
    assert abs(fused.iterations - plain.iterations) <= 1
    before = s.max_divergence(*(dev(rt, x) for x in vel))
    assert s.max_divergence(*a) < 1e-3 * before and s.max_divergence(*b_) < 1e-3 * before
    for x, y in zip(a, b_):
        assert_close(x.get(), y.get(), atol=1e-4 * np.abs(y.get()).max(), name="projected velocity")


@pytest.mark.parametrize("layout", ["chunk", "group"])
@pytest.mark.parametrize("res", [AWKWARD[1], (33, 17, 9)], ids=["awkward", "partial-chunk"])
def test_the_solution_update_matches_the_reference_in_both_reduction_layouts(rt, rng, res, layout):
    """update_solution_chunk (the CPU default) and the group kernels: phi += alpha p and
    r -= alpha q cell by cell, r.r to float32 rounding, over whole and partial chunks."""
    s = solver_for(rt, res, "open_top", False, reduction_layout=layout)
    assert s._reducer.layout == layout
    system = ref.system_cells(fluid_of(res, False), BOUNDARIES["open_top"])
    phi, r, p, qv = (on_system(rng, s.grid.shape, system) for _ in range(4))
    for dst, a in zip((s.phi, s._r, s._p, s._q), (phi, r, p, qv)):
        dst.set(a)
    rr = update_solution(s, -0.45)
    assert_close(s.phi.get(), phi - 0.45 * p, atol=1e-6, name="phi")
    assert_close(s._r.get(), r + 0.45 * qv, atol=1e-6, name="r")
    r_new = (r + 0.45 * qv).astype(np.float64)
    assert rr == pytest.approx(np.sum(r_new * r_new), rel=1e-5)


def test_the_solution_update_does_nothing_once_cg_has_stopped(rt, rng):
    s = solver_for(rt, AWKWARD[1], "open_top", False)
    for dst in (s.phi, s._r, s._p, s._q):
        dst.set(random_field(rng, s.grid.shape))
    before = s.phi.get(), s._r.get()
    set_scalars(s, alpha=0.5, skip=1.0)
    s._enqueue_update_solution()
    assert np.array_equal(s.phi.get(), before[0]) and np.array_equal(s._r.get(), before[1])


def _scalar_kernels(s, fp64):
    """The solver's program (fp64 True) or the same built with float32 CG scalars."""
    from clfluid.cl import load_kernels

    if fp64:
        return s._ks, np.float64
    return load_kernels(s.rt.context, "pressure", dict(s.defines, CG_FP64=0)), np.float32


@pytest.mark.parametrize("fp64", [True, False], ids=["float64", "float32"])
def test_cg_scalar_kernels_follow_the_cg_formulas(rt, rng, fp64):
    """cg_search, cg_alpha and cg_check against the formulas in NumPy float64: beta, the
    mean of z, alpha, r.r, the iteration count and the stop flags (converged, broken
    down), each update checked once, nothing done once stopped."""
    if fp64 and "cl_khr_fp64" not in rt.device.extensions:
        pytest.skip("the device has no cl_khr_fp64: the solver builds its scalars in float32")
    s = solver_for(rt, AWKWARD[0], "open_top", False)
    ks, real = _scalar_kernels(s, fp64)
    rel = 1e-12 if fp64 else 1e-5
    q = rt.queue
    parts = {name: (rng.random(n).astype(np.float32) + 0.5) for name, n in (("rr", 37), ("rz", 53), ("z", 11), ("pq", 29))}
    dparts = {name: dev(rt, a) for name, a in parts.items()}
    total = {name: float(a.astype(np.float64).sum()) for name, a in parts.items()}
    st = cla.to_device(q, np.zeros(CGS_SLOTS, real))
    cg = cla.zeros(q, (CG_SLOTS,), np.float32)

    def state(**values):
        a = np.zeros(CGS_SLOTS, real)
        for key, v in values.items():
            a[globals()[f"CGS_{key.upper()}"]] = v
        st.set(a)

    def run(name, *args):
        getattr(ks, name)(q, (1,), None, *args, st.data, cg.data)
        return st.get().astype(np.float64), cg.get()

    def search(first, n_rz=53, n_z=11):
        return run("cg_search", dparts["rr"].data, 37, dparts["rz"].data, n_rz, dparts["z"].data, n_z, 1000, first)

    # first iteration: beta 0, the mean of z, r.z kept; no update to check yet
    state(rr=9.0, target=1.0)
    got, vec = search(1)
    assert got[CGS_RZ] == pytest.approx(total["rz"], rel=rel) and got[CGS_ITERATIONS] == 0
    assert vec[CG_BETA] == 0.0 and vec[CG_ZMEAN] == pytest.approx(total["z"] / 1000, rel=1e-6)
    # alpha = rz / p.q, and its update is pending a check
    got, vec = run("cg_alpha", dparts["pq"].data, 29)
    assert vec[CG_ALPHA] == pytest.approx(total["rz"] / total["pq"], rel=1e-6) and got[CGS_PENDING] == 1
    # the next search checks that update first: r.r, one iteration, not converged (target 1)
    got, vec = search(0)
    assert got[CGS_RR] == pytest.approx(total["rr"], rel=rel) and got[CGS_ITERATIONS] == 1
    assert got[CGS_PENDING] == 0 and got[CGS_CONVERGED] == 0 and vec[CG_SKIP] == 0
    assert vec[CG_BETA] == pytest.approx(1.0, rel=1e-6)  # the same r.z again: beta = rz' / rz = 1
    # a check with nothing pending does nothing; after an update, sqrt(r.r) <= target stops CG
    run("cg_check", dparts["rr"].data, 37)
    assert st.get()[CGS_ITERATIONS] == 1
    state(rz=2.0, target=math.sqrt(total["rr"]) * 1.001, pending=1)
    got, vec = run("cg_check", dparts["rr"].data, 37)
    assert got[CGS_CONVERGED] == 1 and got[CGS_ITERATIONS] == 1 and vec[CG_SKIP] == 1
    # stopped: nothing changes any more
    cg.set(np.array([0.25, 0.5, 0.0, 1.0], np.float32))
    before = st.get()
    got, vec = search(0)
    got2, vec2 = run("cg_alpha", dparts["pq"].data, 29)
    assert np.array_equal(st.get(), before) and list(vec2) == [0.25, 0.5, 0.0, 1.0]
    # without a preconditioner r.z is r.r; a non-positive p.q is a breakdown
    cg.fill(np.float32(0))
    state(rr=4.0, rz=8.0, target=1.0)
    got, vec = search(0, n_rz=0, n_z=0)
    assert got[CGS_RZ] == 4.0 and vec[CG_BETA] == 0.5 and vec[CG_ZMEAN] == 0.0
    dparts["pq"].set(-parts["pq"])
    got, vec = run("cg_alpha", dparts["pq"].data, 29)
    assert got[CGS_BREAKDOWN] == 1 and vec[CG_SKIP] == 1 and got[CGS_PENDING] == 0


@pytest.mark.parametrize("max_iterations", [200, 3])
def test_the_solve_does_not_depend_on_the_iterations_enqueued_ahead(rt, rng, max_iterations):
    """The host enqueues as many iterations as the last solves needed before it waits;
    iterations past CG's stop do nothing, so one at a time and fifty ahead give the same
    bits, iterations and residual, converged or stopped at max_iterations."""
    res = AWKWARD[1]
    results = []
    for ahead in ([], [50, 50]):
        s = PressureSolver(rt, Grid(*res), BOUNDARIES["open_top"], obstacle_flags(res, True),
                           tolerance=1e-5, max_iterations=max_iterations)
        u, v, w = (dev(rt, a) for a in random_velocity(np.random.default_rng(7), s.grid))
        s._recent_iterations = ahead
        stats = s.project(u, v, w)
        results.append((stats, s.phi.get(), u.get(), w.get()))
    (s1, *a1), (s2, *a2) = results
    assert s1 == s2 and s1.iterations == min(s1.iterations, max_iterations)
    assert s1.converged == (max_iterations == 200) and s1.iterations > 1
    for x, y in zip(a1, a2):
        assert np.array_equal(x, y)


# --- multigrid kernels -----------------------------------------------------------

@pytest.mark.parametrize("res,bc,obst", CASES, ids=CASE_IDS)
def test_transfer_and_smoother_kernels_match_the_reference(rt, rng, res, bc, obst):
    s = solver_for(rt, res, bc, obst)
    bnd = BOUNDARIES[bc]
    om = s.smoother_weight
    fluid = fluid_of(res, obst)
    for li in range(len(s.levels) - 1):
        fine, coarse = s.levels[li], s.levels[li + 1]
        cfluid = ref.coarsen_fluid(fluid)
        fsys, csys = ref.system_cells(fluid, bnd), ref.system_cells(cfluid, bnd)
        rhs = on_system(rng, fine.shape, fsys)
        d = ref.diagonal(fluid, bnd)
        y = np.where(d > 0, om * rhs / np.maximum(d, 1), 0)  # w D^-1 b, the first sweep from 0
        db, dt = dev(rt, rhs), dev(rt, np.zeros(fine.shape))
        # smoothed_residual
        launch(s, "smoothed_residual", fine.nd, db.data, fine.winv.data, fine.mask.data, dt.data,
               *fine.resolution, om)
        res_ref = (rhs - ref.apply_operator(y, fluid, bnd)) * fsys
        assert_close(dt.get(), res_ref, atol=1e-5, name=f"res {li}")
        # restrict_residual = P^T res / 2
        dbc = dev(rt, np.zeros(coarse.shape))
        launch(s, "restrict_residual", coarse.nd, dt.data, fine.pw.data, coarse.sysf.data, dbc.data,
               *fine.resolution, *coarse.resolution, 0.5)
        rmat = ref.restriction_matrix(fluid, bnd)
        assert_close(dbc.get(), (rmat @ dt.get().ravel().astype(np.float64)).reshape(coarse.shape),
                     atol=1e-5, name=f"restrict {li}")
        # prolong (the last work-item of a row also does the last cell of an odd nx): x = w D^-1 b + P e
        e = on_system(rng, coarse.shape, csys)
        de, dx = dev(rt, e), dev(rt, np.full(fine.shape, np.nan))
        args = (db.data, fine.winv.data, fine.mask.data, fine.pw.data, de.data, dx.data,
                *fine.resolution, *coarse.resolution)
        launch(s, "prolong", fine.prolong_nd(s._vw), *args)
        pmat = ref.prolongation_matrix(fluid, bnd)
        x1 = y + (pmat @ e.ravel().astype(np.float64)).reshape(fine.shape)
        assert_close(dx.get(), x1, atol=1e-5, name=f"prolong {li}")
        # jacobi_sweep and jacobi_sweep_add
        dz = dev(rt, np.zeros(fine.shape))
        launch(s, "jacobi_sweep", fine.nd, dx.data, db.data, fine.winv.data, fine.mask.data, dz.data,
               *fine.resolution)
        sweep = ref.jacobi_sweep(x1, rhs, fluid, bnd, om)
        assert_close(dz.get(), sweep, atol=1e-5, name=f"jacobi {li}")
        base = on_system(rng, fine.shape, fsys)
        dz.set(base)
        launch(s, "jacobi_sweep_add", fine.nd, dx.data, db.data, fine.winv.data, fine.mask.data, dz.data,
               *fine.resolution)
        assert_close(dz.get(), base + sweep, atol=1e-5, name=f"jacobi_add {li}")
        # residual (the W-cycle's second right-hand side)
        launch(s, "residual", fine.nd, db.data, dx.data, fine.mask.data, dz.data, *fine.resolution)
        assert_close(dz.get(), (rhs - ref.apply_operator(x1, fluid, bnd)) * fsys, atol=1e-5, name=f"resid {li}")
        fluid = cfluid
    # dense_solve on the coarsest level: the pseudo-inverse of its operator
    last = s.levels[-1]
    lsys = ref.system_cells(fluid, bnd)
    rhs = on_system(rng, last.shape, lsys)
    if s.singular:
        rhs = (rhs - rhs[lsys].mean()) * lsys
    dx = dev(rt, np.zeros(last.shape))
    s._dense_solve(dev(rt, rhs), dx)
    a = ref.assemble_matrix(fluid, bnd).toarray()
    assert_close(a @ dx.get().ravel(), rhs.ravel(), atol=1e-4, name="coarsest A x = b")


def test_single_level_grid_solves_exactly(rt, rng):
    s = PressureSolver(rt, Grid(6, 5, 4), Boundaries(yhi="open"), tolerance=1e-6)
    assert len(s.levels) == 1
    u, v, w = random_velocity(rng, s.grid)
    du, dv, dw = (dev(rt, a) for a in (u, v, w))
    st = s.project(du, dv, dw)
    assert st.converged and st.iterations <= 2


# --- the preconditioner as an operator ---------------------------------------------

@pytest.mark.parametrize("cycle", ["W", "V"])
@pytest.mark.parametrize("res,bc,obst", [(AWKWARD[1], "open_top_right", True), (AWKWARD[0], "walls", True),
                                         (AWKWARD[1], "open_top", False)])
def test_multigrid_preconditioner_is_symmetric_positive_definite(rt, rng, res, bc, obst, cycle):
    s = solver_for(rt, res, bc, obst, cycle=cycle)
    system = ref.system_cells(fluid_of(res, obst), BOUNDARIES[bc])
    x = on_system(rng, s.grid.shape, system).astype(np.float64)
    y = on_system(rng, s.grid.shape, system).astype(np.float64)
    if s.singular:  # the constant is in the null space: compare on mean-free vectors
        x = (x - x[system].mean()) * system
        y = (y - y[system].mean()) * system
    mx = s.apply_preconditioner(dev(rt, x)).get().astype(np.float64)
    my = s.apply_preconditioner(dev(rt, y)).get().astype(np.float64)
    xmy, mxy = np.sum(x * my), np.sum(mx * y)
    scale = np.linalg.norm(x) * np.linalg.norm(my)
    assert abs(xmy - mxy) <= 1e-5 * scale, f"<x, My> = {xmy}, <Mx, y> = {mxy}"
    assert np.sum(x * mx) > 0 and np.sum(y * my) > 0
    assert np.all(mx[~system] == 0)
    # not the identity, not a no-op: one cycle reduces the residual of L e = x a lot
    lmx = ref.apply_operator(mx, fluid_of(res, obst), BOUNDARIES[bc])
    assert np.linalg.norm(x - lmx) < 0.5 * np.linalg.norm(x)


# --- the solver -------------------------------------------------------------------

@pytest.mark.parametrize("res,bc,obst", CASES, ids=CASE_IDS)
def test_projection_matches_scipy_and_is_divergence_free(rt, rng, res, bc, obst):
    tol = 1e-5
    s = solver_for(rt, res, bc, obst, tolerance=tol)
    g, fluid, bnd = s.grid, fluid_of(res, obst), BOUNDARIES[bc]
    u, v, w = random_velocity(rng, g)
    du, dv, dw = (dev(rt, a) for a in (u, v, w))
    st = s.project(du, dv, dw)
    assert isinstance(st, SolveStats) and st.converged and 0 < st.iterations <= 15, st
    assert st.residual <= tol
    got = [a.get() for a in (du, dv, dw)]
    system = ref.system_cells(fluid, bnd)
    div0 = ref.divergence(u, v, w, fluid) * system
    if s.singular:  # only the range part of the divergence can be removed
        div0 = (div0 - div0[system].mean()) * system
    bnorm = np.linalg.norm(div0)
    div1 = ref.divergence(*got, fluid) * system
    if s.singular:
        div1 = (div1 - div1[system].mean()) * system
    # the relation stated in the docs: div(u_new) = -r, so max|div| <= ||r|| <= tol ||b||,
    # plus the rounding of the face updates
    bound = st.residual * bnorm + 1e-5 * max(np.abs(u).max(), 1.0)
    assert np.abs(div1).max() <= bound, (np.abs(div1).max(), bound)
    if not s.singular:
        assert st.max_divergence <= bound
    eu, ev, ew, ephi = ref.project(u, v, w, fluid, bnd)
    for name, a, e, orig, free in zip("uvw", got, (eu, ev, ew), (u, v, w), ref.free_faces(fluid, bnd)):
        assert_close(a, e, atol=2e-4, rtol=0, name=name)
        assert np.array_equal(a[~free], orig[~free]), f"{name}: fixed faces changed"
    phi = s.phi.get()
    if s.singular:
        phi = phi - phi[system].mean()
    assert_close(phi, ephi, atol=5e-4 * max(1.0, np.abs(ephi).max()), name="phi")


@pytest.mark.parametrize("res,bc", [(AWKWARD[1], "open_top"), (AWKWARD[1], "walls"), (AWKWARD[0], "open_top_right")])
def test_manufactured_solution_is_recovered(rt, rng, res, bc):
    """u = grad phi* on the free faces: the projection must find phi = phi* and leave 0."""
    s = solver_for(rt, res, bc, True, tolerance=1e-6)
    g, fluid, bnd = s.grid, fluid_of(res, True), BOUNDARIES[bc]
    system = ref.system_cells(fluid, bnd)
    nx, ny, nz = res
    k, j, i = np.indices(g.shape)
    phi_star = (np.sin(2.1 * i / nx + 0.3) * np.cos(3.2 * j / ny) + 0.5 * np.sin(4.0 * k / nz)) * system
    if s.singular:
        phi_star = (phi_star - phi_star[system].mean()) * system
    u, v, w = ref.gradient(phi_star, fluid, bnd)
    du, dv, dw = (dev(rt, a) for a in (u, v, w))
    st = s.project(du, dv, dw)
    assert st.converged
    phi = s.phi.get()
    if s.singular:
        phi = (phi - phi[system].mean()) * system
    assert_close(phi, phi_star, atol=1e-4 * np.abs(phi_star).max(), name="phi")
    for name, a in zip("uvw", (du, dv, dw)):
        assert np.abs(a.get()).max() < 1e-4, f"{name} not removed"


def test_multigrid_needs_far_fewer_iterations_than_plain_cg(rt, rng):
    res = AWKWARD[1]
    its = {}
    for pc in ("multigrid", "jacobi", "none"):
        s = solver_for(rt, res, "open_top", True, preconditioner=pc, tolerance=1e-5, max_iterations=400)
        u, v, w = random_velocity(np.random.default_rng(7), s.grid)
        st = s.project(*(dev(rt, a) for a in (u, v, w)))
        assert st.converged, (pc, st)
        its[pc] = st.iterations
    assert 3 * its["multigrid"] <= its["none"], its
    assert 3 * its["multigrid"] <= its["jacobi"], its


def test_divergence_free_field_is_left_alone_and_a_random_one_is_not(rt, rng):
    res, bc = AWKWARD[1], "open_top"
    s = solver_for(rt, res, bc, True, tolerance=1e-6)
    u, v, w = random_velocity(rng, s.grid)
    du, dv, dw = (dev(rt, a) for a in (u, v, w))
    s.project(du, dv, dw)
    projected = [a.get() for a in (du, dv, dw)]
    assert max(np.abs(p - o).max() for p, o in zip(projected, (u, v, w))) > 0.1, "a random field was not changed"
    st = s.project(du, dv, dw)  # already divergence-free (to 1e-6): nearly nothing to do
    assert st.converged
    change = max(np.abs(a.get() - p).max() for a, p in zip((du, dv, dw), projected))
    assert change < 1e-4, change


def test_warm_start_is_kept_restorable_and_resettable(rt, rng):
    s = solver_for(rt, AWKWARD[1], "open_top", True, tolerance=1e-5)
    u, v, w = random_velocity(rng, s.grid)
    cold = s.project(*(dev(rt, a) for a in (u, v, w)))
    state = s.warm_start_state()
    # the same divergence again: the kept phi already solves it
    again = s.project(*(dev(rt, a) for a in (u, v, w)))
    assert again.iterations <= 1 < cold.iterations
    # restoring the state gives bit-identical results
    s.load_warm_start_state(state)
    a = [dev(rt, x) for x in (u, v, w)]
    s.project(*a)
    s.load_warm_start_state(state)
    b = [dev(rt, x) for x in (u, v, w)]
    s.project(*b)
    for x, y in zip(a, b):
        assert np.array_equal(x.get(), y.get())
    s.reset()
    assert not s.phi.get().any()
    assert s.project(*(dev(rt, x) for x in (u, v, w))).iterations == cold.iterations


def test_extrapolated_warm_start_follows_a_linear_trend(rt, rng):
    """div u grows linearly in time: the extrapolated guess is the solution."""
    res = AWKWARD[1]
    its = {}
    for mode in ("previous", "extrapolate"):
        s = solver_for(rt, res, "open_top", True, tolerance=1e-4, warm_start=mode)
        u0 = random_velocity(np.random.default_rng(3), s.grid)
        its[mode] = [s.project(*(dev(rt, t * a) for a in u0)).iterations for t in (1.0, 2.0, 3.0, 4.0)]
    assert its["extrapolate"][:2] == its["previous"][:2]  # nothing to extrapolate from yet
    assert max(its["extrapolate"][2:]) <= 1 < min(its["previous"][2:]), its
    # the checkpoint holds both solutions and resumes bit-identically
    s = solver_for(rt, res, "open_top", True, tolerance=1e-4, warm_start="extrapolate")
    u0 = random_velocity(rng, s.grid)
    for t in (1.0, 2.0):
        s.project(*(dev(rt, t * a) for a in u0))
    state = s.warm_start_state()
    assert state.shape == (2, *s.grid.shape)
    outs = []
    for _ in range(2):
        s.load_warm_start_state(state)
        d = [dev(rt, 3.5 * a) for a in u0]
        s.project(*d)
        outs.append([a.get() for a in d])
    for x, y in zip(*outs):
        assert np.array_equal(x, y)
    with pytest.raises(ValueError, match="state: expected shape"):
        solver_for(rt, res, "open_top", True).load_warm_start_state(state)


def test_pure_neumann_removes_the_range_part_and_keeps_phi_mean_free(rt, rng):
    res = AWKWARD[0]
    s = solver_for(rt, res, "walls", True, tolerance=1e-6)
    assert s.singular
    fluid = fluid_of(res, True)
    system = ref.system_cells(fluid, BOUNDARIES["walls"])
    u, v, w = random_velocity(rng, s.grid)
    u[:, :, 0] += 0.5  # a net inflow through a wall face: b has a nonzero mean
    du, dv, dw = (dev(rt, a) for a in (u, v, w))
    st = s.project(du, dv, dw)
    assert st.converged
    div0 = ref.divergence(u, v, w, fluid)
    div1 = ref.divergence(du.get(), dv.get(), dw.get(), fluid)
    # what is left is the uniform mean, which no gradient can remove
    assert_close(div1[system], np.full(system.sum(), div0[system].mean()), atol=1e-4, name="div after")
    assert abs(s.phi.get()[system].mean()) < 1e-4 * np.abs(s.phi.get()).max()


def test_zero_divergence_needs_no_iteration(rt):
    s = solver_for(rt, AWKWARD[0], "open_top", False)
    g = s.grid
    zeros = [cla.zeros(rt.queue, shape, np.float32) for shape in (g.u_shape, g.v_shape, g.w_shape)]
    st = s.project(*zeros)
    assert st == SolveStats(iterations=0, residual=0.0, converged=True, max_divergence=0.0)


def test_not_converged_is_reported(rt, rng):
    s = solver_for(rt, AWKWARD[1], "open_top", True, preconditioner="none", max_iterations=3)
    u, v, w = random_velocity(rng, s.grid)
    st = s.project(*(dev(rt, a) for a in (u, v, w)))
    assert st.iterations == 3 and not st.converged and st.residual > s.tolerance


def test_bad_arguments_are_named(rt):
    g = Grid(*AWKWARD[0])
    b = Boundaries(yhi="open")
    with pytest.raises(ValueError, match="preconditioner: expected one of"):
        PressureSolver(rt, g, b, preconditioner="ilu")
    with pytest.raises(ValueError, match="tolerance"):
        PressureSolver(rt, g, b, tolerance=0.0)
    with pytest.raises(ValueError, match="cycle"):
        PressureSolver(rt, g, b, cycle="F")
    with pytest.raises(ValueError, match="warm_start: expected one of"):
        PressureSolver(rt, g, b, warm_start="zero")
    with pytest.raises(ValueError, match=r"flags: expected shape \(7, 11, 13\)"):
        PressureSolver(rt, g, b, flags=np.zeros((13, 11, 7), np.uint8))
    with pytest.raises(TypeError, match="flags: expected dtype uint8"):
        PressureSolver(rt, g, b, flags=np.zeros(g.shape, np.int32))
    s = solver_for(rt, AWKWARD[0], "open_top", False)
    u, v, w = (cla.zeros(rt.queue, sh, np.float32) for sh in (g.u_shape, g.v_shape, g.w_shape))
    with pytest.raises(ValueError, match=r"v: expected shape \(7, 12, 13\)"):
        s.project(u, cla.zeros(rt.queue, g.shape, np.float32), w)
    with pytest.raises(TypeError, match="w: expected dtype float32"):
        s.project(u, v, cla.zeros(rt.queue, g.w_shape, np.float64))
    with pytest.raises(TypeError, match="u: expected a pyopencl.array.Array"):
        s.divergence(np.zeros(g.u_shape, np.float32), v, w)


@pytest.mark.parametrize("cycle", ["W", "V"])
@pytest.mark.parametrize("res,bc,obst", CASES[::3], ids=CASE_IDS[::3])
def test_the_one_work_item_coarse_visit_gives_the_bits_of_the_separate_launches(rt, rng, monkeypatch,
                                                                               res, bc, obst, cycle):
    """The visit of the level above the coarsest runs as one work-item (coarse_visit)
    where that level is small; with the threshold at 0 the same cycle runs as separate
    launches. The preconditioner's output is the same bit for bit (W: both visits,
    the second accumulating), and it is not the identity."""
    import clfluid.sim.pressure as pressure

    s = solver_for(rt, res, bc, obst, cycle=cycle)
    assert len(s.levels) >= 2 and s.levels[-2].ncells <= pressure.COARSE_VISIT_CELLS
    system = ref.system_cells(fluid_of(res, obst), BOUNDARIES[bc])
    r = dev(rt, on_system(rng, s.grid.shape, system))
    one = s.apply_preconditioner(r).get()
    monkeypatch.setattr(pressure, "COARSE_VISIT_CELLS", 0)
    separate = s.apply_preconditioner(r).get()
    assert np.array_equal(one, separate), f"differs by {np.abs(one - separate).max()}"
    assert np.abs(one - r.get()).max() > 1e-3


@pytest.mark.parametrize("cycle", ["W", "V"])
@pytest.mark.parametrize("bc,obst", [("walls", False), ("open_top_right", True)])
def test_the_two_level_coarse_visit_gives_the_bits_of_the_separate_launches(rt, rng, monkeypatch, bc, obst, cycle):
    """The visit of the level two above the coarsest, with its visits of the level below,
    runs as one work-item (coarse_visit2) where it is small; with its threshold at 0 the
    same cycle runs as one coarse_visit launch per visit of the level below and separate
    launches on it. The preconditioner's output is the same bit for bit."""
    import clfluid.sim.pressure as pressure

    res = (50, 42, 26)   # levels (50, 42, 26), (25, 21, 13), (13, 11, 7), (7, 6, 4)
    s = solver_for(rt, res, bc, obst, cycle=cycle)
    assert len(s.levels) == 4 and s._visit2_in_one(1) and not s._visit2_in_one(0)
    system = ref.system_cells(fluid_of(res, obst), BOUNDARIES[bc])
    r = dev(rt, on_system(rng, s.grid.shape, system))
    one = s.apply_preconditioner(r).get()
    monkeypatch.setattr(pressure, "COARSE_VISIT2_CELLS", 0)
    assert not s._visit2_in_one(1)
    separate = s.apply_preconditioner(r).get()
    assert np.array_equal(one, separate), f"differs by {np.abs(one - separate).max()}"
    assert np.abs(one - r.get()).max() > 1e-3


@pytest.mark.parametrize("bc,obst", [("open_top_right", True)])   # open faces on two axes and an obstacle
def test_the_interior_copies_of_the_stencils_give_the_bits_of_the_general_ones(rt, rng, monkeypatch, bc, obst):
    """Row vectors of interior cells (all six faces coupled, none on the grid's faces) run
    a copy of each stencil without edge tests and coupling bits; built with
    ROW_INTERIOR=0 every vector runs the general copy. The operator, the preconditioner
    (its smoother, residual and transfer passes) and a whole projection come out the same
    bit for bit, on a grid where most vectors are interior."""
    from clfluid.cl import load_kernels

    res = (41, 30, 19)
    s = solver_for(rt, res, bc, obst)
    assert s._vw == 1 or res[0] > 3 * s._vw   # interior vectors exist (not on a GPU's VW = 1)
    system = ref.system_cells(fluid_of(res, obst), BOUNDARIES[bc])
    x = dev(rt, on_system(rng, s.grid.shape, system))
    u, v, w = random_velocity(rng, s.grid)

    def run():
        s.reset()
        s._schedule = None                    # the bound cycle takes the kernels in use
        du, dv, dw = (dev(rt, a) for a in (u, v, w))
        st = s.project(du, dv, dw)
        return [s.apply_operator(x).get(), s.apply_preconditioner(x).get(), du.get(), dv.get(), dw.get(),
                s.phi.get()], st.iterations

    fast, it_fast = run()
    general = load_kernels(rt.context, "pressure", dict(s.defines, ROW_INTERIOR=0))
    assert general is not s._ks
    monkeypatch.setattr(s, "_ks", general)
    slow, it_slow = run()
    assert it_fast == it_slow > 0
    for name, a, b in zip(("Lx", "M^-1 x", "u", "v", "w", "phi"), fast, slow):
        assert np.array_equal(a, b), f"{name} differs by {np.abs(a - b).max()}"
    monkeypatch.undo()
    s._schedule = None
