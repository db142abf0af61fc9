"""kernels/forces.cl against clfluid.reference.forces, and the physics they must obey."""

import numpy as np
import pyopencl.array as cla
import pytest

from clfluid.reference import boundary as ref_boundary
from clfluid.reference import forces as ref
from clfluid.sim.forces import Forces
from clfluid.sim.grid import Boundaries, Grid
from clfluid.testing import assert_close, random_field
from tests.conftest import AWKWARD

H = 0.05


def _flags(rng, g, p=0.1):
    return (rng.random(g.shape) < p).astype(np.uint8)


def _dev(rt, *arrays):
    return [cla.to_device(rt.queue, np.ascontiguousarray(a, np.float32)) for a in arrays]


def _velocity(rng, g):
    return [random_field(rng, s) for s in (g.u_shape, g.v_shape, g.w_shape)]


def _vortex(g, axis="y", core=3.0):
    """Lamb-Oseen-like vortex around a line through the domain centre, parallel to
    ``axis``; its vorticity peaks on the axis and decays outward. Returns (u, v, w)."""
    nz, ny, nx = g.shape
    c = np.array([nx, ny, nz]) / 2.0 + 0.3  # off the cell lattice

    def velocity_at(x, y, z):
        p = [x - c[0], y - c[1], z - c[2]]
        a = "xyz".index(axis)
        q1, q2 = [p[b] for b in range(3) if b != a]  # the plane normal to the axis
        r2 = q1 ** 2 + q2 ** 2 + 1e-12
        s = (1.0 - np.exp(-r2 / core ** 2)) / r2  # speed / r
        vel = [np.zeros_like(r2) for _ in range(3)]
        b1, b2 = [b for b in range(3) if b != a]
        # rotation from b1 towards b2 in the plane normal to the axis
        vel[b1], vel[b2] = -s * q2, s * q1
        return vel

    out = []
    for comp, shape in enumerate((g.u_shape, g.v_shape, g.w_shape)):
        z, y, x = np.meshgrid(*(np.arange(n, dtype=float) for n in shape), indexing="ij")
        pos = [x + 0.5, y + 0.5, z + 0.5]
        pos[comp] -= 0.5  # the face of component comp sits on the cell boundary
        out.append(velocity_at(*pos)[comp].astype(np.float32))
    return out


# ------------------------------------------------------------------ buoyancy ------

@pytest.mark.parametrize("res", AWKWARD)
def test_buoyancy_matches_reference(rt, rng, res):
    g = Grid(*res, h=H)
    flags = _flags(rng, g)
    v = random_field(rng, g.v_shape)
    D = random_field(rng, g.shape, 0.0, 2.0)
    T = random_field(rng, g.shape, 280.0, 320.0)
    kw = dict(alpha=0.7, beta=0.05, ambient=300.0, dt=0.04)
    vd, Dd, Td = _dev(rt, v, D, T)
    Forces(rt, g, Boundaries(), flags).buoyancy(vd, Dd, Td, **kw)
    assert_close(vd.get(), ref.buoyancy(v, D, T, flags=flags, **kw), rtol=1e-5, atol=1e-6, name="v")


def test_buoyancy_neutral_hot_and_dense(rt, rng):
    g = Grid(13, 11, 7, h=H)
    f = Forces(rt, g, Boundaries())
    kw = dict(alpha=2.0, beta=0.5, ambient=300.0, dt=0.1)
    v0 = random_field(rng, g.v_shape)
    zeros = np.zeros(g.shape, np.float32)
    ambient = np.full(g.shape, 300.0, np.float32)

    # no smoke at ambient temperature: nothing changes
    vd, Dd, Td = _dev(rt, v0, zeros, ambient)
    f.buoyancy(vd, Dd, Td, **kw)
    assert np.array_equal(vd.get(), v0)

    # one hot cell: its two y-faces accelerate upward by dt*beta*dT/2, nothing else moves
    T = ambient.copy()
    T[3, 5, 6] += 10.0
    vd, Dd, Td = _dev(rt, v0, zeros, T)
    f.buoyancy(vd, Dd, Td, **kw)
    dv = vd.get() - v0
    assert np.argwhere(dv != 0).tolist() == [[3, 5, 6], [3, 6, 6]]
    assert dv[3, 5, 6] == pytest.approx(0.1 * 0.5 * 10.0 / 2, rel=1e-4)
    assert dv[3, 6, 6] == pytest.approx(dv[3, 5, 6], rel=1e-4)

    # dense cold smoke sinks
    D = np.full(g.shape, 1.0, np.float32)
    vd, Dd, Td = _dev(rt, v0, D, ambient - 1.0)
    f.buoyancy(vd, Dd, Td, **kw)
    dv = vd.get() - v0
    assert np.all(dv[:, 1:-1] < 0)
    assert_close(dv[:, 1:-1], np.full_like(dv[:, 1:-1], 0.1 * (-0.5 - 2.0)), rtol=1e-4, name="dv")
    assert np.all(dv[:, [0, -1]] == 0)  # boundary faces are the boundary kernel's


