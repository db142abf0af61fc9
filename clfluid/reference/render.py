"""NumPy reference of the volume renderer (kernels/render.cl), in float64.

Written array-wise and independently of the kernels: the light sweep moves the
dominant light axis to the front of the array (and flips it so that slice 0 faces the
light) instead of using strides, and the view march advances all rays together, step
by step, with no empty-space skipping (skipped steps add exactly nothing in the
kernel, so both give the same image). Sampling is trilinear with clamp-to-edge inside
the box ``[0, n]`` per axis, voxel centres at ``i + 0.5``.
"""

from __future__ import annotations

import numpy as np

# array axis of the volume axes x, y, z in a [z, y, x] array
_ARRAY_AXIS = {0: 2, 1: 1, 2: 0}


def _axis_weights(p, n):
    """Clamp-to-edge lattice indices (i0, i1) and the weight of i1 for positions ``p``."""
    c = np.clip(np.asarray(p, dtype=np.float64) - 0.5, 0.0, n - 1)
    i0 = np.floor(c).astype(np.int64)
    i1 = np.minimum(i0 + 1, n - 1)
    return i0, i1, c - i0


def bilinear(img, pr, pc):
    """Sample the 2D array ``img`` at positions (row, column) in voxel units, clamped."""
    nr, nc = img.shape
    r0, r1, tr = _axis_weights(pr, nr)
    c0, c1, tc = _axis_weights(pc, nc)
    top = img[r0, c0] * (1 - tc) + img[r0, c1] * tc
    bot = img[r1, c0] * (1 - tc) + img[r1, c1] * tc
    return top * (1 - tr) + bot * tr


def trilinear(vol, x, y, z):
    """Sample ``vol[z, y, x]`` at positions (x, y, z) in voxel units, clamp-to-edge."""
    nz, ny, nx = vol.shape
    x0, x1, tx = _axis_weights(x, nx)
    y0, y1, ty = _axis_weights(y, ny)
    z0, z1, tz = _axis_weights(z, nz)

    def lerp(a, b, t):
        return a + t * (b - a)

    def plane(zi):
        return lerp(lerp(vol[zi, y0, x0], vol[zi, y0, x1], tx), lerp(vol[zi, y1, x0], vol[zi, y1, x1], tx), ty)

    return lerp(plane(z0), plane(z1), tz)


def light_transmittance(density, light_dir, sigma):
    """Per-voxel transmittance towards a directional light (the sweep of render.cl:
    optical depths slice by slice from the light, bilinear in the previous slice, falling
    to 0 at the face the light enters through).

    Parameters
    ----------
    density : ndarray (nz, ny, nx)
    light_dir : 3 floats, direction towards the light (x, y, z), any length > 0
    sigma : float
        Extinction per unit density per voxel length (sigma_t * h).

    Returns
    -------
    ndarray (nz, ny, nx) float64 in (0, 1]
    """
    d = np.asarray(density, dtype=np.float64)
    l = np.asarray(light_dir, dtype=np.float64)
    l = l / np.linalg.norm(l)
    a = int(np.argmax(np.abs(l)))              # ties: the first of x, y, z, as the wrapper
    ax = _ARRAY_AXIS[a]
    lateral = [i for i in (2, 1, 0) if i != a]  # volume axes of the remaining array axes, in array order
    lateral.sort(key=lambda i: _ARRAY_AXIS[i])
    vol = np.moveaxis(d, ax, 0)                # (na, n1, n2), the other axes in array order
    if l[a] > 0:
        vol = vol[::-1]                        # slice 0 faces the light
    na, n1, n2 = vol.shape
    step = l / abs(l[a])                       # one slice towards the light
    d1, d2 = step[lateral[0]], step[lateral[1]]
    k = sigma * float(np.linalg.norm(step))
    p1 = (np.arange(n1) + 0.5)[:, None] * np.ones((1, n2))
    p2 = (np.arange(n2) + 0.5)[None, :] * np.ones((n1, 1))

    def frac(p, dp, n):
        if dp > 0:
            return (n - p) / dp
        if dp < 0:
            return p / -dp
        return np.full(p.shape, np.inf)

    def face_weight(q, dq, n):
        # within half a voxel of the face the light enters through, tau falls to 0 at the face
        if dq < 0:
            return np.minimum(2.0 * q, 1.0)
        if dq > 0:
            return np.minimum(2.0 * (n - q), 1.0)
        return np.ones(q.shape)

    f_lat = np.minimum(frac(p1, d1, n1), frac(p2, d2, n2))
    q1, q2 = p1 + d1, p2 + d2
    w = face_weight(q1, d1, n1) * face_weight(q2, d2, n2)
    tau = np.empty_like(vol)
    for s in range(na):
        ds = vol[s]
        if s == 0:
            tau[0] = k * np.minimum(f_lat, 0.5) * ds
            continue
        dn = bilinear(vol[s - 1], q1, q2)
        tn = bilinear(tau[s - 1], q1, q2) * w
        tau[s] = np.where(f_lat >= 1.0, tn + k * 0.5 * (ds + dn), k * np.minimum(f_lat, 1.0) * ds)
    out = np.exp(-tau)
    if l[a] > 0:
        out = out[::-1]
    return np.ascontiguousarray(np.moveaxis(out, 0, ax))


