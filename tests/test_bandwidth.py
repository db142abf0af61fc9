"""kernels/bandwidth.cl: the benchmark's copy kernel copies exactly (NumPy reference: the input)."""

import numpy as np
import pyopencl.array as cla
import pytest

from clfluid.bench.bandwidth import copy, copy_bandwidth


def test_copy_float4_reproduces_its_input_exactly(rt, rng):
    host = rng.standard_normal(4 * 1001).astype(np.float32)
    src = cla.to_device(rt.queue, host)
    out = cla.zeros_like(src)
    copy(rt, src, out=out)
    np.testing.assert_array_equal(out.get(), host)


def test_copy_refuses_sizes_not_divisible_by_four(rt):
    with pytest.raises(ValueError, match="divisible by 4"):
        copy(rt, cla.zeros(rt.queue, 7, np.float32))


def test_bandwidth_is_a_positive_finite_rate(rt):
    gbs = copy_bandwidth(rt, mbytes=4, repeats=3)
    assert np.isfinite(gbs) and gbs > 0
