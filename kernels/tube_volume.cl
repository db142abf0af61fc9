/* The tube deformation of a volume (clfluid/reference/tube.py, METHOD.md; issue #13
 * part 5): two backward maps built on 3D centre curves, trilinear warps of both inputs
 * weighted by the maps' Jacobian determinants, their blend, and the fold count.
 *
 *   out = (1 - t) |J1| D1(phi1) + t |J2| D2(phi2)
 *
 * phi1 (phi2) maps every output cell centre x to its source position in D1 (D2): the
 * nearest foot point of x on the target curve r (a polyline; with `rays` its end
 * segments continue as rays) gives a station sigma = k + u and an offset o = x - F_r; the source position
 * is F_p + lam Q (o_t + scale o_n) + (1 - lam) o at the same station of the source curve
 * p (q for phi2), Q the minimal rotation from r's tangent to p's, lam the far-field
 * fall-off (1 near the curve, 0 beyond `outer`). The two maps share r, so ONE foot
 * search per cell serves both.
 *
 * The maps are evaluated at the nodes of a lattice of step LATTICE cells (cells 0, L,
 * 2L, ... and the last cell of each axis; LATTICE = 1: every cell, exact) and
 * interpolated trilinearly to the cells between (upsample_x/y/z). Maps are stored as
 * structure of arrays (3, nz, ny, nx): x, y, z planes, so neighbouring work-items
 * load neighbouring floats.
 *
 * Kernels, in launch order:
 *   tube_tiles      one work-item per tile of TX x TY x TZ lattice nodes: the segments
 *                   of r that can hold the nearest foot of some node of the tile (exact
 *                   pruning, below);
 *   tube_foot       one work-item per node, work-group = tile: the foot search over the
 *                   tile's candidates -> segment, parameter, squared distance;
 *   tube_eval       one work-item per node: both maps from the foot;
 *   upsample_x/y/z  (LATTICE > 1) the node maps to the cells, one axis per pass;
 *   tube_warp_blend one work-item per cell: det J of each map (central differences,
 *                   one-sided at the grid's faces, as numpy.gradient), the two trilinear
 *                   samples, the weighted blend, and a per-cell fold flag;
 *   row_max, fold_rows  per (y, z) row: the maximum of the output, then the number of
 *                   smoke-carrying cells and of folded ones among them.
 *
 * Exact pruning of the foot search (the cost: ~200 segments x 500 000 cells at the
 * paper's grid). For a tile (the axis-aligned box B of its nodes' positions, centre
 * c, half diagonal R) and a segment s:
 *   upper bound  U = min_s d(c, s) + R: every node of B is within R of c, so within U
 *                of its nearest segment. (The tighter min_s max_{corners} d(v, s) --
 *                the distance to a segment is convex, so its maximum over B is at a
 *                corner -- measured 8x the work in tube_tiles for 77 against 81
 *                surviving segments per node at lattice 2, so it is not used.)
 *   lower bound  L_s = max(d(c, s) - R, gap(B, AABB(s))), AABB(s) the bounding box of
 *                segment s (not used for the two end rays, which are unbounded, when
 *                rays are on).
 * A segment with L_s > U cannot be the nearest for any node of B (it is farther than U
 * from every node, and some segment is within U), so dropping it changes nothing, ties
 * included: the candidate list keeps the ascending segment order and the search keeps
 * the first minimum, as clfluid.reference.tube.foot_points does ("ties go to the
 * lowest k"). The comparison gets a margin (U (1 + 1e-5) + 1e-3 cells) so float
 * rounding of the bounds cannot drop a segment that is needed.
 *
 * Vectorisation on PoCL: the candidate loop's trip count is the tile's count, the same
 * for every work-item of the work-group (the group IS the tile), but it is loaded from
 * memory, which PoCL's uniformity analysis cannot prove uniform: without help it keeps
 * the loop inside each work-item (an argmin reduction, scalar). A barrier in the loop
 * body makes it a barrier loop, whose body PoCL runs as one work-item loop per
 * iteration, vectorised across x (measured 74 against 114 ms for all 149 segments at
 * 62 500 nodes, a loaded machine). The nodes of a padded group beyond the lattice
 * compute with clamped coordinates and skip only their stores, after the loop.
 *
 * SLP. PoCL compiles a kernel with clang's optimisations, the SLP vectoriser included,
 * before it builds the work-item loops; SLP packs the isomorphic x, y, z arithmetic of
 * one work-item into <2 x float> / <4 x float> operations, and the loop vectoriser
 * then refuses the work-item loop ("instruction return type cannot be vectorized",
 * POCL_VECTORIZER_REMARKS=1): the trilinear sample ran 5x slower for it. CHAIN(a, dep)
 * = a + 0 * dep makes the y part depend on the x part (and z on y), so they cannot be
 * packed; the value is unchanged (0 * finite = +-0). PoCL accepts no -fno-slp-vectorize.
 *
 * Outside the grid reads zero, per corner, exactly as kernels/warp.cl (its axis_setup is
 * restated here for the third axis): of the 2 x 2 x 2 samples around the lattice
 * coordinate c = position - 0.5, those outside [0, n-1] read 0 and the others keep
 * their trilinear weights; a NaN position reads 0. A map holding the cell centres gives
 * c = i exactly and the stored value bit for bit (weights 0).
 *
 * FP contraction is off (as in warp.cl) so that the identity map and the blend are
 * computed the same way everywhere.
 */