def box_interval(o, d, lo, hi):
    """Entry and exit parameters (t >= 0) of rays (o, d: (..., 3)) through the box
    ``lo .. hi`` (3 numbers each, x y z), and the axis of the face each enters through
    (-1: the ray starts inside); a ray misses where entry > exit."""
    t0 = np.zeros(o.shape[:-1])
    t1 = np.full(o.shape[:-1], np.inf)
    face = np.full(o.shape[:-1], -1)
    for axis in range(3):
        oa, da = o[..., axis], d[..., axis]
        with np.errstate(divide="ignore", invalid="ignore"):
            ta, tb = (lo[axis] - oa) / da, (hi[axis] - oa) / da
        par = da == 0
        near = np.where(par, -np.inf, np.minimum(ta, tb))
        far = np.where(par, np.where((oa < lo[axis]) | (oa > hi[axis]), -np.inf, np.inf), np.maximum(ta, tb))
        face = np.where(near > t0, axis, face)
        t0, t1 = np.maximum(t0, near), np.minimum(t1, far)
    return t0, t1, face


def _box_interval(o, d, shape):
    """Entry/exit parameters of rays (o, d: (..., 3)) through [0, nx] x [0, ny] x [0, nz]."""
    nz, ny, nx = shape
    t0, t1, _ = box_interval(o, d, (0.0, 0.0, 0.0), (nx, ny, nz))
    return t0, t1


def solid_hits(o, d, solids):
    """Where rays (o, d: (..., 3)) first meet one of the boxes ``solids`` ((n, 6): x0 y0
    z0 x1 y1 z1): the entry parameter (inf where they meet none) and the axis of the
    face they enter through."""
    t_hit = np.full(o.shape[:-1], np.inf)
    face = np.full(o.shape[:-1], -1)
    for box in np.asarray(solids, np.float64).reshape(-1, 6):
        t0, t1, f = box_interval(o, d, box[:3], box[3:])
        nearer = (t0 <= t1) & (t0 < t_hit)
        t_hit, face = np.where(nearer, t0, t_hit), np.where(nearer, f, face)
    return t_hit, face


def box_edges(o, d, shape, width, mid, perspective=False):
    """Whether rays (o, d: (..., 3), unit d) pass within ``width / 2`` (times the
    distance along the ray in perspective) of an edge of ``[0, nx] x [0, ny] x [0, nz]``
    at a ray parameter ``<= mid`` (``front``) or beyond it (``back``): per edge the point
    of the segment nearest the ray's line, and the ray's point nearest that."""
    nz, ny, nx = shape
    n = np.array([nx, ny, nz], np.float64)
    front = np.zeros(o.shape[:-1], bool)
    back = np.zeros(o.shape[:-1], bool)
    for a in range(3):
        b, c = [k for k in range(3) if k != a]
        for qb in (0.0, n[b]):
            for qc in (0.0, n[c]):
                q0 = np.zeros(3)
                q0[b], q0[c] = qb, qc
                w0 = o - q0
                dw = np.sum(d * w0, axis=-1)
                den = 1.0 - d[..., a] ** 2
                with np.errstate(divide="ignore", invalid="ignore"):
                    u = np.where(den > 1e-6, (w0[..., a] - d[..., a] * dw) / den, 0.0)
                q = np.broadcast_to(q0, o.shape).copy()
                q[..., a] = np.clip(u, 0.0, n[a])
                s = np.sum(d * (q - o), axis=-1)
                dist = np.linalg.norm(o + s[..., None] * d - q, axis=-1)
                reach = 0.5 * width * (s if perspective else 1.0)
                near = (s > 0) & (dist < reach)
                front |= near & (s <= mid)
                back |= near & (s > mid)
    return front, back


