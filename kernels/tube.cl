/* The view-plane tube deformation (reference: clfluid/reference/tube.py, which states
 * the map in full): two backward maps from one target curve r to two source curves p
 * and q sampled at the same arc-length stations, and the per-column weights that make
 * the warp conserve mass (|det J| of each map) with the columns where a map folds.
 *
 * Stations. `st` holds TUBE_STRIDE floats per station k (m stations):
 *   [ 0, 2) r        [ 2, 4) p        [ 4, 6) q
 *   [ 6, 8) T_r      [ 8,10) T_p      [10,12) T_q     unit vertex tangents
 *   12 scale_p       13 scale_q       source width / target width
 *   14 inner         15 outer         far-field fall-off distances, cells
 * The host computes the tangents (central differences) once per frame; the kernel only
 * searches the nearest foot point and evaluates the map.
 *
 * Work decomposition: a work-item per TUBE_LANES cells of a row (dimension 0 = x); the
 * search is a loop over the m - 1 segments of r whose data are the same for every
 * work-item (uniform loads, kept in L1), in float8 arithmetic. The two maps share it.
 */

#define TUBE_STRIDE 16

typedef struct {
    int k;
    float u;
    float d2;
} foot_t;

/* value at station k + w (w in [0, 1]) of the per-station float at offset `o` */
INLINE float at_station(__global const float *st, const int k, const float w, const int o)
{
    return LERP(st[k * TUBE_STRIDE + o], st[(k + 1) * TUBE_STRIDE + o], w);
}

/* Source position of (x, y) for the source curve whose points sit at offset `po`,
 * tangents at `to` and width scale at `so`; (farx, fary) is the far field's. */
INLINE float2 tube_source(__global const float *st, const foot_t f, const float x, const float y,
                          const int po, const int to, const int so, const float farx, const float fary)
{
    const int k = f.k;
    const float u = f.u, w = u;
    const float rx = st[k * TUBE_STRIDE], ry = st[k * TUBE_STRIDE + 1];
    const float frx = rx + u * (st[(k + 1) * TUBE_STRIDE] - rx);
    const float fry = ry + u * (st[(k + 1) * TUBE_STRIDE + 1] - ry);
    const float px = st[k * TUBE_STRIDE + po], py = st[k * TUBE_STRIDE + po + 1];
    const float fpx = px + u * (st[(k + 1) * TUBE_STRIDE + po] - px);
    const float fpy = py + u * (st[(k + 1) * TUBE_STRIDE + po + 1] - py);
    float ax = at_station(st, k, w, 6), ay = at_station(st, k, w, 7);
    float bx = at_station(st, k, w, to), by = at_station(st, k, w, to + 1);
    const float na = sqrt(ax * ax + ay * ay), nb = sqrt(bx * bx + by * by);
    /* opposite vertex tangents blend to zero: keep the station's own tangent */
    if (na > 0.0f) { ax /= na; ay /= na; } else { ax = st[k * TUBE_STRIDE + 6]; ay = st[k * TUBE_STRIDE + 7]; }
    if (nb > 0.0f) { bx /= nb; by /= nb; } else { bx = st[k * TUBE_STRIDE + to]; by = st[k * TUBE_STRIDE + to + 1]; }
    const float ox = x - frx, oy = y - fry;
    const float along = ox * ax + oy * ay;
    const float sc = at_station(st, k, w, so);
    const float vx = along * ax + sc * (ox - along * ax), vy = along * ay + sc * (oy - along * ay);
    const float c = ax * bx + ay * by, s = ax * by - ay * bx;
    const float nearx = c * vx - s * vy, neary = c * vy + s * vx;
    const float inner = at_station(st, k, w, 14), outer = at_station(st, k, w, 15);
    const float span = MAXF(outer - inner, 1e-12f);
    float q = (sqrt(f.d2) - inner) / span;
    q = MINF(MAXF(q, 0.0f), 1.0f);
    const float lam = 1.0f - q * q * (3.0f - 2.0f * q);
    return (float2)(lam * (fpx + nearx) + (1.0f - lam) * farx, lam * (fpy + neary) + (1.0f - lam) * fary);
}