#pragma OPENCL FP_CONTRACT OFF

#ifndef LATTICE
#define LATTICE 1  /* cells between map nodes (a compile-time constant: the division
                    * f / LATTICE of the upsampling then vectorises) */
#endif
#ifndef TX
#define TX 8
#endif
#ifndef TY
#define TY 4
#endif
#ifndef TZ
#define TZ 4
#endif

#ifndef UNROLL
#define UNROLL 4   /* candidates per barrier step of the foot search: fewer work-item
                    * loop entries per candidate; on the loaded 2-core machine 1, 2, 4,
                    * 8, 16 measured within noise of each other (interleaved A/B, maps
                    * 77-85 ms best of 7 at lattice 2), 4 is kept as the middle */
#endif
/* room per tile in the candidate list: m - 1 segments, padded to a multiple of UNROLL */
#define CAND_STRIDE(m) ((m) - 1 + UNROLL - 1)
#define BIG 1e30f
/* a + 0 * dep: the value a, made to depend on dep (see "SLP" above). dep is finite
 * wherever it is used (a coordinate or a difference of two), so 0 * dep is +-0 and
 * a + (+-0) = a exactly (a = -0 aside, which no position here is). */
#define CHAIN(a, dep) ((a) + 0.0f * (dep))
#define SEG 8      /* floats per segment: a (3), e = b - a (3), 1 / |e|^2 (0 if |e| = 0), pad */
#define STA 24     /* floats per station: r p q (3 each), tangents of r p q (3 each),
                    * scale_p, scale_q, inner, outer, pad (2) */

/* Squared distance from point (px, py, pz) to segment k of a polyline with m stations,
 * u clamped to [0, 1]; with rays != 0 the first segment continues as a ray before its
 * start (u < 0 allowed) and the last after its end (u > 1). *uu gets the parameter u
 * of the foot. */
INLINE float seg_d2(const float px, const float py, const float pz,
                    const __global float *restrict seg, const int k, const int m,
                    const int rays, float *uu)
{
    const __global float *s = seg + SEG * k;
    const float ex = s[3], ey = s[4], ez = s[5];
    /* CHAIN: see "SLP" in the header comment */
    const float dx = px - s[0];
    const float dy = CHAIN(py, dx) - s[1];
    const float dz = CHAIN(pz, dy) - s[2];
    float u = (dx * ex + dy * ey + dz * ez) * s[6];
    const float lo = rays && k == 0 ? -BIG : 0.0f;
    const float hi = rays && k == m - 2 ? BIG : 1.0f;
    u = u < lo ? lo : (u > hi ? hi : u);
    const float rx = dx - u * ex;
    const float ry = CHAIN(dy, rx) - u * ey;
    const float rz = CHAIN(dz, ry) - u * ez;
    *uu = u;
    return rx * rx + ry * ry + rz * rz;
}

