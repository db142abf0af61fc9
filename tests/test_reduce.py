"""Reducer (kernels/reduce.cl) against float64 NumPy, on awkward and block-edge sizes,
in both first-stage layouts (chunk: the CPU default; group: other devices)."""

import numpy as np
import pyopencl.array as cla
import pytest

from clfluid.reference import reduce as ref
from clfluid.cl.constants import RED_CHUNK
from clfluid.sim.reduce import BLOCK, Reducer, default_layout
from clfluid.testing import random_field
from tests.conftest import AWKWARD

# Awkward 3D grids, 1D sizes around the 1024-element block (partial last group), and
# one multi-million array for the accumulation error.
SHAPES = [(nz, ny, nx) for nx, ny, nz in AWKWARD] + [(1,), (BLOCK - 1,), (BLOCK + 1,), (5 * BLOCK + 77,)]
SHAPES += [(n,) for n in (RED_CHUNK - 1, RED_CHUNK, RED_CHUNK + 1, 3 * RED_CHUNK + 33) if (n,) not in SHAPES]


@pytest.fixture(scope="module", params=["chunk", "group"])
def red(rt, request):
    r = Reducer(rt, layout=request.param)
    assert r.layout == request.param
    return r


def test_a_cpu_device_reduces_in_chunks_by_default(rt):
    import pyopencl as cl

    expected = "chunk" if rt.queue.device.type & cl.device_type.CPU else "group"
    assert default_layout(rt.queue.device) == expected == Reducer(rt).layout
    with pytest.raises(ValueError, match="layout: expected one of .*got 'rows'"):
        Reducer(rt, layout="rows")


def test_the_layouts_agree_to_float32_rounding_and_exactly_on_max_and_counts(rt, rng):
    a = random_field(rng, (7 * RED_CHUNK + 5,))
    b = random_field(rng, (7 * RED_CHUNK + 5,), 0.0, 2.0)
    a[::97] = np.nan
    da, db = cla.to_device(rt.queue, a), cla.to_device(rt.queue, b)
    finite = cla.to_device(rt.queue, np.nan_to_num(a))
    chunk, group = Reducer(rt, layout="chunk"), Reducer(rt, layout="group")
    assert chunk.max_abs(da) == group.max_abs(da) == ref.max_abs(a)
    assert chunk.count_nonfinite(da) == group.count_nonfinite(da) == ref.count_nonfinite(a) > 0
    scale = float(np.abs(np.nan_to_num(a)).astype(np.float64).sum())
    assert abs(chunk.dot(finite, db) - group.dot(finite, db)) <= 4e-6 * scale
    assert abs(chunk.sum(finite) - group.sum(finite)) <= 2e-6 * scale


@pytest.mark.parametrize("shape", SHAPES)
def test_dot_sum_max_match_float64(rt, red, rng, shape):
    a = random_field(rng, shape)
    b = random_field(rng, shape, 0.0, 2.0)
    da, db = cla.to_device(rt.queue, a), cla.to_device(rt.queue, b)
    scale = float(np.abs(a.astype(np.float64)).sum())
    assert abs(red.dot(da, db) - ref.dot(a, b)) <= 1e-6 * 2 * scale + 1e-7
    assert abs(red.sum(da) - ref.total(a)) <= 1e-6 * scale + 1e-7
    assert red.max_abs(da) == ref.max_abs(a)
    assert red.count_nonfinite(da) == 0


def test_large_sum_error_stays_small(rt, red, rng):
    # 2.1e6 positive terms: a naive float32 running sum would be off by ~1e-3 relative.
    a = rng.uniform(0.0, 1.0, 2_100_001).astype(np.float32)
    da = cla.to_device(rt.queue, a)
    exact = ref.total(a)
    assert abs(red.sum(da) - exact) <= 2e-7 * exact
    assert abs(red.dot(da, da) - ref.dot(a, a)) <= 2e-7 * ref.dot(a, a)


