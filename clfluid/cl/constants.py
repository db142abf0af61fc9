"""Compile-time constants that Python and the kernels share, defined once here.

The loader (:func:`clfluid.cl.loader.build`) passes ``PROGRAM_DEFINES[name]`` to every
build of ``kernels/<name>.cl`` as ``-D NAME=value`` (a caller's own defines take
precedence), and the kernels refuse to compile without them (``#error``), so a work-group
size or a lane count can never differ between a launch and the kernel it launches. The
Python side reads its values from here (``clfluid.sim.reduce.WORK_GROUP`` is
``PROGRAM_DEFINES["reduce"]["RED_WG"]``).
"""

from __future__ import annotations

from types import MappingProxyType

#: work-items per group of the stage-1 reductions (kernels/reduce.cl) and the elements each adds
RED_WG, RED_ITEMS = 128, 8
#: elements one work-item reduces in the chunk layout of the reductions and of update_solution_chunk
#: (CPU devices: kernels/reduce.cl, "the chunk layout"); a multiple of 32
RED_CHUNK = 1024
#: the same for update_solution, the conjugate-gradient update with its residual norm (kernels/pressure.cl)
UPD_WG, UPD_ITEMS = 128, 8
#: the slots of CG's scalars on the device (kernels/pressure.cl, "CG's scalars"): the float32
#: vector the update kernels read, and the state the scalar kernels keep (float64 where the
#: device has it)
CG_ALPHA, CG_BETA, CG_ZMEAN, CG_SKIP, CG_SLOTS = 0, 1, 2, 3, 4
CGS_RZ, CGS_RR, CGS_TARGET, CGS_ITERATIONS, CGS_CONVERGED, CGS_BREAKDOWN, CGS_PENDING = 0, 1, 2, 3, 4, 5, 6
CGS_SLOTS = 7
#: points per work-item of the MLS kernels (kernels/mls.cl computes them in float8: must be 8)
MLS_LANES = 8
#: cells of a row per work-item of tube_map_pair (kernels/tube.cl's foot search is float8: must be 8)
TUBE_LANES = 8

PROGRAM_DEFINES = MappingProxyType({
    "reduce": {"RED_WG": RED_WG, "RED_ITEMS": RED_ITEMS, "RED_CHUNK": RED_CHUNK},
    "pressure": {"UPD_WG": UPD_WG, "UPD_ITEMS": UPD_ITEMS, "RED_CHUNK": RED_CHUNK,
                 "CG_ALPHA": CG_ALPHA, "CG_BETA": CG_BETA, "CG_ZMEAN": CG_ZMEAN, "CG_SKIP": CG_SKIP,
                 "CGS_RZ": CGS_RZ, "CGS_RR": CGS_RR, "CGS_TARGET": CGS_TARGET,
                 "CGS_ITERATIONS": CGS_ITERATIONS, "CGS_CONVERGED": CGS_CONVERGED,
                 "CGS_BREAKDOWN": CGS_BREAKDOWN, "CGS_PENDING": CGS_PENDING},
    "mls": {"MLS_LANES": MLS_LANES},
    "tube": {"TUBE_LANES": TUBE_LANES},
})
