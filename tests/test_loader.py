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


def test_a_launch_schedule_replays_what_it_recorded(rt):
    """LaunchSchedule (clfluid/cl/schedule.py): recorded through a stand-in that enqueues
    nothing, replayed with the arguments bound once; the same results as the direct
    launches, each replay again, and recorded in a profile under program.kernel."""
    import numpy as np
    import pyopencl.array as cla

    from clfluid.cl.profile import KernelProfile
    from clfluid.cl.schedule import LaunchSchedule
    from clfluid.sim.grid import Boundaries

    q = rt.queue
    ks = load_kernels(rt.context, "pressure", dict(Boundaries().defines(), VW=1))
    a = cla.to_device(q, np.arange(24, dtype=np.float32).reshape(2, 3, 4))
    b = cla.to_device(q, np.full((2, 3, 4), 10.0, np.float32))

    def body(k):  # phi <- 2 phi - prev, prev <- old phi, twice
        k.extrapolate_guess(q, (4, 3, 2), None, a.data, b.data, 4, 3, 2)
        k.extrapolate_guess(q, (4, 3, 2), None, a.data, b.data, 4, 3, 2)

    x0 = np.arange(24, dtype=np.float32).reshape(2, 3, 4)
    sched = LaunchSchedule(ks, body)
    assert len(sched) == 2
    assert np.array_equal(a.get(), x0), "recording launched something"
    with KernelProfile() as prof:
        sched.enqueue(q)
    x1, p1 = 2 * x0 - 10, x0
    x2 = 2 * x1 - p1
    assert np.array_equal(a.get(), x2) and np.array_equal(b.get(), x1)
    assert [name for name, _, _ in prof.events] == ["pressure.extrapolate_guess"] * 2
    sched.enqueue(q)
    assert np.array_equal(a.get(), 2 * (2 * x2 - x1) - x2)
    with pytest.raises(AttributeError, match="has no kernel 'nope'"):
        LaunchSchedule(ks, lambda k: k.nope(q, (1,), None))