def render(density, light_t, rays, *, step, sigma, albedo, anisotropy, light_dir,
           min_transmittance, light_rgb, ambient_rgb, background, solids=None, solid_rgb=(0.0, 0.0, 0.0),
           edge=0.0, edge_rgb=(0.0, 0.0, 0.0), perspective=False):
    """Ray-march every pixel (the view pass of render.cl).

    Parameters
    ----------
    density, light_t : ndarray (nz, ny, nx)
        Density and transmittance towards the light (all ones without shadows).
    rays : (origins, directions), each (H, W, 3), voxel units, unit directions
    step : float, voxels
    sigma : float
        Extinction per unit density per voxel length.
    albedo, anisotropy : float
    light_dir : 3 floats, unit vector towards the light
    min_transmittance : float
    light_rgb, ambient_rgb : 3 floats (colour times intensity)
    background : 4 floats, linear RGBA
    solids : (n, 6) floats, optional
        Opaque boxes (x0, y0, z0, x1, y1, z1), voxels: rays stop at the nearest, whose
        face shows ``solid_rgb * (light_rgb * max(0, n.l) * T_light + ambient_rgb)``.
    edge : float
        Width of the volume's edges, voxels (times the distance along the ray when
        ``perspective``); 0: none. ``edge_rgb``: their colour.

    Returns
    -------
    ndarray (H, W, 4) float32, premultiplied linear RGBA
    """
    dens = np.asarray(density, dtype=np.float64)
    lt = np.asarray(light_t, dtype=np.float64)
    o = np.asarray(rays[0], dtype=np.float64)
    d = np.asarray(rays[1], dtype=np.float64)
    h, w = o.shape[:2]
    t0, t_exit = _box_interval(o, d, dens.shape)
    t_solid, face = solid_hits(o, d, np.zeros((0, 6)) if solids is None else solids)
    solid = t_solid < t_exit
    t1 = np.where(solid, t_solid, t_exit)
    hit = t0 < t1
    nsteps = np.where(hit, np.ceil(np.where(hit, t1 - t0, 0.0) / step), 0).astype(np.int64)
    T = np.ones((h, w))
    s_light = np.zeros((h, w))
    s_amb = np.zeros((h, w))
    active = hit.copy()
    for k in range(int(nsteps.max(initial=0))):
        act = active & (k < nsteps)
        if not act.any():
            break
        ta = t0[act] + k * step
        tb = np.minimum(ta + step, t1[act])
        tm = 0.5 * (ta + tb)
        p = o[act] + tm[:, None] * d[act]
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        dv = np.maximum(trilinear(dens, x, y, z), 0.0)
        lv = trilinear(lt, x, y, z)
        dT = np.exp(-sigma * dv * (tb - ta))
        Ta = T[act]
        wgt = Ta * (1.0 - dT)
        s_light[act] += wgt * lv
        s_amb[act] += wgt
        T[act] = Ta * dT
        active[act] = T[act] >= min_transmittance
    g = float(anisotropy)
    mu = d @ np.asarray(light_dir, dtype=np.float64)
    den = 1.0 + g * g - 2.0 * g * mu
    phase = (1.0 - g * g) / den ** 1.5
    behind = np.broadcast_to(np.asarray(background, np.float64), (h, w, 4)).copy()
    if solid.any():
        p = o[solid] + t_solid[solid][:, None] * d[solid]
        f = face[solid]
        dn = np.take_along_axis(d[solid], np.maximum(f, 0)[:, None], axis=1)[:, 0]
        ln = np.asarray(light_dir, np.float64)[np.maximum(f, 0)]
        diffuse = np.where(f < 0, 0.0, np.maximum(np.where(dn < 0, ln, -ln), 0.0))
        lit = diffuse * trilinear(lt, p[:, 0], p[:, 1], p[:, 2])
        behind[solid, :3] = np.asarray(solid_rgb) * (lit[:, None] * np.asarray(light_rgb) + np.asarray(ambient_rgb))
        behind[solid, 3] = 1.0
    front = np.zeros((h, w), bool)
    if edge > 0:
        mid = np.where(t0 < t_exit, 0.5 * (t0 + t_exit), np.inf)
        front, back = box_edges(o, d, dens.shape, edge, mid, perspective)
        behind[back & ~solid] = (*edge_rgb, 1.0)
    out = np.empty((h, w, 4))
    for c in range(3):
        out[..., c] = albedo * (phase * s_light * light_rgb[c] + s_amb * ambient_rgb[c]) + T * behind[..., c]
    out[..., 3] = (1.0 - T) + T * behind[..., 3]
    out[front] = (*edge_rgb, 1.0)
    return out.astype(np.float32)
