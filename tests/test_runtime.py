"""The OpenCL runtime: device selection and its error messages, PoCL's cache location."""

import os

import pytest

from clfluid.cl import runtime
from clfluid.cl.runtime import NoOpenCLDeviceError, get_runtime, select_device


def test_default_device_is_pocl_on_the_cpu():
    import pyopencl as cl

    dev = select_device(None)
    assert "portable computing language" in dev.platform.name.lower()
    assert dev.type & cl.device_type.CPU


def test_spec_by_index_and_by_name_pick_the_same_device(monkeypatch):
    monkeypatch.delenv(runtime.DEVICE_ENV, raising=False)
    by_index = select_device("0:0")
    assert select_device("pocl").int_ptr == by_index.int_ptr
    monkeypatch.setenv(runtime.DEVICE_ENV, "0:0")
    assert select_device(None).int_ptr == by_index.int_ptr


def test_unmatched_spec_lists_what_was_found():
    with pytest.raises(NoOpenCLDeviceError, match=r"'9:9'.*found: 0:0 = "):
        select_device("9:9")


def test_no_platform_at_all_says_how_to_fix_it(monkeypatch):
    import pyopencl as cl

    monkeypatch.setattr(cl, "get_platforms", lambda: [])
    with pytest.raises(NoOpenCLDeviceError, match=r"no OpenCL platform was found.*pip install 'pyopencl\[pocl\]'"):
        select_device(None)


def test_pocl_kernel_cache_lives_in_the_user_cache_not_the_package():
    get_runtime()
    cache = os.environ["POCL_CACHE_DIR"]
    import clfluid

    assert not cache.startswith(os.path.dirname(clfluid.__file__))
    assert os.path.isdir(cache)


def test_describe_reports_device_and_versions():
    d = get_runtime().describe()
    assert d["platform"] and d["device"] and "PoCL" in d["platform_version"] and d["pyopencl"]
