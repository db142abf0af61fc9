"""kernels/sources.cl against clfluid.reference.sources; injected amounts and motion."""

import numpy as np
import pyopencl.array as cla
import pytest

from clfluid.reference import sources as ref
from clfluid.sim.grid import Grid
from clfluid.sim.sources import SourceShape, Sources, obstacle_flags
from clfluid.testing import assert_close, random_field
from tests.conftest import AWKWARD

H = 0.02


def _fields(rt, rng, g):
    host = [random_field(rng, g.shape, 0.0, 1.0), random_field(rng, g.shape, 0.0, 3.0)]
    host += [random_field(rng, s) for s in (g.u_shape, g.v_shape, g.w_shape)]
    return host, [cla.to_device(rt.queue, a) for a in host]


def _zeros(rt, g):
    return [cla.zeros(rt.queue, s, np.float32) for s in (g.shape, g.shape, g.u_shape, g.v_shape, g.w_shape)]


def _centroid(D, h):
    """Density-weighted centre (x, y, z) in metres of a cell-centred field."""
    pts = ref._points(D.shape, h, (0.5, 0.5, 0.5))
    return np.array([np.sum(p * D) for p in pts]) / np.sum(D)


@pytest.mark.parametrize("res", AWKWARD)
def test_inject_matches_reference(rt, rng, res):
    g = Grid(*res, h=H)
    ext = np.array(g.resolution) * H
    sources = [
        # a moving sphere with temperature and velocity, partly outside the domain
        SourceShape("sphere", tuple(ext * [0.3, 0.9, 0.5]), radius=3.3 * H, density_rate=2.0,
                    temperature=5.0, velocity=(0.5, 1.0, -0.25), moving_velocity=(0.3, -0.1, 0.05)),
        # an overlapping box with a sub-cell half size along z
        SourceShape("box", tuple(ext * [0.45, 0.6, 0.5] + 0.37 * H),
                    half_size=(2.6 * H, 1.7 * H, 0.3 * H), density_rate=3.0, temperature=2.0),
        # density only
        SourceShape("sphere", tuple(ext * [0.7, 0.3, 0.4]), radius=1.4 * H, density_rate=1.0),
    ]
    host, dev = _fields(rt, rng, g)
    Sources(rt, g).inject(*dev, sources, 0.7, 0.04)
    expected = ref.inject(*host, sources, 0.7, 0.04, H)
    for name, a, before, e in zip(("density", "temperature", "u", "v", "w"), dev, host, expected):
        # float32 sample positions carry ~1e-6 cells of rounding into the coverage,
        # which scales with the jump it blends (up to ~5 here)
        assert_close(a.get(), e, rtol=1e-5, atol=3e-5, name=name)
        assert not np.array_equal(a.get(), before), f"{name} unchanged"


def test_sphere_injects_rate_dt_volume(rt):
    g = Grid(33, 17, 25, h=H)
    r = 4.3 * H
    s = SourceShape("sphere", (16.4 * H, 8.7 * H, 12.2 * H), radius=r, density_rate=2.5)
    fields = _zeros(rt, g)
    Sources(rt, g).inject(*fields, [s], 0.0, 0.1)
    total = fields[0].get().astype(np.float64).sum() * H ** 3
    volume = 4.0 / 3.0 * np.pi * r ** 3
    assert total == pytest.approx(2.5 * 0.1 * volume, rel=0.03)
    # the documented ramp correction makes it much closer
    assert total == pytest.approx(2.5 * 0.1 * volume * (1 + (H / r) ** 2 / 4), rel=0.005)
    assert fields[0].get().max() == pytest.approx(0.25)  # full coverage inside


def test_box_injects_exactly_its_volume_and_sets_temperature(rt):
    g = Grid(20, 16, 12, h=H)
    half = (3.3 * H, 2.45 * H, 1.8 * H)
    s = SourceShape("box", (9.1 * H, 7.77 * H, 6.2 * H), half_size=half, density_rate=4.0,
                    temperature=7.0)
    fields = _zeros(rt, g)
    Sources(rt, g).inject(*fields, [s], 0.0, 0.05)
    D, T = fields[0].get(), fields[1].get()
    assert D.astype(np.float64).sum() * H ** 3 == pytest.approx(4.0 * 0.05 * 8 * np.prod(half), rel=1e-5)
    full = np.isclose(D, 0.2, rtol=1e-6)
    assert full.sum() > 0 and np.allclose(T[full], 7.0)
    assert np.all(T[D == 0] == 0)  # outside: untouched
    assert np.all((T >= 0) & (T <= 7.0))