def test_count_nonfinite_and_max_ignores_nan(rt, red, rng):
    nx, ny, nz = AWKWARD[1]
    a = random_field(rng, (nz, ny, nx))
    flat = a.reshape(-1)
    idx = rng.choice(flat.size, size=37, replace=False)
    flat[idx[:20]] = np.nan
    flat[idx[20:30]] = np.inf
    flat[idx[30:]] = -np.inf
    da = cla.to_device(rt.queue, a)
    assert red.count_nonfinite(da) == ref.count_nonfinite(a) == 37
    assert red.max_abs(da) == np.inf
    flat[idx[20:]] = 0.5
    da = cla.to_device(rt.queue, a)
    assert red.count_nonfinite(da) == 20
    assert red.max_abs(da) == ref.max_abs(a)


def test_views_with_offset_and_empty_arrays(rt, red, rng):
    a = random_field(rng, (3 * BLOCK + 5,))
    da = cla.to_device(rt.queue, a)
    view = da[BLOCK + 3:]
    assert view.offset > 0
    assert abs(red.sum(view) - ref.total(a[BLOCK + 3:])) <= 1e-5
    assert abs(red.dot(view, view) - ref.dot(a[BLOCK + 3:], a[BLOCK + 3:])) <= 1e-4
    empty = cla.empty(rt.queue, (0,), np.float32)
    assert red.sum(empty) == 0.0 and red.max_abs(empty) == 0.0 and red.count_nonfinite(empty) == 0


def test_bad_arguments_are_named(rt, red):
    d = cla.zeros(rt.queue, (10,), np.float32)
    with pytest.raises(TypeError, match="a: expected dtype float32"):
        red.sum(cla.zeros(rt.queue, (10,), np.float64))
    with pytest.raises(ValueError, match="b: expected 10 elements"):
        red.dot(d, cla.zeros(rt.queue, (11,), np.float32))
    with pytest.raises(TypeError, match="a: expected a pyopencl.array.Array"):
        red.max_abs(np.zeros(10, np.float32))


def test_counting_several_arrays_at_once_matches_one_by_one(rt, red, rng):
    """The simulator's per-step check: five fields of different sizes counted with one
    read-back; each count is that array's own (empty arrays count 0)."""
    from clfluid.cl.profile import KernelProfile

    sizes = [AWKWARD[1], (14, 11, 7), (13, 12, 7), (13, 11, 8)]
    arrays, expected = [], []
    for k, (nx, ny, nz) in enumerate(sizes):
        a = random_field(rng, (nz, ny, nx))
        a.reshape(-1)[rng.choice(a.size, size=3 * k + 1, replace=False)] = [np.nan, np.inf, -np.inf] * k + [np.nan]
        arrays.append(cla.to_device(rt.queue, a))
        expected.append(ref.count_nonfinite(a))
    arrays.insert(2, cla.empty(rt.queue, (0,), np.float32))
    expected.insert(2, 0)
    with KernelProfile() as prof:
        got = red.count_nonfinite_each(arrays)
    assert got == expected == [1, 4, 0, 7, 10]
    assert got == [red.count_nonfinite(a) for a in arrays]
    assert prof.read_backs == 1


def test_summing_several_arrays_at_once_matches_one_by_one(rt, red, rng):
    """The pressure solver's b.b and r.r: sums of arrays of different sizes with one
    read-back, each that array's own sum (an empty array sums to 0)."""
    from clfluid.cl.profile import KernelProfile

    hosts = [random_field(rng, (nz, ny, nx), -1.0, 2.0) for nx, ny, nz in (AWKWARD[1], (14, 11, 7), (13, 12, 7))]
    hosts.append(random_field(rng, (3 * RED_CHUNK + 33,)))
    arrays = [cla.to_device(rt.queue, a) for a in hosts]
    arrays.insert(1, cla.empty(rt.queue, (0,), np.float32))
    with KernelProfile() as prof:
        got = red.sum_each(arrays)
    assert prof.read_backs == 1
    assert got[1] == 0.0
    assert got == [red.sum(a) for a in arrays]
    expected = [float(a.sum(dtype=np.float64)) for a in hosts]
    np.testing.assert_allclose([g for i, g in enumerate(got) if i != 1], expected, rtol=1e-5)