/* Cell index of lattice node a on an axis of n cells, lattice step L: the nodes are
 * cells 0, L, 2L, ... and the last cell n - 1 (the last step may be shorter). */
INLINE int node_cell(const int a, const int L, const int n)
{
    return MINF(a * L, n - 1);
}

/* The box of the node positions of tile ti along one axis (nn nodes): [lo, hi] in
 * cell units. */
INLINE void tile_axis(const int ti, const int tsize, const int nn, const int L,
                      const int n, float *lo, float *hi)
{
    const int a = ti * tsize;
    const int b = MINF(a + tsize, nn) - 1;
    *lo = (float)node_cell(a, L, n) + 0.5f;
    *hi = (float)node_cell(b, L, n) + 0.5f;
}

/* Gap between the intervals [alo, ahi] and [blo, bhi] (0 if they overlap). */
INLINE float gap(const float alo, const float ahi, const float blo, const float bhi)
{
    const float g = MAXF(blo - ahi, alo - bhi);
    return g > 0.0f ? g : 0.0f;
}

/* cand[t * CAND_STRIDE(m) + c], c < ncand[t]: the segments (ascending) that can hold the
 * nearest foot of a cell of tile t; tiles are numbered x fastest. */
__kernel void tube_tiles(__global const float *restrict seg, const int m, const int nx,
                         const int ny, const int nz, const int nnx,
                         const int nny, const int nnz, const int ntx, const int nty,
                         const int ntz, const int rays, __global int *restrict cand,
                         __global int *restrict ncand)
{
    const int t = get_global_id(0);
    if (t >= ntx * nty * ntz)
        return;
    const int ti = t % ntx, tj = (t / ntx) % nty, tk = t / (ntx * nty);
    float xlo, xhi, ylo, yhi, zlo, zhi;
    tile_axis(ti, TX, nnx, LATTICE, nx, &xlo, &xhi);
    tile_axis(tj, TY, nny, LATTICE, ny, &ylo, &yhi);
    tile_axis(tk, TZ, nnz, LATTICE, nz, &zlo, &zhi);
    const float cx = 0.5f * (xlo + xhi), cy = 0.5f * (ylo + yhi), cz = 0.5f * (zlo + zhi);
    const float hx = 0.5f * (xhi - xlo), hy = 0.5f * (yhi - ylo), hz = 0.5f * (zhi - zlo);
    const float rad = sqrt(hx * hx + hy * hy + hz * hz);
    float u;
    float u2 = BIG;
    for (int s = 0; s < m - 1; ++s)
        u2 = MINF(u2, seg_d2(cx, cy, cz, seg, s, m, rays, &u));
    const float bound = (sqrt(u2) + rad) * (1.0f + 1e-5f) + 1e-3f;
    __global int *list = cand + t * CAND_STRIDE(m);
    int n = 0;
    for (int s = 0; s < m - 1; ++s) {
        float low = sqrt(seg_d2(cx, cy, cz, seg, s, m, rays, &u)) - rad;
        if (!rays || (s > 0 && s < m - 2)) {
            const __global float *g = seg + SEG * s;
            const float ax = g[0], ay = g[1], az = g[2];
            const float bx = ax + g[3], by = ay + g[4], bz = az + g[5];
            const float gx = gap(xlo, xhi, MINF(ax, bx), MAXF(ax, bx));
            const float gy = gap(ylo, yhi, MINF(ay, by), MAXF(ay, by));
            const float gz = gap(zlo, zhi, MINF(az, bz), MAXF(az, bz));
            low = MAXF(low, sqrt(gx * gx + gy * gy + gz * gz));
        }
        if (low <= bound)
            list[n++] = s;
    }
    /* pad to a multiple of UNROLL with the last candidate (n >= 1: the segment nearest
     * the centre always passes); a repeated segment never wins a strict < again */
    const int last = list[n - 1];
    while (n % UNROLL)
        list[n++] = last;
    ncand[t] = n;
}

