"""Every kernels/<name>.cl has a wrapper module of the same name that launches each of
its __kernels, and a test file of the same name."""

import re
from pathlib import Path

import pytest

from clfluid.cl import kernel_dir, load_kernels

REPO = Path(__file__).resolve().parents[1]
WRAPPER_DIRS = [REPO / "clfluid" / "sim", REPO / "clfluid" / "deform", REPO / "clfluid" / "bench",
                REPO / "clfluid" / "render"]


@pytest.mark.parametrize("cl_file", sorted(kernel_dir().glob("*.cl")), ids=lambda p: p.name)
def test_kernel_file_has_wrapper_and_test(rt, cl_file):
    name = cl_file.stem
    wrappers = [d / f"{name}.py" for d in WRAPPER_DIRS if (d / f"{name}.py").is_file()]
    assert wrappers, f"kernels/{name}.cl has no wrapper clfluid/sim/{name}.py"
    assert (REPO / "tests" / f"test_{name}.py").is_file(), f"kernels/{name}.cl has no tests/test_{name}.py"
    source = "\n".join(w.read_text() for w in wrappers)
    kernels = sorted(load_kernels(rt.context, name).kernels)  # as built, macros expanded
    assert kernels, f"kernels/{name}.cl defines no __kernel"
    unlaunched = [k for k in kernels if not re.search(rf"\.{k}\b|[\"']{k}[\"']", source)]
    assert not unlaunched, f"kernels/{name}.cl: no wrapper launches {unlaunched}"