/* The nearest point of the polyline r to TUBE_LANES consecutive cells of a row at once,
 * in explicit float8 arithmetic: PoCL vectorises a kernel across work-items only in its
 * innermost loop, and here the loop over the segments is inside the work-item (as in
 * mls.cl). Ties go to the lowest segment, as in the reference. */
#ifndef TUBE_LANES
#error "TUBE_LANES is defined once in Python (clfluid/cl/constants.py) and passed as -D by clfluid.cl.load_kernels"
#endif
#if TUBE_LANES != 8
#error "nearest_foot8 searches TUBE_LANES cells in float8 arithmetic: TUBE_LANES must be 8"
#endif

INLINE void nearest_foot8(__global const float *st, const int m, const float8 x, const float y,
                          int8 *kbest, float8 *ubest, float8 *d2best)
{
    int8 kb = (int8)(0);
    float8 ub = (float8)(0.0f), db = (float8)(INFINITY);
    for (int k = 0; k < m - 1; ++k) {
        const float ax = st[k * TUBE_STRIDE], ay = st[k * TUBE_STRIDE + 1];
        const float ex = st[(k + 1) * TUBE_STRIDE] - ax, ey = st[(k + 1) * TUBE_STRIDE + 1] - ay;
        const float ee = ex * ex + ey * ey;
        const float8 rx = x - ax;
        const float ry = y - ay;
        float8 u = ee > 0.0f ? (rx * ex + ry * ey) / ee : (float8)(0.0f);
        u = select(u, (float8)(0.0f), u < 0.0f);
        u = select(u, (float8)(1.0f), u > 1.0f);
        const float8 dx = rx - u * ex, dy = ry - u * ey;
        const float8 d2 = dx * dx + dy * dy;
        const int8 better = d2 < db;
        db = select(db, d2, better);
        ub = select(ub, u, better);
        kb = select(kb, (int8)(k), better);
    }
    *kbest = kb;
    *ubest = ub;
    *d2best = db;
}

/* Both backward maps at the cell centres, in place: on entry map1[j, i] holds the far
 * field's source position for p (the rigid MLS map of the stations r -> p) and map2 for
 * q; on exit map1[j, i] = phi_{r -> p}(i + 0.5, j + 0.5) and map2 likewise for q;
 * (ny, nx, 2) float each. A work-item takes TUBE_LANES cells of row j (NDRange
 * (ceil(nx / TUBE_LANES), ny)) and reads and writes only their entries. */
__kernel void tube_map_pair(const int nx, const int ny, __global const float *st, const int m,
                            __global float *out1, __global float *out2)
{
    const int i0 = get_global_id(0) * TUBE_LANES, j = get_global_id(1);
    if (i0 >= nx || j >= ny)
        return;
    const float y = (float)j + 0.5f;
    const float8 x = (float8)(0.5f, 1.5f, 2.5f, 3.5f, 4.5f, 5.5f, 6.5f, 7.5f) + (float)i0;
    int8 kb;
    float8 ub, db;
    nearest_foot8(st, m, x, y, &kb, &ub, &db);
    int ka[TUBE_LANES];
    float ua[TUBE_LANES], da[TUBE_LANES];
    vstore8(kb, 0, ka);
    vstore8(ub, 0, ua);
    vstore8(db, 0, da);
    for (int l = 0; l < TUBE_LANES && i0 + l < nx; ++l) {
        const int i = i0 + l;
        const float xi = (float)i + 0.5f;
        const foot_t f = {ka[l], ua[l], da[l]};
        const int o = 2 * (i + nx * j);
        const float2 a = tube_source(st, f, xi, y, 2, 8, 12, out1[o], out1[o + 1]);
        const float2 b = tube_source(st, f, xi, y, 4, 10, 13, out2[o], out2[o + 1]);
        out1[o] = a.x;
        out1[o + 1] = a.y;
        out2[o] = b.x;
        out2[o + 1] = b.y;
    }
}