/* Unit vector of the blend (1 - w) a + w b of two station vectors at st0, st1. */
INLINE void blend_unit(const __global float *st0, const __global float *st1, const float w,
                       float *x, float *y, float *z)
{
    const float vx = (1.0f - w) * st0[0] + w * st1[0];
    const float vy = (1.0f - w) * st0[1] + w * st1[1];
    const float vz = (1.0f - w) * st0[2] + w * st1[2];
    const float inv = 1.0f / sqrt(vx * vx + vy * vy + vz * vz);
    *x = vx * inv;
    *y = vy * inv;
    *z = vz * inv;
}

/* Source position of one map at station (k, u) = (st0, st1, u), the foot F_r, offset o
 * split along r's unit tangent a into o_t, o_n, fall-off lam. `off` picks the source
 * curve's columns in the station record (3: p, 6: q), its tangent at off + 9 and its
 * width scale at 18 + off / 3 - 1. The minimal rotation a -> b is Rodrigues' formula
 *   R v = c v + (a x b) x v + (a x b) ((a x b) . v) / (1 + c),  c = a . b,
 * and for opposite tangents (1 + c < 1e-6 in float) the rotation by pi about an axis
 * normal to a, as in clfluid.reference.tube.rotate_minimal. */
INLINE void source_position(const __global float *st0, const __global float *st1,
                            const int off, const float u, const float w,
                            const float ax, const float ay, const float az,
                            const float otx, const float oty, const float otz,
                            const float onx, const float ony, const float onz,
                            const float ox, const float oy, const float oz,
                            const float lam, float *sx, float *sy, float *sz)
{
    const float fx = st0[off] + u * (st1[off] - st0[off]);
    const float fy = st0[off + 1] + u * (st1[off + 1] - st0[off + 1]);
    const float fz = st0[off + 2] + u * (st1[off + 2] - st0[off + 2]);
    float bx, by, bz;
    blend_unit(st0 + off + 9, st1 + off + 9, w, &bx, &by, &bz);
    const int si = 18 + off / 3 - 1;
    const float sc = (1.0f - w) * st0[si] + w * st1[si];
    const float vx = otx + sc * onx, vy = oty + sc * ony, vz = otz + sc * onz;
    const float c = ax * bx + ay * by + az * bz;
    float nx, ny, nz;
    if (1.0f + c >= 1e-6f) {
        const float kx = ay * bz - az * by, ky = az * bx - ax * bz, kz = ax * by - ay * bx;
        const float kv = (kx * vx + ky * vy + kz * vz) / (1.0f + c);
        nx = c * vx + (ky * vz - kz * vy) + kx * kv;
        ny = c * vy + (kz * vx - kx * vz) + ky * kv;
        nz = c * vz + (kx * vy - ky * vx) + kz * kv;
    } else {
        /* axis = normalise(a x helper), helper = e_x unless a is nearly along x */
        const int use_x = (ax < 0.0f ? -ax : ax) < 0.9f;
        const float hx = use_x ? 1.0f : 0.0f, hy = use_x ? 0.0f : 1.0f;
        float qx = ay * 0.0f - az * hy, qy = az * hx - ax * 0.0f, qz = ax * hy - ay * hx;
        const float qi = 1.0f / sqrt(qx * qx + qy * qy + qz * qz);
        qx *= qi;
        qy *= qi;
        qz *= qi;
        const float qv = 2.0f * (qx * vx + qy * vy + qz * vz);
        nx = qx * qv - vx;
        ny = qy * qv - vy;
        nz = qz * qv - vz;
    }
    *sx = fx + lam * nx + (1.0f - lam) * ox;
    *sy = fy + lam * ny + (1.0f - lam) * oy;
    *sz = fz + lam * nz + (1.0f - lam) * oz;
}

/* The nearest foot on r of every lattice node: segment fk, parameter fu, squared
 * distance fd2, (nnz, nny, nnx) each. NDRange padded to whole tiles, work-group
 * (TX, TY, TZ) = one tile; each group loops over its tile's candidates (the barrier in
 * the loop makes PoCL run it as a uniform loop: see "Vectorisation" above). */
