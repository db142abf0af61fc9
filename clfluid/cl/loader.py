"""The one kernel loader: ``kernels/<name>.cl`` + the shared header + ``-D`` defines.

* The source handed to the OpenCL compiler is self-contained: ``kernels/common.h`` is
  prepended as text, so no ``-I`` path (and no quoting of it) reaches PoCL.
* Constants shared with Python (:data:`clfluid.cl.constants.PROGRAM_DEFINES`) are added
  to every build of their program as ``-D``; a caller's ``defines`` take precedence.
* Programs are cached per context on ``(source, options)``.
* Every build is timed (:func:`build_seconds`): a fresh PoCL cache compiles each program
  here and each kernel's work-group function at its first launch, which is why the
  runners warm up before they time anything (see ``clfluid.sim.runner``).
* :func:`load_kernels` binds every ``__kernel`` of a program **once** and fixes its
  scalar argument dtypes from the kernel's own signature (queried with
  ``-cl-kernel-arg-info``), so a Python float can never reach a kernel as a double and
  nothing is looked up by name on each call.
"""

from __future__ import annotations

import importlib.util
import logging
import time
from pathlib import Path
from types import MappingProxyType

import numpy as np

from clfluid.cl import profile
from clfluid.cl.constants import PROGRAM_DEFINES
from clfluid.errors import ClfluidError

logger = logging.getLogger(__name__)

HEADER = "common.h"

_SCALAR_TYPES = {
    "char": np.int8, "uchar": np.uint8, "short": np.int16, "ushort": np.uint16,
    "int": np.int32, "uint": np.uint32, "long": np.int64, "ulong": np.uint64,
    "float": np.float32, "double": np.float64,
    "unsigned char": np.uint8, "unsigned int": np.uint32,
}


class KernelNotFoundError(ClfluidError, FileNotFoundError):
    """A kernel source file (or the kernel directory itself) could not be found."""


def kernel_dir() -> Path:
    """Directory holding the ``.cl`` sources.

    In a wheel it is the package-data directory of ``clfluid.kernels``; in a source
    checkout (or an editable install) it is ``kernels/`` at the repository top level.
    """
    candidates = []
    spec = importlib.util.find_spec("clfluid.kernels")
    if spec is not None and spec.submodule_search_locations:
        candidates.extend(Path(p) for p in spec.submodule_search_locations)
    candidates.append(Path(__file__).resolve().parents[2] / "kernels")
    for c in candidates:
        if (c / HEADER).is_file():
            return c
    raise KernelNotFoundError(
        "clfluid's OpenCL kernel directory was not found (looked in: "
        + ", ".join(str(c) for c in candidates)
        + "); reinstall clfluid with `pip install .` so that kernels/ ships as package data"
    )


def read_source(name: str) -> str:
    """Header + ``kernels/<name>.cl`` as one self-contained source string."""
    d = kernel_dir()
    path = d / f"{name}.cl"
    if not path.is_file():
        available = sorted(p.stem for p in d.glob("*.cl"))
        raise KernelNotFoundError(f"no kernel file {path} (available: {available})")
    header = (d / HEADER).read_text()
    return f"{header}\n#line 1 \"{name}.cl\"\n{path.read_text()}"


# Programs that read simulated smoke fields in bulk are built with denormals flushed to
# zero (``load_kernels(..., options=(FLUSH_DENORMALS,))``). A smoke field's thin edge holds
# float32 denormals (a few per cent of the voxels of a simulated plume, density < 1.2e-38,
# far below anything visible or physical), and on the CPU every vector operation that
# touches one takes a slow path (a microcode assist), so the warp, centroid and render
# programs are several times faster on real frames with the flush. The simulator's
# kernels are built without it: there it measured slightly slower. Results change by at
# most the flushed values themselves (< 1.2e-38). Measurements: docs/benchmarks.md.
FLUSH_DENORMALS = "-cl-denorms-are-zero"