/* Jacobian determinant of a (ny, nx, 2) map at cell (i, j): central differences
 * inside, one-sided at the edges (numpy.gradient's rule), in cells per cell. */
INLINE float map_det(__global const float *map, const int i, const int j, const int nx, const int ny)
{
    const int il = i > 0 ? i - 1 : i, ih = i < nx - 1 ? i + 1 : i;
    const int jl = j > 0 ? j - 1 : j, jh = j < ny - 1 ? j + 1 : j;
    const float hx = (float)(ih - il), hy = (float)(jh - jl);
    const int a = 2 * (ih + nx * j), b = 2 * (il + nx * j);
    const int c = 2 * (i + nx * jh), d = 2 * (i + nx * jl);
    const float xx = hx > 0.0f ? (map[a] - map[b]) / hx : 1.0f;
    const float yx = hx > 0.0f ? (map[a + 1] - map[b + 1]) / hx : 0.0f;
    const float xy = hy > 0.0f ? (map[c] - map[d]) / hy : 0.0f;
    const float yy = hy > 0.0f ? (map[c + 1] - map[d + 1]) / hy : 1.0f;
    return xx * yy - xy * yx;
}

/* Per-column blend weights of the two warped inputs and the fold flags:
 *   w1 = (1 - t) * (conserve ? |det J1| : 1),  w2 = t * (conserve ? |det J2| : 1),
 *   fold = (det J1 <= 0 and 1 - t > 0) or (det J2 <= 0 and t > 0).
 * (1 - t) and t are formed as in warp_blend, so without mass conservation the
 * weighted blend equals warp_blend bit for bit. */
__kernel void map_weights(const int nx, const int ny, __global const float *map1,
                          __global const float *map2, const float t, const int conserve,
                          __global float *w1, __global float *w2, __global uchar *fold)
{
    const int i = get_global_id(0), j = get_global_id(1);
    if (i >= nx || j >= ny)
        return;
    const float d1 = map_det(map1, i, j, nx, ny), d2 = map_det(map2, i, j, nx, ny);
    const float s = 1.0f - t;
    const int o = i + nx * j;
    w1[o] = conserve ? s * fabs(d1) : s;
    w2[o] = conserve ? t * fabs(d2) : t;
    fold[o] = ((d1 <= 0.0f && s > 0.0f) || (d2 <= 0.0f && t > 0.0f)) ? 1 : 0;
}

/* Unfolding (reference: clfluid.reference.tube.unfold_step and view_plane_frame). One
 * Jacobi step of a (ny, nx, 2) backward map: a cell within one cell (3 x 3) of a cell
 * whose determinant is <= min_det takes the mean displacement (map minus the cell
 * centre) of its 4 neighbours (edge cells repeat themselves); every other cell keeps
 * its entry. Repeated, this smooths a displacement only around its folds. Both maps
 * take chunks of `chunk` steps while a map of non-zero weight folds (det <= 0, the
 * fold test of map_weights), at most max_steps in all.
 *
 * Why one work-group and boxes: the folds lie in a few small patches (at the paper's
 * grid a median box of 6 x 8 cells), while a launch per step over the whole plane
 * (two kernels, two maps, 8-24 steps a frame) cost more in launches and in the
 * determinants of untouched cells than in the smoothing itself. Here one work-group
 * runs the whole loop in one launch: a scan of both maps' determinants (the fold test
 * and the box of the cells <= min_det), then each chunk's steps on that box only.
 * That is exact: a step changes only cells within 1 of a cell <= min_det, and a
 * determinant reads the 4 neighbours, so after k steps only cells within 2k + 1 of
 * the first box can have changed; step k works on the box grown by 2k + 1 (its
 * flags on the box grown by 2k + 2), reading the box grown by 2k + 3. Before a chunk
 * the box grown by 2 chunk + 1 is copied into the scratch map, so the ping-pong reads
 * the cells outside the worked box unchanged from either buffer. Every determinant
 * and every update is the arithmetic of one step over the whole plane, bit for bit.
 * Barriers with CLK_GLOBAL_MEM_FENCE order the global reads and writes within the
 * work-group; every loop bound is uniform (read from local memory after a barrier). */
