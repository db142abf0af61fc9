"""Constants shared by Python and the kernels: defined once in clfluid.cl.constants, reaching
every build as -D, refused by the kernels when missing, and honoured when changed."""

import re

import numpy as np
import pyopencl as cl
import pyopencl.array as cla
import pytest

from clfluid.cl import load_kernels
from clfluid.cl.constants import PROGRAM_DEFINES
from clfluid.cl.loader import kernel_dir, read_source
from clfluid.reference import reduce as ref
from clfluid.sim.reduce import BLOCK, Reducer
from clfluid.testing import random_field


def build_options(rt, ks) -> str:
    return ks.program.get_build_info(rt.device, cl.program_build_info.OPTIONS)


@pytest.mark.parametrize("name", sorted(PROGRAM_DEFINES))
def test_the_build_gets_the_python_values_and_the_source_does_not_repeat_them(rt, name):
    options = build_options(rt, load_kernels(rt.context, name)).split()
    text = (kernel_dir() / f"{name}.cl").read_text()
    for key, value in PROGRAM_DEFINES[name].items():
        assert f"-D{key}={value}" in options, options
        assert not re.search(rf"^\s*#\s*define\s+{key}\b", text, re.M), f"kernels/{name}.cl defines {key} itself"


@pytest.mark.parametrize("name", sorted(PROGRAM_DEFINES))
def test_a_build_without_the_defines_is_refused_by_name(rt, name):
    with pytest.raises(cl.RuntimeError) as info:
        cl.Program(rt.context, read_source(name)).build()
    missing = sorted(PROGRAM_DEFINES[name])[0]
    assert missing in str(info.value)


@pytest.mark.parametrize("work_group", [8, 64, 256])
def test_reductions_with_another_work_group_match_float64(rt, rng, work_group):
    red = Reducer(rt, work_group=work_group, layout="group")  # (the chunk layout has no groups)
    assert f"-DRED_WG={work_group}" in build_options(rt, red._ks).split()
    for n in (1, work_group * 8 - 1, 3 * BLOCK + 77):
        a = random_field(rng, (n,))
        b = random_field(rng, (n,), 0.0, 2.0)
        da, db = cla.to_device(rt.queue, a), cla.to_device(rt.queue, b)
        scale = float(np.abs(a.astype(np.float64)).sum())
        assert abs(red.sum(da) - ref.total(a)) <= 1e-6 * scale + 1e-7
        assert abs(red.dot(da, db) - ref.dot(a, b)) <= 2e-6 * scale + 1e-7
        assert red.max_abs(da) == ref.max_abs(a)
    a[n // 2] = np.nan                      # the non-finite count groups the same way
    assert red.count_nonfinite(cla.to_device(rt.queue, a)) == 1


def test_a_work_group_that_is_not_a_multiple_of_8_is_refused(rt):
    with pytest.raises(ValueError, match="work_group: expected a positive multiple of 8, got 12"):
        Reducer(rt, work_group=12)
