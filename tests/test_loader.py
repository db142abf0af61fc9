"""The kernel loader: every kernels/*.cl builds on PoCL, binding fixes scalar dtypes."""

import pytest

from clfluid.cl import kernel_dir, load_kernels
from clfluid.cl.loader import KernelNotFoundError, build

KERNEL_FILES = sorted(p.stem for p in kernel_dir().glob("*.cl"))


def test_kernel_dir_has_sources():
    assert (kernel_dir() / "common.h").is_file()
    assert KERNEL_FILES, "no kernels/*.cl found"


@pytest.mark.parametrize("name", KERNEL_FILES)
def test_every_kernel_file_builds_and_binds(rt, name):
    ks = load_kernels(rt.context, name)
    assert ks.kernels, f"kernels/{name}.cl defines no __kernel"
    for knl in ks.kernels.values():
        assert knl.num_args >= 1


def test_build_is_cached_per_context_and_options(rt):
    name = KERNEL_FILES[0]
    assert build(rt.context, name) is build(rt.context, name)
    assert build(rt.context, name, {"CLFLUID_TEST_DEFINE": 1}) is not build(rt.context, name)


def test_missing_kernel_file_is_a_clear_error(rt):
    with pytest.raises(KernelNotFoundError, match="no kernel file .*does_not_exist.cl"):
        build(rt.context, "does_not_exist")


def test_unknown_kernel_name_lists_the_available_ones(rt):
    ks = load_kernels(rt.context, KERNEL_FILES[0])
    with pytest.raises(AttributeError, match="has no kernel 'no_such_kernel'"):
        ks.no_such_kernel