#define UNFOLD_WG 128

typedef struct {
    int i0, i1, j0, j1;         /* inclusive; i1 < i0 when empty */
} box_t;

INLINE box_t grow_box(const box_t b, const int r, const int nx, const int ny)
{
    const box_t g = {max(b.i0 - r, 0), min(b.i1 + r, nx - 1), max(b.j0 - r, 0), min(b.j1 + r, ny - 1)};
    return g;
}

/* One cell (i, j) of a step from `in` to `out`, with the flags `low` of `in`. */
INLINE void unfold_cell(__global const float *in, __global const uchar *low, const int i, const int j,
                        const int nx, const int ny, __global float *out)
{
    const int il = i > 0 ? i - 1 : i, ih = i < nx - 1 ? i + 1 : i;
    const int jl = j > 0 ? j - 1 : j, jh = j < ny - 1 ? j + 1 : j;
    int near_fold = 0;
    for (int jj = jl; jj <= jh; ++jj)
        for (int ii = il; ii <= ih; ++ii)
            near_fold |= low[ii + nx * jj];
    const int o = 2 * (i + nx * j);
    if (!near_fold) {
        out[o] = in[o];
        out[o + 1] = in[o + 1];
        return;
    }
    const int nb[4] = {2 * (il + nx * j), 2 * (ih + nx * j), 2 * (i + nx * jl), 2 * (i + nx * jh)};
    const float cx[4] = {(float)il, (float)ih, (float)i, (float)i};
    const float cy[4] = {(float)j, (float)j, (float)jl, (float)jh};
    float ux = 0.0f, uy = 0.0f;
    for (int a = 0; a < 4; ++a) {
        ux += in[nb[a]] - (cx[a] + 0.5f);
        uy += in[nb[a] + 1] - (cy[a] + 0.5f);
    }
    out[o] = (float)i + 0.5f + 0.25f * ux;
    out[o + 1] = (float)j + 0.5f + 0.25f * uy;
}