__kernel void tube_foot(__global const float *restrict seg, __global const int *restrict cand,
                        __global const int *restrict ncand, const int m, const int nx,
                        const int ny, const int nz, const int nnx, const int nny,
                        const int nnz, const int ntx, const int nty, const int rays,
                        __global int *restrict fk, __global float *restrict fu,
                        __global float *restrict fd2)
{
    const int i = get_global_id(0), j = get_global_id(1), k = get_global_id(2);
    const int tile = get_group_id(0) + ntx * (get_group_id(1) + nty * get_group_id(2));
    const float px = (float)node_cell(MINF(i, nnx - 1), LATTICE, nx) + 0.5f;
    const float py = (float)node_cell(MINF(j, nny - 1), LATTICE, ny) + 0.5f;
    const float pz = (float)node_cell(MINF(k, nnz - 1), LATTICE, nz) + 0.5f;
    /* first minimum over the tile's candidates (ascending) */
    const int nc = ncand[tile];
    const __global int *list = cand + tile * CAND_STRIDE(m);
    float best = BIG, bu = 0.0f;
    int bk = 0;
    for (int c = 0; c < nc; c += UNROLL) {
        for (int e = 0; e < UNROLL; ++e) {
            const int s = list[c + e];
            float u;
            const float d2 = seg_d2(px, py, pz, seg, s, m, rays, &u);
            const int better = d2 < best;
            best = better ? d2 : best;
            bk = better ? s : bk;
            bu = better ? u : bu;
        }
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    if (i >= nnx || j >= nny || k >= nnz)
        return;
    const int o = i + nnx * (j + nny * k);
    fk[o] = bk;
    fu[o] = bu;
    fd2[o] = best;
}

/* Both backward maps at the lattice nodes from their feet, structure of arrays
 * (3, nnz, nny, nnx) each: component c of node o at o + c * nn. do1 / do2 = 0: that
 * map is the identity (its source curve equals r and its scale is 1; the wrapper
 * decides) and the node positions are stored, bit for bit. falloff = 0: lam = 1. */
__kernel void tube_eval(__global const float *restrict sta, __global const int *restrict fk,
                        __global const float *restrict fu, __global const float *restrict fd2,
                        const int nx, const int ny, const int nz, const int nnx,
                        const int nny, const int nnz, const int falloff, const int do1,
                        const int do2, __global float *restrict map1,
                        __global float *restrict map2)
{
    const int i = get_global_id(0), j = get_global_id(1), k = get_global_id(2);
    if (i >= nnx || j >= nny || k >= nnz)
        return;
    const float px = (float)node_cell(i, LATTICE, nx) + 0.5f;
    const float py = (float)node_cell(j, LATTICE, ny) + 0.5f;
    const float pz = (float)node_cell(k, LATTICE, nz) + 0.5f;
    const int nn = nnx * nny * nnz;
    const int o = i + nnx * (j + nny * k);
    if (!do1 && !do2) {
        map1[o] = px; map1[o + nn] = py; map1[o + 2 * nn] = pz;
        map2[o] = px; map2[o + nn] = py; map2[o + 2 * nn] = pz;
        return;
    }
    const int bk = fk[o];
    const float bu = fu[o], best = fd2[o];
    const __global float *st0 = sta + STA * bk, *st1 = st0 + STA;
    const float w = bu < 0.0f ? 0.0f : (bu > 1.0f ? 1.0f : bu);
    const float frx = st0[0] + bu * (st1[0] - st0[0]);
    const float fry = st0[1] + bu * (st1[1] - st0[1]);
    const float frz = st0[2] + bu * (st1[2] - st0[2]);
    float ax, ay, az;
    blend_unit(st0 + 9, st1 + 9, w, &ax, &ay, &az);
    const float ox = px - frx, oy = py - fry, oz = pz - frz;
    const float ot = ox * ax + oy * ay + oz * az;
    const float otx = ot * ax, oty = ot * ay, otz = ot * az;
    const float onx = ox - otx, ony = oy - oty, onz = oz - otz;
    float lam = 1.0f;
    if (falloff) {
        const float inner = (1.0f - w) * st0[20] + w * st1[20];
        const float outer = (1.0f - w) * st0[21] + w * st1[21];
        const float span = MAXF(outer - inner, 1e-12f);
        float s = (sqrt(best) - inner) / span;
        s = s < 0.0f ? 0.0f : (s > 1.0f ? 1.0f : s);
        lam = 1.0f - s * s * (3.0f - 2.0f * s);
    }
    float sx, sy, sz;
    if (do1) {
        source_position(st0, st1, 3, bu, w, ax, ay, az, otx, oty, otz, onx, ony, onz,
                        ox, oy, oz, lam, &sx, &sy, &sz);
    } else {
        sx = px; sy = py; sz = pz;
    }
    map1[o] = sx; map1[o + nn] = sy; map1[o + 2 * nn] = sz;
    if (do2) {
        source_position(st0, st1, 6, bu, w, ax, ay, az, otx, oty, otz, onx, ony, onz,
                        ox, oy, oz, lam, &sx, &sy, &sz);
    } else {
        sx = px; sy = py; sz = pz;
    }
    map2[o] = sx; map2[o + nn] = sy; map2[o + 2 * nn] = sz;
}

/* One axis of the trilinear set-up, as kernels/warp.cl's axis_setup: c = p - 0.5
 * clamped to [-1, n] (NaN -> -1), lower index i = floor(c); returns the upper weight. */
INLINE float axis_setup(const float p, const float dep, const int n, int *lo, int *hi,
                        int *vlo, int *vhi)
{
    float c = CHAIN(p, dep) - 0.5f; /* dep: the previous axis's weight (see "SLP") */
    c = c > -1.0f ? c : -1.0f;
    c = MINF(c, (float)n);
    int i = (int)c;
    i = c < (float)i ? i - 1 : i;
    const float t = c - (float)i;
    *vlo = i >= 0 && i <= n - 1;
    *vhi = i + 1 <= n - 1;
    *lo = i < 0 ? 0 : (i > n - 1 ? n - 1 : i);
    *hi = i + 1 > n - 1 ? n - 1 : i + 1;
    return t;
}

/* field (nz, ny, nx) sampled trilinearly at (px, py, pz), zero outside per corner.
 * Loads are unconditional (indices clamped in-bounds) and then selected. */
INLINE float trilinear(const __global float *restrict f, const float px, const float py,
                       const float pz, const int nx, const int ny, const int nz)
{
    int x0, x1, vx0, vx1, y0, y1, vy0, vy1, z0, z1, vz0, vz1;
    const float tx = axis_setup(px, 0.0f, nx, &x0, &x1, &vx0, &vx1);
    const float ty = axis_setup(py, tx, ny, &y0, &y1, &vy0, &vy1);
    const float tz = axis_setup(pz, ty, nz, &z0, &z1, &vz0, &vz1);
    const int s0 = nx * ny * z0, s1 = nx * ny * z1;
    const int r0 = nx * y0, r1 = nx * y1;
    const float a000 = f[s0 + r0 + x0], a100 = f[s0 + r0 + x1];
    const float a010 = f[s0 + r1 + x0], a110 = f[s0 + r1 + x1];
    const float a001 = f[s1 + r0 + x0], a101 = f[s1 + r0 + x1];
    const float a011 = f[s1 + r1 + x0], a111 = f[s1 + r1 + x1];
    const float c000 = (vx0 && vy0 && vz0) ? a000 : 0.0f, c100 = (vx1 && vy0 && vz0) ? a100 : 0.0f;
    const float c010 = (vx0 && vy1 && vz0) ? a010 : 0.0f, c110 = (vx1 && vy1 && vz0) ? a110 : 0.0f;
    const float c001 = (vx0 && vy0 && vz1) ? a001 : 0.0f, c101 = (vx1 && vy0 && vz1) ? a101 : 0.0f;
    const float c011 = (vx0 && vy1 && vz1) ? a011 : 0.0f, c111 = (vx1 && vy1 && vz1) ? a111 : 0.0f;
    const float b0 = LERP(LERP(c000, c100, tx), LERP(c010, c110, tx), ty);
    const float b1 = LERP(LERP(c001, c101, tx), LERP(c011, c111, tx), ty);
    return LERP(b0, b1, tz);
}

/* det of the Jacobian of map (3, nz, ny, nx) at cell (i, j, k): column a holds the
 * derivatives along axis a, (f[hi] - f[lo]) / (hi - lo) with hi, lo the neighbours
 * clamped to the grid (central inside, one-sided on the faces: numpy.gradient). The
 * identity map gives exactly 1 (differences of cell centres are exact). */
INLINE float jacobian_det(const __global float *restrict map, const int i, const int j,
                          const int k, const int nx, const int ny, const int nz)
{
    const int xl = i > 0 ? i - 1 : 0, xh = i < nx - 1 ? i + 1 : nx - 1;
    const int yl = j > 0 ? j - 1 : 0, yh = j < ny - 1 ? j + 1 : ny - 1;
    const int zl = k > 0 ? k - 1 : 0, zh = k < nz - 1 ? k + 1 : nz - 1;
    const float fx = xh - xl == 2 ? 0.5f : 1.0f;
    const float fy = yh - yl == 2 ? 0.5f : 1.0f;
    const float fz = zh - zl == 2 ? 0.5f : 1.0f;
    const int n = nx * ny * nz, row = nx, slice = nx * ny, c = i + nx * (j + ny * k);
    const int a0 = c + xl - i, a1 = c + xh - i;
    const int b0 = c + (yl - j) * row, b1 = c + (yh - j) * row;
    const int d0 = c + (zl - k) * slice, d1 = c + (zh - k) * slice;
    const __global float *mx = map, *my = map + n, *mz = map + 2 * n;
    const float j00 = (mx[a1] - mx[a0]) * fx, j10 = (my[a1] - my[a0]) * fx;
    const float j20 = (mz[a1] - mz[a0]) * fx;
    const float j01 = (mx[b1] - mx[b0]) * fy, j11 = (my[b1] - my[b0]) * fy;
    const float j21 = (mz[b1] - mz[b0]) * fy;
    const float j02 = (mx[d1] - mx[d0]) * fz, j12 = (my[d1] - my[d0]) * fz;
    const float j22 = (mz[d1] - mz[d0]) * fz;
    return j00 * (j11 * j22 - j12 * j21) - j01 * (j10 * j22 - j12 * j20)
         + j02 * (j10 * j21 - j11 * j20);
}

/* out = w1 |J1| D1(map1) + w2 |J2| D2(map2) (jac = 0: without the |J| factors);
 * fold = 1 where a map of non-zero weight has det J <= 0. A map of zero weight is not
 * read (w1 = 1 - t, w2 = t, so t = 0 and t = 1 touch one input only). */
__kernel void tube_warp_blend(__global const float *restrict field1,
                              __global const float *restrict map1,
                              __global const float *restrict field2,
                              __global const float *restrict map2, const float w1,
                              const float w2, const int jac, const int nx, const int ny,
                              const int nz, __global float *restrict out,
                              __global uchar *restrict fold)
{
    const int i = get_global_id(0), j = get_global_id(1), k = get_global_id(2);
    if (i >= nx || j >= ny || k >= nz)
        return;
    const int c = i + nx * (j + ny * k), n = nx * ny * nz;
    float v = 0.0f;
    int folded = 0;
    if (w1 != 0.0f) {
        const float d = jacobian_det(map1, i, j, k, nx, ny, nz);
        const float s = trilinear(field1, map1[c], map1[c + n], map1[c + 2 * n], nx, ny, nz);
        v = jac ? w1 * (d < 0.0f ? -d : d) * s : w1 * s;
        folded = d <= 0.0f;
    }
    if (w2 != 0.0f) {
        const float d = jacobian_det(map2, i, j, k, nx, ny, nz);
        const float s = trilinear(field2, map2[c], map2[c + n], map2[c + 2 * n], nx, ny, nz);
        v += jac ? w2 * (d < 0.0f ? -d : d) * s : w2 * s;
        folded = folded || d <= 0.0f;
    }
    out[c] = v;
    fold[c] = folded;
}

/* Upsampling of a lattice map to the cells, one axis per pass (x, then y, then z):
 * out has the cell count n along the pass's axis, in the lattice's node count nn;
 * the other two extents (e1 the faster, e2 the slower of them) are the same in both.
 * Cell f lies between nodes a = f / L and b = min(a + 1, nn - 1), at cells
 * node_cell(a) <= f <= node_cell(b): out = LERP(in[a], in[b], w), w = (f - cell a) /
 * (cell b - cell a), so a cell on a node gets the node's value exactly. One pass
 * interpolates along one axis only, so a work-item does one lerp of two loads: the
 * three passes are each one plain vectorisable loop over x, where a single trilinear
 * pass would have to set up three axes per cell (see "SLP" in the header). */
INLINE float lattice_weight(const int f, const int L, const int nn, const int n, int *a, int *b)
{
    const int lo = f / L;
    const int hi = MINF(lo + 1, nn - 1);
    const int cl = node_cell(lo, L, n), ch = node_cell(hi, L, n);
    *a = lo;
    *b = hi;
    return ch > cl ? (float)(f - cl) / (float)(ch - cl) : 0.0f;
}

/* in = in_base + in_off, out = out_base + out_off (one component of a map).
 * along x: in (e2, e1, nn), out (e2, e1, n); NDRange (n, e1, e2) */
__kernel void upsample_x(__global const float *restrict in_base, const int in_off,
                         const int nn, const int n, const int e1, const int e2,
                         __global float *restrict out_base, const int out_off)
{
    const __global float *in = in_base + in_off;
    __global float *out = out_base + out_off;
    const int f = get_global_id(0), j = get_global_id(1), k = get_global_id(2);
    if (f >= n || j >= e1 || k >= e2)
        return;
    int a, b;
    const float w = lattice_weight(f, LATTICE, nn, n, &a, &b);
    const int row = nn * (j + e1 * k);
    out[f + n * (j + e1 * k)] = LERP(in[row + a], in[row + b], w);
}

/* along y: in (e2, nn, e1), out (e2, n, e1); NDRange (e1, n, e2) */
__kernel void upsample_y(__global const float *restrict in_base, const int in_off,
                         const int nn, const int n, const int e1, const int e2,
                         __global float *restrict out_base, const int out_off)
{
    const __global float *in = in_base + in_off;
    __global float *out = out_base + out_off;
    const int i = get_global_id(0), f = get_global_id(1), k = get_global_id(2);
    if (i >= e1 || f >= n || k >= e2)
        return;
    int a, b;
    const float w = lattice_weight(f, LATTICE, nn, n, &a, &b);
    const int base = i + e1 * nn * k;
    out[i + e1 * (f + n * k)] = LERP(in[base + e1 * a], in[base + e1 * b], w);
}

/* along z: in (nn, e2, e1), out (n, e2, e1); NDRange (e1, e2, n) */
__kernel void upsample_z(__global const float *restrict in_base, const int in_off,
                         const int nn, const int n, const int e1, const int e2,
                         __global float *restrict out_base, const int out_off)
{
    const __global float *in = in_base + in_off;
    __global float *out = out_base + out_off;
    const int i = get_global_id(0), j = get_global_id(1), f = get_global_id(2);
    if (i >= e1 || j >= e2 || f >= n)
        return;
    int a, b;
    const float w = lattice_weight(f, LATTICE, nn, n, &a, &b);
    const int slice = e1 * e2, c = i + e1 * j;
    out[c + slice * f] = LERP(in[c + slice * a], in[c + slice * b], w);
}

/* rmax[r] = max over x of out in row r = j + ny k (n_rows = ny nz rows of nx cells). */
__kernel void row_max(__global const float *restrict out, const int nx, const int n_rows,
                      __global float *restrict rmax)
{
    const int r = get_global_id(0);
    if (r >= n_rows)
        return;
    const __global float *row = out + r * nx;
    float m = row[0];
    for (int i = 1; i < nx; ++i)
        m = MAXF(m, row[i]);
    rmax[r] = m;
}

/* Per row: smoke[r] = cells with out > thresh, folded[r] = those of them with fold set. */
__kernel void fold_rows(__global const float *restrict out, __global const uchar *restrict fold,
                        const float thresh, const int nx, const int n_rows,
                        __global int *restrict smoke, __global int *restrict folded)
{
    const int r = get_global_id(0);
    if (r >= n_rows)
        return;
    const int base = r * nx;
    int ns = 0, nf = 0;
    for (int i = 0; i < nx; ++i) {
        const int s = out[base + i] > thresh;
        ns += s;
        nf += s && fold[base + i];
    }
    smoke[r] = ns;
    folded[r] = nf;
}