# ---------------------------------------------------------------------- wind ------

@pytest.mark.parametrize("res", AWKWARD)
@pytest.mark.parametrize("y_range", [None, (2.5, 6.2)])
def test_wind_matches_reference(rt, rng, res, y_range):
    g = Grid(*res, h=H)
    flags = _flags(rng, g)
    u = random_field(rng, g.u_shape)
    ud, = _dev(rt, u)
    Forces(rt, g, Boundaries(), flags).wind(ud, acceleration=1.5, dt=0.04, y_range=y_range)
    assert_close(ud.get(), ref.wind(u, acceleration=1.5, dt=0.04, y_range=y_range, flags=flags), name="u")


def test_wind_pushes_interior_rows_in_range_only(rt):
    g = Grid(13, 11, 7, h=H)
    u = cla.zeros(rt.queue, g.u_shape, np.float32)
    Forces(rt, g, Boundaries()).wind(u, acceleration=2.0, dt=0.25, y_range=(2.5, 4.5))
    du = u.get()
    assert np.all(du[:, 2:5, 1:-1] == 0.5)
    du[:, 2:5, 1:-1] = 0
    assert not du.any()


# ------------------------------------------------------- vorticity confinement ----

@pytest.mark.parametrize("res", AWKWARD)
def test_vorticity_matches_reference(rt, rng, res):
    g = Grid(*res, h=H)
    u, v, w = _velocity(rng, g)
    got = [a.get() for a in Forces(rt, g, Boundaries()).vorticity(*_dev(rt, u, v, w))]
    omega = ref.vorticity(u, v, w, H)
    scale = np.abs(omega).max()
    for c in range(3):
        assert_close(got[c], omega[..., c], rtol=1e-5, atol=1e-6 * scale, name=f"omega_{'xyz'[c]}")
    assert_close(got[3], np.linalg.norm(omega, axis=-1), rtol=1e-5, atol=1e-6 * scale, name="|omega|")


@pytest.mark.parametrize("res", AWKWARD)
def test_vorticity_confinement_matches_reference(rt, rng, res):
    g = Grid(*res, h=H)
    flags = _flags(rng, g)
    u, v, w = _velocity(rng, g)
    dev = _dev(rt, u, v, w)
    kw = dict(epsilon=0.4, dt=0.04)
    Forces(rt, g, Boundaries(), flags).vorticity_confinement(*dev, **kw)
    expected = ref.vorticity_confinement(u, v, w, H, flags=flags, **kw)
    for name, a, b, e in zip("uvw", dev, (u, v, w), expected):
        # compare the increments: N = grad|omega| / |grad|omega|| amplifies float32
        # rounding where the gradient nearly vanishes, so the tolerance is relative to
        # the largest increment
        inc, inc_ref = a.get() - b, e - b
        assert np.abs(inc_ref).max() > 0, name
        assert_close(inc, inc_ref, rtol=1e-3, atol=1e-4 * np.abs(inc_ref).max(), name=name)


@pytest.mark.parametrize("kind", ["zero", "uniform", "solid-body"])
def test_confinement_is_exactly_zero_for_flat_vorticity(rt, rng, kind):
    g = Grid(13, 11, 7, h=H)
    if kind == "zero":
        host = [np.zeros(s, np.float32) for s in (g.u_shape, g.v_shape, g.w_shape)]
    elif kind == "uniform":
        host = [np.full(s, c, np.float32) for s, c in zip((g.u_shape, g.v_shape, g.w_shape), (1.5, -0.25, 0.75))]
    else:  # rotation about y at a constant rate: uniform vorticity, no gradient of |omega|
        host = [np.zeros(s, np.float32) for s in (g.u_shape, g.v_shape, g.w_shape)]
        z = np.arange(g.nz)[:, None, None] + 0.5
        x = np.arange(g.nx)[None, None, :] + 0.5
        host[0][:] = -(z - 3.0) * 0.5
        host[2][:] = (x - 6.0) * 0.5
        host[0] = host[0].astype(np.float32)
        host[2] = host[2].astype(np.float32)
    dev = _dev(rt, *host)
    Forces(rt, g, Boundaries()).vorticity_confinement(*dev, epsilon=1.0, dt=0.1)
    for name, a, b in zip("uvw", dev, host):
        assert np.array_equal(a.get(), b), name


