"""NumPy reference of the tube deformation: a backward map built on two centre curves.

Plain float64 NumPy, written for clarity; the OpenCL kernels are tested against it.
The same functions serve the view plane (points and curves in 2D, ``(x, y)``) and the
volume (3D, ``(x, y, z)``); positions are in cell units (cell ``i``'s centre at
``i + 0.5``).

The map. Two curves are given as samples at the *same* arc-length stations from the
source, ``r[k]`` on the target curve (the in-between's) and ``p[k]`` on the source
curve (an input's), ``k = 0 .. m-1``. For an output point ``x``:

1. **Foot point.** The nearest point of the polyline ``r``: segment ``k``
   (``r[k] -> r[k+1]``) with parameter ``u`` in ``[0, 1]``. Its fractional station is
   ``sigma = k + u`` and the foot ``F_r = r[k] + u (r[k+1] - r[k])``; the same station
   on the source curve is ``F_p = p[k] + u (p[k+1] - p[k])``. Ties go to the lowest
   ``k``. (With ``rays=True`` the first and last segments continue as rays beyond the
   ends, ``u < 0`` on the first and ``u > 1`` on the last.)
2. **Frame.** The unit tangents ``T_r``, ``T_p`` at ``sigma``: the normalised linear
   blend of the vertex tangents (central differences, one-sided at the ends) of the
   two stations around it, held beyond the ends. ``Q`` is the minimal rotation taking
   ``T_r`` to ``T_p`` (in 2D the rotation by the angle between them).
3. **Width.** The offset ``o = x - F_r`` splits into its tangential part
   ``o_t = (o . T_r) T_r`` and its normal part ``o_n``; the normal part is scaled by
   ``scale(sigma)`` (the source's width over the target's, linear between stations),
   so a wider target plume reads a narrower source stretched to its width.
4. **Far field.** ``lam(|o|)`` is 1 within ``inner(sigma)`` of the curve and falls to
   0 at ``outer(sigma)`` (a smoothstep); the source position is
   ``lam (F_p + Q (o_t + scale o_n)) + (1 - lam) far(x)``: near the curve, the point
   keeps its station, its side and its (scaled) distance; far from it, a smooth map
   takes over. The foot point jumps where two parts of the curve are equally near (the
   medial axis, on the inner side of a bend), so the far field must not depend on it:
   the interpolation passes the rigid MLS map of the stations (smooth everywhere, and
   close to the tube rule near the curve); ``far=None`` is the foot points'
   translation ``x + F_p - F_r``.

Within the tube where the nearest foot is unique (closer to the curve than its radius
of curvature), each piece is smooth and one-to-one, so the map has no folds there by
construction; :func:`jacobian_det` measures it everywhere.
"""

from __future__ import annotations

import numpy as np

from clfluid.reference.mls import mls
from clfluid.reference.warp import warp


def vertex_tangents(curve):
    """Unit tangents ``(m, D)`` at the stations of ``curve`` ``(m, D)``: central
    differences inside, one-sided at the two ends; a zero difference keeps the
    neighbouring tangent (the first non-zero one is used at the start)."""
    c = np.asarray(curve, np.float64)
    d = np.empty_like(c)
    d[1:-1] = c[2:] - c[:-2]
    d[0] = c[1] - c[0]
    d[-1] = c[-1] - c[-2]
    n = np.linalg.norm(d, axis=1)
    good = n > 0
    if not np.any(good):
        raise ValueError("curve: every station coincides; expected a curve of non-zero length")
    t = np.zeros_like(d)
    t[good] = d[good] / n[good, None]
    last = t[np.argmax(good)]
    for k in range(len(t)):
        if good[k]:
            last = t[k]
        else:
            t[k] = last
    return t