__kernel __attribute__((reqd_work_group_size(UNFOLD_WG, 1, 1)))
void unfold_maps(const int nx, const int ny, __global float *map1, __global float *map2,
                 __global float *tmp1, __global float *tmp2, __global uchar *low, const float t,
                 const float min_det, const int chunk, const int max_steps, const int until_free,
                 __global int *steps_out)
{
    const int lid = get_local_id(0), n = nx * ny;
    const float s = 1.0f - t;
    __local int lbox[8];        /* per map: i0, i1, j0, j1 of its cells <= min_det */
    __local int lfold;
    /* the cells each map's scan covers: the whole plane first; after a chunk only the
     * box it worked grown by 2 chunk + 1 (further out no determinant changed, so no
     * cell there folds or is <= min_det); nothing for a map the chunk left alone */
    int sr[8] = {0, nx - 1, 0, ny - 1, 0, nx - 1, 0, ny - 1};
    int steps = 0, go;
    do {
        barrier(CLK_LOCAL_MEM_FENCE | CLK_GLOBAL_MEM_FENCE);
        if (lid == 0) {
            for (int mi = 0; mi < 2; ++mi) {
                lbox[4 * mi] = nx;
                lbox[4 * mi + 1] = -1;
                lbox[4 * mi + 2] = ny;
                lbox[4 * mi + 3] = -1;
            }
            lfold = 0;
        }
        barrier(CLK_LOCAL_MEM_FENCE);
        int fold = 0;
        for (int mi = 0; mi < 2; ++mi) {
            __global const float *map = mi ? map2 : map1;
            const float weight = mi ? t : s;
            const int sw = sr[4 * mi + 1] - sr[4 * mi] + 1, sh = sr[4 * mi + 3] - sr[4 * mi + 2] + 1;
            int bx[4] = {nx, -1, ny, -1};
            for (int c = lid; c < (sw > 0 && sh > 0 ? sw * sh : 0); c += UNFOLD_WG) {
                const int i = sr[4 * mi] + c % sw, j = sr[4 * mi + 2] + c / sw;
                const float d = map_det(map, i, j, nx, ny);
                fold |= d <= 0.0f && weight > 0.0f;
                if (d <= min_det) {
                    bx[0] = min(bx[0], i); bx[1] = max(bx[1], i); bx[2] = min(bx[2], j); bx[3] = max(bx[3], j);
                }
            }
            atomic_min(&lbox[4 * mi], bx[0]);
            atomic_max(&lbox[4 * mi + 1], bx[1]);
            atomic_min(&lbox[4 * mi + 2], bx[2]);
            atomic_max(&lbox[4 * mi + 3], bx[3]);
        }
        if (fold)
            atomic_or(&lfold, 1);
        barrier(CLK_LOCAL_MEM_FENCE);
        go = until_free ? (lfold && steps < max_steps) : steps == 0;
        for (int mi = 0; mi < 2; ++mi) {
            /* a map without cells <= min_det is left as it is by every step: its loops
             * run no iterations (the barriers are still met by the whole group) */
            const box_t b0 = {lbox[4 * mi], lbox[4 * mi + 1], lbox[4 * mi + 2], lbox[4 * mi + 3]};
            const int active = go && b0.i1 >= b0.i0;
            __global float *a = mi ? map2 : map1, *b = mi ? tmp2 : tmp1;
            const box_t cb = grow_box(b0, 2 * chunk + 1, nx, ny);
            sr[4 * mi] = active ? cb.i0 : 0;
            sr[4 * mi + 1] = active ? cb.i1 : -1;
            sr[4 * mi + 2] = cb.j0;
            sr[4 * mi + 3] = cb.j1;
            const int cw = cb.i1 - cb.i0 + 1;
            for (int c = lid; c < (active ? cw * (cb.j1 - cb.j0 + 1) : 0); c += UNFOLD_WG) {
                const int o = 2 * (cb.i0 + c % cw + nx * (cb.j0 + c / cw));
                b[o] = a[o];
                b[o + 1] = a[o + 1];
            }
            barrier(CLK_GLOBAL_MEM_FENCE);
            for (int k = 0; k < chunk; ++k) {
                __global const float *in = (k & 1) ? b : a;
                __global float *out = (k & 1) ? a : b;
                const box_t fb = grow_box(b0, 2 * k + 2, nx, ny);
                const int fw = fb.i1 - fb.i0 + 1;
                for (int c = lid; c < (active ? fw * (fb.j1 - fb.j0 + 1) : 0); c += UNFOLD_WG) {
                    const int i = fb.i0 + c % fw, j = fb.j0 + c / fw;
                    low[i + nx * j] = map_det(in, i, j, nx, ny) <= min_det ? 1 : 0;
                }
                barrier(CLK_GLOBAL_MEM_FENCE);
                const box_t ub = grow_box(b0, 2 * k + 1, nx, ny);
                const int uw = ub.i1 - ub.i0 + 1;
                for (int c = lid; c < (active ? uw * (ub.j1 - ub.j0 + 1) : 0); c += UNFOLD_WG)
                    unfold_cell(in, low, ub.i0 + c % uw, ub.j0 + c / uw, nx, ny, out);
                barrier(CLK_GLOBAL_MEM_FENCE);
            }
        }
        steps += go ? chunk : 0;
    } while (go);
    if (lid == 0)
        *steps_out = steps;
}
