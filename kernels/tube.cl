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
#define TUBE_LANES 8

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

/* Unfolding, one Jacobi step of both (ny, nx, 2) backward maps in two launches
 * (reference: clfluid.reference.tube.unfold_step): a cell within one cell of a cell
 * whose determinant is <= min_det takes the mean displacement (map minus the cell
 * centre) of its 4 neighbours (edge cells repeat themselves); every other cell is
 * copied. Repeated, this smooths each displacement only around its folds, until every
 * determinant there is above min_det.
 *
 * Why two kernels: the near-fold test needs the determinants of the 3 x 3 cells around
 * a cell, and each determinant reads 4 map entries. Evaluating them inside the update
 * (as one kernel did) costs 9 determinants per cell; unfold_flags evaluates each
 * determinant once per step into a byte per cell and map, and unfold_pair_step reads
 * 9 bytes instead. The arithmetic of every determinant and every update is the same as
 * in one kernel, so the result is too, bit for bit. Both maps go through each launch
 * (dimension 2 of the NDRange picks the map), halving the launches per step. */

/* low[mi, j, i] = 1 where map mi (0: in1, 1: in2) has det J <= min_det at (i, j);
 * NDRange (nx, ny, 2). */
__kernel void unfold_flags(const int nx, const int ny, __global const float *in1,
                           __global const float *in2, const float min_det, __global uchar *low)
{
    const int i = get_global_id(0), j = get_global_id(1), mi = get_global_id(2);
    if (i >= nx || j >= ny)
        return;
    __global const float *in = mi ? in2 : in1;
    low[i + nx * (j + ny * mi)] = map_det(in, i, j, nx, ny) <= min_det ? 1 : 0;
}

/* One step from (in1, in2) to (out1, out2) with the flags of unfold_flags on (in1,
 * in2); NDRange (nx, ny, 2). */
__kernel void unfold_pair_step(const int nx, const int ny, __global const float *in1,
                               __global const float *in2, __global const uchar *low,
                               __global float *out1, __global float *out2)
{
    const int i = get_global_id(0), j = get_global_id(1), mi = get_global_id(2);
    if (i >= nx || j >= ny)
        return;
    __global const float *in = mi ? in2 : in1;
    __global float *out = mi ? out2 : out1;
    __global const uchar *flag = low + nx * ny * mi;
    const int il = i > 0 ? i - 1 : i, ih = i < nx - 1 ? i + 1 : i;
    const int jl = j > 0 ? j - 1 : j, jh = j < ny - 1 ? j + 1 : j;
    int near_fold = 0;
    for (int jj = jl; jj <= jh; ++jj)
        for (int ii = il; ii <= ih; ++ii)
            near_fold |= flag[ii + nx * jj];
    const int o = 2 * (i + nx * j);
    if (!near_fold) {
        out[o] = in[o];
        out[o + 1] = in[o + 1];
        return;
    }
    const int n[4] = {2 * (il + nx * j), 2 * (ih + nx * j), 2 * (i + nx * jl), 2 * (i + nx * jh)};
    const float cx[4] = {(float)il, (float)ih, (float)i, (float)i};
    const float cy[4] = {(float)j, (float)j, (float)jl, (float)jh};
    float ux = 0.0f, uy = 0.0f;
    for (int a = 0; a < 4; ++a) {
        ux += in[n[a]] - (cx[a] + 0.5f);
        uy += in[n[a] + 1] - (cy[a] + 0.5f);
    }
    out[o] = (float)i + 0.5f + 0.25f * ux;
    out[o + 1] = (float)j + 0.5f + 0.25f * uy;
}