def rotate_minimal(a, b, o):
    """Apply to ``o`` the minimal rotation taking unit vector ``a`` to unit vector
    ``b`` (rows of equal length; 2D or 3D). Rodrigues' formula with axis ``v = a x b``:
    ``R o = c o + v x o + (v . o) v / (1 + c)``, ``c = a . b``; for opposite vectors in
    3D a rotation by pi about an axis perpendicular to ``a``."""
    a, b, o = (np.asarray(v, np.float64) for v in (a, b, o))
    c = np.sum(a * b, axis=-1, keepdims=True)
    if a.shape[-1] == 2:
        s = a[..., :1] * b[..., 1:] - a[..., 1:] * b[..., :1]     # sin of the angle
        perp = np.concatenate([-o[..., 1:], o[..., :1]], axis=-1)
        return c * o + s * perp
    v = np.cross(a, b)
    opposite = (1.0 + c[..., 0]) < 1e-9
    out = c * o + np.cross(v, o) + v * np.sum(v * o, axis=-1, keepdims=True) / np.where(opposite[..., None], 1.0, 1.0 + c)
    if np.any(opposite):
        aa = a[opposite]
        helper = np.where(np.abs(aa[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
        axis = np.cross(aa, helper)
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        oo = o[opposite]
        out[opposite] = 2.0 * axis * np.sum(axis * oo, axis=1, keepdims=True) - oo
    return out


def foot_points(x, r, rays=False):
    """For points ``x`` ``(N, D)``, the nearest point of polyline ``r`` ``(m, D)`` (its
    end segments continued as rays when ``rays``). Returns ``(k, u, dist2)``: segment
    index (int), parameter on it (in [0, 1]; with rays ``u < 0`` is possible for
    ``k = 0`` and ``u > 1`` for ``k = m - 2``) and the squared distance."""
    x = np.asarray(x, np.float64)
    r = np.asarray(r, np.float64)
    m = r.shape[0]
    if m < 2:
        raise ValueError(f"r: expected at least 2 stations, got {m}")
    best = np.full(x.shape[0], np.inf)
    best_k = np.zeros(x.shape[0], np.int64)
    best_u = np.zeros(x.shape[0])
    for k in range(m - 1):
        e = r[k + 1] - r[k]
        ee = float(e @ e)
        u = ((x - r[k]) @ e) / ee if ee > 0 else np.zeros(x.shape[0])
        lo = -np.inf if (rays and k == 0) else 0.0
        hi = np.inf if (rays and k == m - 2) else 1.0
        u = np.clip(u, lo, hi)
        d2 = np.sum((x - (r[k] + u[:, None] * e)) ** 2, axis=1)
        better = d2 < best
        best = np.where(better, d2, best)
        best_k = np.where(better, k, best_k)
        best_u = np.where(better, u, best_u)
    return best_k, best_u, best


def _at_station(values, k, u):
    """Linear interpolation of per-station ``values`` (m,) or (m, D) at ``k + u``,
    ``u`` clamped to [0, 1] (held beyond the ends)."""
    v = np.asarray(values, np.float64)
    w = np.clip(u, 0.0, 1.0)
    if v.ndim == 1:
        return (1.0 - w) * v[k] + w * v[k + 1]
    return (1.0 - w)[:, None] * v[k] + w[:, None] * v[k + 1]


def smoothstep_falloff(dist, inner, outer):
    """1 for ``dist <= inner``, 0 for ``dist >= outer``, the cubic smoothstep between."""
    span = np.maximum(np.asarray(outer, np.float64) - inner, 1e-12)
    s = np.clip((np.asarray(dist, np.float64) - inner) / span, 0.0, 1.0)
    return 1.0 - s * s * (3.0 - 2.0 * s)


def tube_map(x, r, p, *, scale=None, inner=None, outer=None, far=None, rays=False):
    """Source positions ``(N, D)`` of output points ``x`` ``(N, D)`` (module docstring).

    Parameters
    ----------
    x : (N, D) output positions, cells
    r, p : (m, D) the target and source curves at the same arc-length stations
    scale : (m,) width of the source over the target per station (None: 1)
    inner, outer : (m,) far-field fall-off distances in cells (None: infinite, i.e.
        the tube rule everywhere)
    far : (N, D) the far field's source positions of ``x`` (None: ``x + F_p - F_r``)
    rays : continue the end segments of ``r`` as rays (step 1)
    """
    x = np.asarray(x, np.float64)
    r = np.asarray(r, np.float64)
    p = np.asarray(p, np.float64)
    if r.shape != p.shape or r.ndim != 2 or r.shape[1] != x.shape[1]:
        raise ValueError(f"r, p: expected two (m, {x.shape[1]}) curves, got {r.shape} and {p.shape}")
    m = r.shape[0]
    k, u, d2 = foot_points(x, r, rays)
    fr = r[k] + u[:, None] * (r[k + 1] - r[k])
    fp = p[k] + u[:, None] * (p[k + 1] - p[k])
    tr, tp = vertex_tangents(r), vertex_tangents(p)
    a = _at_station(tr, k, u)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = _at_station(tp, k, u)
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    o = x - fr
    ot = np.sum(o * a, axis=1, keepdims=True) * a
    on = o - ot
    sc = np.ones(x.shape[0]) if scale is None else _at_station(np.broadcast_to(scale, (m,)), k, u)
    near = rotate_minimal(a, b, ot + sc[:, None] * on)
    if inner is None or outer is None:
        lam = np.ones(x.shape[0])
    else:
        lam = smoothstep_falloff(np.sqrt(d2), _at_station(np.broadcast_to(inner, (m,)), k, u),
                                 _at_station(np.broadcast_to(outer, (m,)), k, u))
    far = x + (fp - fr) if far is None else np.asarray(far, np.float64)
    return lam[:, None] * (fp + near) + (1.0 - lam)[:, None] * far


def cell_centres(shape):
    """Positions of every cell centre of a grid ``(ny, nx)`` or ``(nz, ny, nx)`` as
    ``(N, D)`` rows of ``(x, y[, z])``, in array order."""
    axes = [np.arange(n) + 0.5 for n in shape]
    grids = np.meshgrid(*axes, indexing="ij")          # [z], y, x order
    return np.stack([g.ravel() for g in reversed(grids)], axis=1)


def tube_map_grid(shape, r, p, *, far=None, **kw):
    """:func:`tube_map` at every cell centre of a grid: ``shape`` = ``(ny, nx)`` gives a
    view-plane map ``(ny, nx, 2)`` of ``(x, y)``; ``(nz, ny, nx)`` a volume map
    ``(nz, ny, nx, 3)`` of ``(x, y, z)``. ``far``, if given, is a map of that shape."""
    pts = cell_centres(shape)
    if far is not None:
        far = np.asarray(far, np.float64).reshape(pts.shape)
    return tube_map(pts, r, p, far=far, **kw).reshape(tuple(shape) + (len(shape),))


def jacobian_det(source_map):
    """Determinant of the Jacobian of a backward map sampled at cell centres: ``(ny, nx,
    2)`` or ``(nz, ny, nx, 3)``, central differences inside and one-sided at the edges
    (``numpy.gradient``), per cell. The map is the identity where it is 1; a fold is a
    cell where it is <= 0."""
    m = np.asarray(source_map, np.float64)
    dim = m.shape[-1]
    # derivative of component c along axis a: gradient axis (dim - 1 - a) (x is last)
    jac = np.empty(m.shape[:-1] + (dim, dim))
    for c in range(dim):
        grads = np.gradient(m[..., c], axis=tuple(range(dim)))
        grads = grads if isinstance(grads, (list, tuple)) else [grads]
        for a in range(dim):
            jac[..., c, a] = grads[dim - 1 - a]
    return np.linalg.det(jac)


def view_plane_frame(d1, d2, stations, handles, t, *, conserve_mass=True, unfold_chunk=8, unfold_max=64,
                     min_det=0.05):
    """The whole view-plane tube frame in NumPy, as ``clfluid.deform.tube.TubeDeform``
    computes it: the far field (rigid MLS of ``handles`` ``[H; G1; G2]``), both tube maps
    from the packed ``stations`` (m, 16), unfolded in chunks of ``unfold_chunk`` steps
    while a map of non-zero weight folds (at most ``unfold_max``), the |det J| weights
    and the blend of the two warped fields (nz, ny, nx). Returns ``(out, fold)``,
    ``fold`` (ny, nx) bool: the columns still folded."""
    nz, ny, nx = np.shape(d1)
    st = np.asarray(stations, np.float64)
    h = np.asarray(handles, np.float64)
    hr, h1, h2 = np.split(h, 3)
    pts = cell_centres((ny, nx))
    weights = (1.0 - t, t)
    maps = []
    for off, sc, g in ((2, 12, h1), (4, 13, h2)):
        far = mls(pts, hr, g, "rigid")
        maps.append(tube_map(pts, st[:, 0:2], st[:, off:off + 2], scale=st[:, sc], inner=st[:, 14],
                             outer=st[:, 15], far=far).reshape(ny, nx, 2))

    def folded():
        return np.logical_or(*[(jacobian_det(m) <= 0) & (w > 0) for m, w in zip(maps, weights)])

    steps = 0
    while folded().any() and steps < unfold_max:
        for _ in range(unfold_chunk):
            maps = [unfold_step(m, min_det) for m in maps]
        steps += unfold_chunk
    out = np.zeros((nz, ny, nx))
    for d, m, w in zip((d1, d2), maps, weights):
        det = jacobian_det(m)
        weight = w * np.abs(det) if conserve_mass else np.full((ny, nx), w)
        out += weight[None] * warp(np.asarray(d, np.float64), m)
    return out, folded()


def unfold_step(source_map, min_det):
    """One step of :func:`unfold` (``kernels/tube.cl: unfold_step``): cells within one
    cell of a determinant <= ``min_det`` take the mean displacement of their 4
    neighbours (edges repeat themselves); the others keep theirs. ``(ny, nx, 2)``."""
    m = np.asarray(source_map, np.float64)
    ny, nx = m.shape[:2]
    bad = jacobian_det(m) <= min_det
    pad = np.pad(bad, 1)
    near = np.zeros_like(bad)
    for dj in (0, 1, 2):
        for di in (0, 1, 2):
            near |= pad[dj:dj + ny, di:di + nx]
    x = cell_centres((ny, nx)).reshape(ny, nx, 2)
    u = np.pad(m - x, ((1, 1), (1, 1), (0, 0)), mode="edge")
    avg = 0.25 * (u[1:-1, :-2] + u[1:-1, 2:] + u[:-2, 1:-1] + u[2:, 1:-1])
    out = m.copy()
    out[near] = (x + avg)[near]
    return out


def unfold(source_map, min_det=0.05, iterations=48):
    """Smooth a backward map's displacement around its folds until every determinant
    is above ``min_det`` (or ``iterations`` steps); returns ``(map, steps taken)``."""
    m = np.asarray(source_map, np.float64)
    for k in range(iterations):
        if not np.any(jacobian_det(m) <= min_det):
            return m, k
        m = unfold_step(m, min_det)
    return m, iterations