def _options(defines: dict | None, extra=()) -> list[str]:
    opts = ["-cl-kernel-arg-info", *extra]
    for key, value in sorted((defines or {}).items()):
        if isinstance(value, bool):
            value = int(value)
        if isinstance(value, float):
            value = f"{value!r}f"
        opts.append(f"-D{key}={value}")
    return opts


_PROGRAMS: dict = {}
_BUILD_SECONDS = [0.0]


def build_seconds() -> float:
    """Seconds this process has spent in OpenCL program builds so far (cache hits cost ~0)."""
    return _BUILD_SECONDS[0]


def build(ctx, name: str, defines: dict | None = None, options=()):
    """Build ``kernels/<name>.cl`` for ``ctx`` with ``-D`` ``defines`` and extra compiler
    ``options`` (e.g. :data:`FLUSH_DENORMALS`); cached."""
    import pyopencl as cl

    source = read_source(name)
    options = tuple(_options({**PROGRAM_DEFINES.get(name, {}), **(defines or {})}, options))
    key = (ctx.int_ptr, source, options)
    prg = _PROGRAMS.get(key)
    if prg is None:
        logger.debug("building %s.cl with %s", name, " ".join(options))
        t0 = time.perf_counter()
        try:
            prg = cl.Program(ctx, source).build(options=list(options))
        except cl.RuntimeError as exc:  # compile errors: keep the log readable
            raise RuntimeError(f"OpenCL build of kernels/{name}.cl failed:\n{exc}") from exc
        finally:
            _BUILD_SECONDS[0] += time.perf_counter() - t0
        logger.debug("built %s.cl in %.2f s", name, time.perf_counter() - t0)
        _PROGRAMS[key] = prg
    return prg


class KernelSet:
    """The kernels of one program, bound once, scalar argument dtypes fixed.

    Attribute access returns the bound ``pyopencl.Kernel``; call it as
    ``ks.name(queue, global_size, local_size, *args)``.
    """

    def __init__(self, program, name: str):
        import pyopencl as cl

        self.name = name
        self.program = program
        kernels, self.arg_dtypes = {}, {}
        for knl in program.all_kernels():
            dtypes = []
            for i in range(knl.num_args):
                qual = knl.get_arg_info(i, cl.kernel_arg_info.ADDRESS_QUALIFIER)
                if qual == cl.kernel_arg_address_qualifier.PRIVATE:
                    tname = knl.get_arg_info(i, cl.kernel_arg_info.TYPE_NAME).strip()
                    if tname not in _SCALAR_TYPES:
                        raise TypeError(
                            f"kernels/{name}.cl: {knl.function_name} argument {i} has "
                            f"type {tname!r}, which the loader cannot bind"
                        )
                    dtypes.append(_SCALAR_TYPES[tname])
                else:
                    dtypes.append(None)
            knl.set_scalar_arg_dtypes(dtypes)
            kernels[knl.function_name] = knl
            self.arg_dtypes[knl.function_name] = tuple(dtypes)
        self.kernels = MappingProxyType(kernels)

    def __getattr__(self, item):
        try:
            knl = self.__dict__["kernels"][item]
        except KeyError:
            raise AttributeError(
                f"kernels/{self.name}.cl has no kernel {item!r} "
                f"(has: {sorted(self.__dict__.get('kernels', {}))})"
            ) from None
        if profile.active() is not None:  # clfluid bench sim --profile
            return profile.TimedKernel(knl, f"{self.name}.{item}")
        return knl


_KERNEL_SETS: dict = {}


def load_kernels(ctx, name: str, defines: dict | None = None, options=()) -> KernelSet:
    """Build (cached) and bind all kernels of ``kernels/<name>.cl``."""
    prg = build(ctx, name, defines, options)
    key = id(prg)
    ks = _KERNEL_SETS.get(key)
    if ks is None:
        ks = KernelSet(prg, name)
        _KERNEL_SETS[key] = ks
    return ks
