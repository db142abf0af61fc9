"""Test helpers shared by the test suite and benchmarks."""

from __future__ import annotations

import numpy as np


def assert_close(actual, expected, *, rtol=1e-5, atol=1e-6, name="array", worst=5):
    """Assert ``|actual - expected| <= atol + rtol*|expected|`` elementwise.

    On failure the message lists the ``worst`` offending indices with both values, so a
    kernel bug points at the cells (often a boundary) where it happens.
    """
    actual = np.asarray(actual)
    expected = np.asarray(expected)
    if actual.shape != expected.shape:
        raise AssertionError(f"{name}: shape {actual.shape} != expected {expected.shape}")
    if not np.all(np.isfinite(actual)):
        bad = np.argwhere(~np.isfinite(actual))[:worst]
        raise AssertionError(f"{name}: non-finite values at {bad.tolist()}")
    a = actual.astype(np.float64)
    e = expected.astype(np.float64)
    err = np.abs(a - e)
    tol = atol + rtol * np.abs(e)
    excess = err - tol
    if np.any(excess > 0):
        flat = np.argsort(excess, axis=None)[::-1][:worst]
        lines = []
        for f in flat:
            idx = np.unravel_index(f, a.shape)
            if excess[idx] <= 0:
                break
            lines.append(f"  at {tuple(int(i) for i in idx)}: got {a[idx]:.7g}, expected {e[idx]:.7g} (|err| {err[idx]:.3g})")
        n_bad = int(np.count_nonzero(excess > 0))
        raise AssertionError(
            f"{name}: {n_bad} of {a.size} elements differ beyond atol={atol}, rtol={rtol}; "
            f"max |err| {err.max():.3g}; worst:\n" + "\n".join(lines)
        )


def random_field(rng, shape, low=-1.0, high=1.0):
    """float32 field with values uniform in [low, high)."""
    return rng.uniform(low, high, size=shape).astype(np.float32)