@pytest.mark.parametrize("shape", ["sphere", "box"])
def test_moving_source_centroid_follows_it_smoothly(rt, shape):
    g = Grid(30, 16, 14, h=H)
    mv = (0.11, 0.03, -0.02)  # m/s
    kw = dict(radius=2.6 * H) if shape == "sphere" else dict(half_size=(1.7 * H, 2.2 * H, 1.3 * H))
    s = SourceShape(shape, (10.2 * H, 7.6 * H, 7.1 * H), density_rate=1.0, moving_velocity=mv, **kw)
    src = Sources(rt, g)
    c0 = None
    for t in (0.0, 0.05, 0.21, 1.0):  # displacements of 0, 0.3, 1.2 and 5.5 cells in x
        fields = _zeros(rt, g)
        src.inject(*fields, [s], t, 0.1)
        c = _centroid(fields[0].get().astype(np.float64), H)
        if c0 is None:
            c0 = c
            # sampling the coverage at cell centres biases the centroid by a few
            # hundredths of a cell; a source snapped to whole cells would be off by
            # up to half a cell
            assert np.allclose(c0 / H, np.array(s.centre) / H, atol=0.05)
        else:
            assert np.allclose((c - c0) / H, np.array(mv) * t / H, atol=0.08), t


def test_velocity_is_imposed_inside_and_untouched_outside(rt, rng):
    g = Grid(20, 16, 12, h=H)
    s = SourceShape("sphere", (10 * H, 5 * H, 6 * H), radius=3.0 * H, velocity=(0.0, 2.0, 0.5))
    host, dev = _fields(rt, rng, g)
    Sources(rt, g).inject(*dev, [s], 0.0, 0.1)
    v = dev[3].get()
    assert v[6, 5, 10] == pytest.approx(2.0)          # the face at the centre
    assert dev[4].get()[6, 5, 10] == pytest.approx(0.5)
    far = np.ones(g.v_shape, bool)
    far[1:11, 0:10, 5:16] = False
    assert np.array_equal(v[far], host[3][far])
    assert np.array_equal(dev[0].get(), host[0])       # no density rate, no temperature
    assert np.array_equal(dev[1].get(), host[1])


def test_source_outside_the_grid_does_nothing_and_arguments_are_checked(rt, rng):
    g = Grid(13, 11, 7, h=H)
    host, dev = _fields(rt, rng, g)
    src = Sources(rt, g)
    s = SourceShape("sphere", (-1.0, 0.1, 0.05), radius=0.05, density_rate=1.0, temperature=3.0)
    src.inject(*dev, [s], 0.0, 0.1)
    for a, b in zip(dev, host):
        assert np.array_equal(a.get(), b)
    with pytest.raises(ValueError, match="temperature: a source sets a temperature"):
        src.inject(dev[0], None, *dev[2:], [s], 0.0, 0.1)
    with pytest.raises(ValueError, match="density: expected shape"):
        src.inject(dev[2], *dev[1:], [s], 0.0, 0.1)
    with pytest.raises(ValueError, match="SourceShape.radius"):
        SourceShape("sphere", (0, 0, 0))
    with pytest.raises(ValueError, match="SourceShape.half_size"):
        SourceShape("box", (0, 0, 0), radius=1.0)
    with pytest.raises(ValueError, match="SourceShape.shape"):
        SourceShape("cone", (0, 0, 0), radius=1.0)


def test_obstacle_flags_mark_cells_whose_centre_is_inside():
    g = Grid(13, 11, 7, h=0.1)
    # x in [0.3, 0.7] holds cell centres 0.35..0.65 (cells 3..6); y [0.02, 0.22]: cells 0..1;
    # z [0.42, 0.58]: cell 4 (centre 0.45) and 5 (0.55)
    flags = obstacle_flags(g, [((0.5, 0.12, 0.5), (0.2, 0.1, 0.08))])
    assert flags.dtype == np.uint8 and flags.shape == g.shape
    expected = np.zeros(g.shape, np.uint8)
    expected[4:6, 0:2, 3:7] = 1
    assert np.array_equal(flags, expected)

    class Box:
        centre = (1.2, 1.0, 0.6)
        half_size = (0.1, 0.1, 0.1)

    both = obstacle_flags(g, [((0.5, 0.12, 0.5), (0.2, 0.1, 0.08)), Box()])
    assert both.sum() == expected.sum() + 2 * 2 * 2
    assert both[6, 10, 12] == 1