@pytest.mark.parametrize("axis", ["x", "y"])
def test_confinement_spins_a_vortex_up_and_is_normal_to_omega(rt, axis):
    g = Grid(24, 20, 16, h=H)
    host = _vortex(g, axis)
    dev = _dev(rt, *host)
    f = Forces(rt, g, Boundaries())
    omega = [o.get() for o in f.vorticity(*dev)]
    a = "xyz".index(axis)
    assert all(np.all(omega[b] == 0) for b in range(3) if b != a)  # omega is along the axis
    assert np.abs(omega[a]).max() > 0
    f.vorticity_confinement(*dev, epsilon=0.5, dt=0.1)
    inc = [d.get() - h0 for d, h0 in zip(dev, host)]
    # f = N x omega is orthogonal to omega: no push along the vortex axis, exactly
    assert np.all(inc[a] == 0)
    # and it is nonzero and along the flow (azimuthal), reinforcing the rotation:
    # split the cell-centred increment into its along-flow and radial parts
    inc_c = np.stack(ref.cell_velocity(*inc), axis=-1)
    vel_c = np.stack(ref.cell_velocity(*host), axis=-1)
    e_flow = vel_c / np.linalg.norm(vel_c, axis=-1, keepdims=True)
    e_radial = np.cross(e_flow, np.eye(3)[a])
    along = np.sum(inc_c * e_flow, axis=-1)
    radial = np.sum(inc_c * e_radial, axis=-1)
    assert np.abs(along).sum() > 0
    assert along.sum() > 0.9 * np.abs(along).sum()
    assert np.abs(radial).sum() < 0.15 * np.abs(along).sum()


def test_reference_force_is_orthogonal_to_omega(rng):
    g = Grid(13, 11, 7, h=H)
    u, v, w = _velocity(rng, g)
    f = ref.confinement_force(u, v, w, H, 0.5)
    omega = ref.vorticity(u, v, w, H)
    dot = np.sum(f * omega, axis=-1)
    assert np.abs(dot).max() <= 1e-9 * np.abs(f).max() * np.abs(omega).max()


def test_forces_never_touch_fixed_faces(rt, rng):
    g = Grid(13, 11, 7, h=H)
    flags = _flags(rng, g, 0.2)
    bounds = Boundaries(xhi="open", yhi="open")
    u, v, w = _velocity(rng, g)
    D = random_field(rng, g.shape, 0.0, 1.0)
    T = random_field(rng, g.shape, 0.0, 10.0)
    dev = _dev(rt, u, v, w)
    Dd, Td = _dev(rt, D, T)
    f = Forces(rt, g, bounds, flags)
    f.buoyancy(dev[1], Dd, Td, alpha=1.0, beta=1.0, ambient=0.0, dt=0.1)
    f.wind(dev[0], acceleration=3.0, dt=0.1)
    f.vorticity_confinement(*dev, epsilon=1.0, dt=0.1)
    fixed = ref_boundary.fixed_face_masks(g, bounds, flags)
    for name, a, b, m in zip("uvw", dev, (u, v, w), fixed):
        a = a.get()
        assert np.array_equal(a[m], b[m]), f"{name}: a fixed face was forced"
        assert not np.array_equal(a[~m], b[~m]), f"{name}: nothing was forced"


def test_arguments_are_checked(rt):
    g = Grid(13, 11, 7, h=H)
    f = Forces(rt, g, Boundaries())
    u, v, w = (cla.zeros(rt.queue, s, np.float32) for s in (g.u_shape, g.v_shape, g.w_shape))
    with pytest.raises(ValueError, match="u: expected shape"):
        f.wind(v, acceleration=1.0, dt=0.1)
    with pytest.raises(ValueError, match="dt: expected >= 0"):
        f.vorticity_confinement(u, v, w, epsilon=1.0, dt=-0.1)
    with pytest.raises(ValueError, match="density"):
        f.buoyancy(v, u, u, alpha=1.0, beta=1.0, ambient=0.0, dt=0.1)
    with pytest.raises(ValueError, match="y_range"):
        f.wind(u, acceleration=1.0, dt=0.1, y_range=(5.0, 1.0))
    with pytest.raises(TypeError, match="pyopencl.array.Array"):
        f.wind(np.zeros(g.u_shape, np.float32), acceleration=1.0, dt=0.1)
