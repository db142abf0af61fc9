"""Argument checks at the boundary of every kernel wrapper, before any device work.

Messages name the parameter and say what was expected and what was got.
"""

from __future__ import annotations

import math

import numpy as np
import pyopencl.array as cla


def check_field(name, arr, shape, dtype=np.float32):
    """Raise unless ``arr`` is a C-contiguous ``pyopencl.array.Array`` of ``shape``/``dtype``."""
    if not isinstance(arr, cla.Array):
        raise TypeError(f"{name}: expected a pyopencl.array.Array, got {type(arr).__name__}")
    if arr.dtype != np.dtype(dtype):
        raise TypeError(f"{name}: expected dtype {np.dtype(dtype)}, got {arr.dtype}")
    if tuple(arr.shape) != tuple(shape):
        raise ValueError(f"{name}: expected shape {tuple(shape)}, got {tuple(arr.shape)}")
    if not arr.flags.c_contiguous or arr.offset != 0:
        raise ValueError(f"{name}: expected a C-contiguous array without offset (a whole buffer)")


def check_volume(name, field):
    """Raise unless ``field`` is a whole float32 device array ``(nz, ny, nx)`` of fewer
    than 2**31 cells, every extent >= 1; return its shape as ints."""
    if not isinstance(field, cla.Array):
        raise TypeError(f"{name}: expected a pyopencl.array.Array, got {type(field).__name__}")
    if field.ndim != 3:
        raise ValueError(f"{name}: expected a 3D array (nz, ny, nx), got shape {tuple(field.shape)}")
    if field.size > 2**31 - 1:
        raise ValueError(f"{name}: expected fewer than 2**31 cells, got {field.size}")
    check_field(name, field, field.shape)
    nz, ny, nx = (int(n) for n in field.shape)
    if min(nz, ny, nx) < 1:
        raise ValueError(f"{name}: expected every extent >= 1, got shape {tuple(field.shape)}")
    return nz, ny, nx


def check_scalar(name, value, *, min_value=None):
    """Return ``value`` as a finite float (``>= min_value`` if given), else raise."""
    if isinstance(value, bool):
        raise TypeError(f"{name}: expected a real number, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name}: expected a real number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{name}: expected a finite number, got {value!r}")
    if min_value is not None and x < min_value:
        raise ValueError(f"{name}: expected >= {min_value}, got {value!r}")
    return x


def check_fraction(name, value):
    """Return ``value`` as a float in [0, 1] (a blend ratio), else raise."""
    x = check_scalar(name, value)
    if not 0.0 <= x <= 1.0:
        raise ValueError(f"{name}: expected 0 <= {name} <= 1, got {value!r}")
    return x


def check_distinct(outputs: dict, inputs: dict):
    """An output may not share memory with an input (kernels read other samples than
    the one they write)."""
    def key(a):
        return (a.base_data.int_ptr, a.offset)

    used = {key(a): name for name, a in inputs.items()}
    for name, a in outputs.items():
        if key(a) in used:
            raise ValueError(f"{name}: must not be the same array as input {used[key(a)]}")
        used[key(a)] = name


def device_flags(queue, shape, flags):
    """Solid-cell flags on the device (uint8 ``shape``, 0 fluid / 1 solid), or ``None``.

    ``flags`` may be ``None`` (all fluid), a NumPy array (copied to the device) or a
    ``pyopencl.array.Array`` (kept by reference).
    """
    if flags is None:
        return None
    if isinstance(flags, cla.Array):
        check_field("flags", flags, shape, np.uint8)
        return flags
    if not isinstance(flags, np.ndarray):
        raise TypeError(f"flags: expected None or a numpy/pyopencl uint8 array, got {type(flags).__name__}")
    if flags.dtype != np.uint8:
        raise TypeError(f"flags: expected dtype uint8, got {flags.dtype}")
    if flags.shape != tuple(shape):
        raise ValueError(f"flags: expected shape {tuple(shape)}, got {flags.shape}")
    if flags.size and flags.max() > 1:
        raise ValueError(f"flags: expected values 0 (fluid) or 1 (solid), got max {int(flags.max())}")
    return cla.to_device(queue, np.ascontiguousarray(flags))
