/* Slice-wise warp of a density field and the blend of two warped fields (paper
 * section 6, METHOD.md section 4): one 2D view-plane map applied to every depth slice,
 * D' [k, j, i] = D[k] sampled bilinearly at map[j, i], and D_c = (1 - t) D1' + t D2'.
 *
 * Positions are in cell units, cell i's centre at x = i + 0.5, so the lattice
 * coordinate of a position x is c = x - 0.5 and a map holding the cell centres gives
 * c = i exactly (i + 0.5 and its difference with 0.5 are exact in float32 for any grid
 * below 2^22 cells): floor(c) = i, weight 0, the stored value, bit for bit.
 *
 * Outside the grid reads as zero, per corner: of the 2 x 2 samples around c, those
 * whose index lies outside [0, n-1] on either axis read 0 and the others keep their
 * bilinear weights (no renormalisation). A point within half a cell outside the
 * outermost centres therefore fades linearly to 0 at one cell beyond them; a point a
 * whole cell or more beyond them (or a NaN position) reads 0. This is
 * scipy.ndimage.map_coordinates(order=1, mode="grid-constant", cval=0) and
 * skimage.transform.warp(order=1, mode="constant", cval=0).
 *
 * Work decomposition. The map and the bilinear set-up (floor, weights, validity of the
 * 4 corners, their in-slice offsets) are the same for every depth slice, so a
 * work-item computes them once and then loops over `kchunk` consecutive slices:
 * NDRange (nx, ny, ceil(nz / kchunk)), dimension 0 = x. Per slice a work-item then
 * does only 4 gathers, 3 lerps and one store; the map (8 bytes per column) is read
 * nz / kchunk times instead of nz times. The work-group is (lx, ly, 1), so all
 * work-items of a group share one chunk and the slice loop has a trip count uniform
 * across the group; PoCL then treats the loop as uniform and still vectorises the
 * body across x. Measured on PoCL 3.0, 2 cores (table in clfluid/deform/warp.py):
 * the whole depth per work-item is 3-4x faster than one work-item per voxel at
 * (100, 100, 50) (0.84 vs 3.2 ms) and 2-3x at (200, 200, 100) (9-13 vs 25-31 ms).
 *
 * Memory access: the 4 gathers of a sample are at offsets o, o+1 (x-neighbours, same
 * cache line mostly) and o+nx, o+nx+1 of the slice; neighbouring work-items have
 * neighbouring map entries, so for a smooth map their gathers hit the same few cache
 * lines. The slice loop walks down the depth with stride nx*ny: each slice's gathers
 * are a fresh set of lines, but the 2D footprint of a work-group is the same in every
 * slice, which the hardware prefetchers follow well. Stores are contiguous along x.
 *
 * FP contraction is off so that the fused warp_blend computes bit for bit the same
 * samples as warp (and blend the same products): without it LLVM may fuse a*b + c
 * into an fma in one kernel and not in another.
 */
#pragma OPENCL FP_CONTRACT OFF

/* PoCL 3.0 / LLVM 14 calls floor/fmin/fmax out of line, which stops the work-item
 * loop's vectorisation: helpers are always_inline, clamps are compare-and-select and
 * floor is a truncation with a correction for negatives. */


/* One axis of the set-up, for position p (cell units) on n >= 1 cells:
 *   *lo, *hi : in-bounds indices of the two samples (clamped copies, so the gathers
 *              never leave the array; the validity flags decide whether they count);
 *   *vlo, *vhi : whether the lower / upper sample is inside the grid;
 *   returns the weight of the upper sample, in [0, 1).
 * c is clamped to [-1, n] first: beyond that both samples are outside anyway, the
 * int conversion cannot overflow, and a NaN (every comparison false) becomes -1, i.e.
 * outside. Truncation rounds toward zero, so negatives are corrected by one. */
INLINE float axis_setup(const float p, const int n, int *lo, int *hi, int *vlo, int *vhi)
{
    float c = p - 0.5f;
    c = c > -1.0f ? c : -1.0f; /* also NaN -> -1 */
    c = MINF(c, (float)n);
    int i = (int)c;
    i = c < (float)i ? i - 1 : i; /* floor */
    const float t = c - (float)i;
    *vlo = i >= 0 && i <= n - 1;
    *vhi = i + 1 <= n - 1;          /* i + 1 >= 0 always (i >= -1) */
    *lo = i < 0 ? 0 : (i > n - 1 ? n - 1 : i);
    *hi = i + 1 > n - 1 ? n - 1 : i + 1;
    return t;
}

/* The per-column part of a bilinear sample: 4 in-slice offsets, 4 validity flags,
 * 2 weights. */
typedef struct {
    int o00, o10, o01, o11;
    int v00, v10, v01, v11;
    float tx, ty;
} bilinear_t;

INLINE bilinear_t bilinear_setup(const __global float *restrict map, const int i,
                                 const int j, const int nx, const int ny)
{
    bilinear_t b;
    /* the map is (ny, nx, 2) interleaved (x, y): two adjacent loads per work-item,
     * neighbouring work-items 8 bytes apart */
    const int m = 2 * (i + nx * j);
    const float px = map[m], py = map[m + 1];
    int x0, x1, vx0, vx1, y0, y1, vy0, vy1;
    b.tx = axis_setup(px, nx, &x0, &x1, &vx0, &vx1);
    b.ty = axis_setup(py, ny, &y0, &y1, &vy0, &vy1);
    b.o00 = x0 + nx * y0;
    b.o10 = x1 + nx * y0;
    b.o01 = x0 + nx * y1;
    b.o11 = x1 + nx * y1;
    b.v00 = vx0 && vy0;
    b.v10 = vx1 && vy0;
    b.v01 = vx0 && vy1;
    b.v11 = vx1 && vy1;
    return b;
}

/* Sample slice `s` (pointer offset s = k*nx*ny, applied to the uniform base pointer
 * inside the index so the gathers stay 32-bit-indexed off one base register).
 * Loads are unconditional (in-bounds by construction) and then selected, so the
 * vectorised loop uses plain gathers and blends, no masked loads. */
INLINE float bilinear_sample(const __global float *restrict q, const int s,
                             const bilinear_t b)
{
    const float a00 = q[s + b.o00], a10 = q[s + b.o10];
    const float a01 = q[s + b.o01], a11 = q[s + b.o11];
    const float c00 = b.v00 ? a00 : 0.0f, c10 = b.v10 ? a10 : 0.0f;
    const float c01 = b.v01 ? a01 : 0.0f, c11 = b.v11 ? a11 : 0.0f;
    return LERP(LERP(c00, c10, b.tx), LERP(c01, c11, b.tx), b.ty);
}

/* out[k, j, i] = field[k] sampled at map[j, i], for the kchunk slices of chunk
 * get_global_id(2). field, out: (nz, ny, nx); map: (ny, nx, 2). */
__kernel void warp(__global const float *restrict field, __global const float *restrict map,
                   const int nx, const int ny, const int nz, const int kchunk,
                   __global float *restrict out)
{
    const int i = get_global_id(0), j = get_global_id(1);
    const int k0 = get_global_id(2) * kchunk;
    if (i >= nx || j >= ny || k0 >= nz)
        return;
    const int k1 = MINF(k0 + kchunk, nz);
    const bilinear_t b = bilinear_setup(map, i, j, nx, ny);
    const int slice = nx * ny;
    for (int k = k0; k < k1; ++k) {
        const int s = k * slice;
        out[s + i + nx * j] = bilinear_sample(field, s, b);
    }
}

/* The depth column (i, j), slices k0..k1, of wa * warp(field1, map1) + wb * warp(field2,
 * map2): the two maps' bilinear set-up once, then per slice 8 gathers and 1 store. */
INLINE void warp_blend_column(__global const float *restrict field1, __global const float *restrict map1,
                              const float wa, __global const float *restrict field2,
                              __global const float *restrict map2, const float wb, const int i,
                              const int j, const int nx, const int ny, const int k0, const int k1,
                              __global float *restrict out)
{
    const bilinear_t b1 = bilinear_setup(map1, i, j, nx, ny);
    const bilinear_t b2 = bilinear_setup(map2, i, j, nx, ny);
    const int slice = nx * ny;
    for (int k = k0; k < k1; ++k) {
        const int o = k * slice;
        const float a = bilinear_sample(field1, o, b1);
        const float c = bilinear_sample(field2, o, b2);
        out[o + i + nx * j] = wa * a + wb * c;
    }
}

/* Fused D_c = (1 - t) warp(field1, map1) + t warp(field2, map2) in one pass: the two
 * warped fields are never written (per slice 8 gathers and 1 store instead of
 * 2 x (4 gathers + 1 store) + 2 reads + 1 store). (1 - t)*a + t*b, not a + t*(b - a),
 * so that t = 0 gives a and t = 1 gives b exactly. */
__kernel void warp_blend(__global const float *restrict field1,
                         __global const float *restrict map1,
                         __global const float *restrict field2,
                         __global const float *restrict map2, const float t,
                         const int nx, const int ny, const int nz, const int kchunk,
                         __global float *restrict out)
{
    const int i = get_global_id(0), j = get_global_id(1);
    const int k0 = get_global_id(2) * kchunk;
    if (i >= nx || j >= ny || k0 >= nz)
        return;
    warp_blend_column(field1, map1, 1.0f - t, field2, map2, t, i, j, nx, ny, k0, MINF(k0 + kchunk, nz), out);
}

/* warp_blend with a weight per view-plane column instead of (1 - t) and t:
 * out[k, j, i] = w1[j, i] * warp(field1, map1) + w2[j, i] * warp(field2, map2).
 * The tube deformation passes (1 - t) |det J1| and t |det J2| (kernels/tube.cl:
 * map_weights), so each warped input keeps its mass; with w1 = 1 - t and w2 = t it is
 * warp_blend bit for bit. w1, w2: (ny, nx). */
__kernel void warp_blend_weighted(__global const float *restrict field1,
                                  __global const float *restrict map1,
                                  __global const float *restrict w1,
                                  __global const float *restrict field2,
                                  __global const float *restrict map2,
                                  __global const float *restrict w2,
                                  const int nx, const int ny, const int nz, const int kchunk,
                                  __global float *restrict out)
{
    const int i = get_global_id(0), j = get_global_id(1);
    const int k0 = get_global_id(2) * kchunk;
    if (i >= nx || j >= ny || k0 >= nz)
        return;
    warp_blend_column(field1, map1, w1[i + nx * j], field2, map2, w2[i + nx * j], i, j, nx, ny, k0,
                      MINF(k0 + kchunk, nz), out);
}

/* Row order, for fields larger than the cache. One work-item per view-plane row j and
 * chunk of kchunk slices, NDRange (ny, ceil(nz / kchunk)), work-groups of one: per
 * slice k it computes the output row out[k, j, :] left to right, doing each column's
 * bilinear set-up again (it is a few compares on the map row, which stays in the
 * cache) and the same samples, lerps and blend as warp_blend_column, so the result is
 * the column-order kernel's bit for bit. What it adds is a test per output row: the
 * source rows its samples can touch in field1 (rows floor(y - 0.5) .. floor(y - 0.5)
 * + 1 over the map row's y range, clamped to the grid) and in field2; where none of
 * them is occupied in slice k (occupied1/2: (nz, ny) uchar, 1 where the row holds a
 * value that is not +0, from kernels/centroids.cl: depth_integral) every sample reads
 * zero and the row is written as zeros without a gather. The samples of a skipped
 * row would all be +0 (zero corners, non-negative weights; denormals and negative
 * zeros count as occupied), so skipping changes no bit. A smoke plume leaves most
 * rows of most slices empty: on PoCL 3.0, 2 cores, at (200, 200, 100), locomotive
 * frames with 10 % and 36 % of their rows occupied took 3.6 and 6.3 ms against 16.4
 * and 10.3 ms in column order (the row order wins even with nothing skipped: 9.6-13
 * against 13.9 ms, its reads follow memory order); at (100, 100, 50), where a field
 * fits in the cache, the two orders are within the noise (docs/benchmarks.md). */

/* The source rows [*lo, *hi] (clamped, possibly empty: *lo > *hi) that the bilinear
 * samples of map row j, columns i0..i1-1, can read: the y positions' lattice rows
 * floor(y - 0.5) and one above; a NaN position reads nothing and is left out. */
INLINE void source_rows(__global const float *restrict map, const int j, const int i0,
                        const int i1, const int nx, const int ny, int *lo, int *hi)
{
    float mn = INFINITY, mx = -INFINITY;
    for (int i = i0; i < i1; ++i) {
        const float y = map[2 * (i + nx * j) + 1];
        mn = y < mn ? y : mn; /* a NaN compares false: skipped */
        mx = y > mx ? y : mx;
    }
    float a = mn - 0.5f, b = mx - 0.5f;
    a = a > -1.0f ? a : -1.0f;
    a = a < (float)ny ? a : (float)ny;
    b = b > -1.0f ? b : -1.0f;
    b = b < (float)ny ? b : (float)ny;
    int ia = (int)a;
    ia = a < (float)ia ? ia - 1 : ia; /* floor */
    int ib = (int)b;
    ib = b < (float)ib ? ib - 1 : ib;
    *lo = ia < 0 ? 0 : ia;
    *hi = ib + 1 > ny - 1 ? ny - 1 : ib + 1;
}

INLINE int any_occupied(__global const uchar *restrict occupied, const int k, const int ny,
                        const int lo, const int hi)
{
    for (int y = lo; y <= hi; ++y)
        if (occupied[k * ny + y])
            return 1;
    return 0;
}

/* A row is tested in ROW_SEGMENTS pieces, each with the source rows of its own
 * columns: where a map bends the row, a piece's range is narrower than the row's. */
#define ROW_SEGMENTS 8

/* Row j, slices k0..k1, of wa * warp(field1, map1) + wb * warp(field2, map2), the
 * weights per column (w1, w2: (ny, nx)) or, where w1 is NULL, the constants wa, wb. */
INLINE void warp_blend_row(__global const float *restrict field1, __global const float *restrict map1,
                           __global const uchar *restrict occupied1,
                           __global const float *restrict field2, __global const float *restrict map2,
                           __global const uchar *restrict occupied2,
                           __global const float *restrict w1, __global const float *restrict w2,
                           const float wa, const float wb, const int j, const int nx, const int ny,
                           const int k0, const int k1, __global float *restrict out)
{
    const int seg = (nx + ROW_SEGMENTS - 1) / ROW_SEGMENTS;
    int lo1[ROW_SEGMENTS], hi1[ROW_SEGMENTS], lo2[ROW_SEGMENTS], hi2[ROW_SEGMENTS];
    for (int g = 0; g < ROW_SEGMENTS; ++g) {
        const int i0 = MINF(g * seg, nx), i1 = MINF(i0 + seg, nx);
        source_rows(map1, j, i0, i1, nx, ny, &lo1[g], &hi1[g]);
        source_rows(map2, j, i0, i1, nx, ny, &lo2[g], &hi2[g]);
    }
    const int slice = nx * ny;
    for (int k = k0; k < k1; ++k) {
        const int o = k * slice;
        __global float *restrict row = out + o + nx * j;
        for (int g = 0; g < ROW_SEGMENTS; ++g) {
            const int i0 = MINF(g * seg, nx), i1 = MINF(i0 + seg, nx);
            if (!any_occupied(occupied1, k, ny, lo1[g], hi1[g]) && !any_occupied(occupied2, k, ny, lo2[g], hi2[g])) {
                for (int i = i0; i < i1; ++i)
                    row[i] = 0.0f;
                continue;
            }
            for (int i = i0; i < i1; ++i) {
                const bilinear_t b1 = bilinear_setup(map1, i, j, nx, ny);
                const bilinear_t b2 = bilinear_setup(map2, i, j, nx, ny);
                const float a = bilinear_sample(field1, o, b1);
                const float c = bilinear_sample(field2, o, b2);
                const float ua = w1 ? w1[i + nx * j] : wa;
                const float ub = w1 ? w2[i + nx * j] : wb;
                row[i] = ua * a + ub * c;
            }
        }
    }
}

/* warp_blend in row order with empty rows skipped (see above). */
__kernel void warp_blend_rows(__global const float *restrict field1,
                              __global const float *restrict map1,
                              __global const uchar *restrict occupied1,
                              __global const float *restrict field2,
                              __global const float *restrict map2,
                              __global const uchar *restrict occupied2, const float t,
                              const int nx, const int ny, const int nz, const int kchunk,
                              __global float *restrict out)
{
    const int j = get_global_id(0);
    const int k0 = get_global_id(1) * kchunk;
    if (j >= ny || k0 >= nz)
        return;
    warp_blend_row(field1, map1, occupied1, field2, map2, occupied2, 0, 0, 1.0f - t, t, j, nx, ny, k0,
                   MINF(k0 + kchunk, nz), out);
}

/* warp_blend_weighted in row order with empty rows skipped. */
__kernel void warp_blend_weighted_rows(__global const float *restrict field1,
                                       __global const float *restrict map1,
                                       __global const uchar *restrict occupied1,
                                       __global const float *restrict w1,
                                       __global const float *restrict field2,
                                       __global const float *restrict map2,
                                       __global const uchar *restrict occupied2,
                                       __global const float *restrict w2, const int nx,
                                       const int ny, const int nz, const int kchunk,
                                       __global float *restrict out)
{
    const int j = get_global_id(0);
    const int k0 = get_global_id(1) * kchunk;
    if (j >= ny || k0 >= nz)
        return;
    warp_blend_row(field1, map1, occupied1, field2, map2, occupied2, w1, w2, 0.0f, 0.0f, j, nx, ny, k0,
                   MINF(k0 + kchunk, nz), out);
}

#if VW > 1
/* warp_blend_weighted (and warp_blend, w1 NULL: the constants wa, wb) with VW
 * neighbouring columns of a row a work-item (-DVW, the device's vector width on a CPU:
 * clfluid.cl.launch.device_vector_width), NDRange (ceil(nx / VW), ny, ceil(nz /
 * kchunk)). PoCL's implicit vectorisation left the column kernels scalar on AVX2 Zen
 * (gathers judged dear), so here the lanes are explicit: per lane the same set-up,
 * samples, lerps and blend as warp_blend_column, so the result is bit for bit the
 * scalar kernel's (FP contraction is off). Where the lanes' four corners are the same
 * offsets from consecutive cells, all inside the grid (a smooth map over the grid's
 * inside: most of a tube map), each corner is one unaligned vector load of exactly the
 * values the gathers would read. Lanes past the row's end are clamped onto its last
 * column (computed, not stored). */
#define ANY_LANES(m) (!ALL_LANES((m) == 0))

INLINE realv axis_setup_v(const realv p, const int n, intv *lo, intv *hi, intv *vlo, intv *vhi)
{
    realv c = p - 0.5f;
    c = c > -1.0f ? c : (realv)-1.0f; /* also NaN -> -1 */
    c = MINF(c, (realv)(float)n);
    intv i = TO_INT(c);
    i = c < TO_REAL(i) ? i - 1 : i;  /* floor */
    const realv t = c - TO_REAL(i);
    *vlo = (i >= 0) & (i <= n - 1);
    *vhi = i + 1 <= n - 1;
    *lo = i < 0 ? (intv)0 : (i > n - 1 ? (intv)(n - 1) : i);
    *hi = i + 1 > n - 1 ? (intv)(n - 1) : i + 1;
    return t;
}

typedef struct {
    intv o00, o10, o01, o11;
    intv v00, v10, v01, v11;
    realv tx, ty;
    int whole;       /* the four corners are vectors of consecutive cells, all inside */
} bilinear_v;

INLINE bilinear_v bilinear_setup_v(const __global float *restrict map, const intv i, const int j,
                                   const int nx, const int ny)
{
    bilinear_v b;
    const intv m = 2 * (i + nx * j);
    const realv px = GATHER(map, m), py = GATHER(map, m + 1);
    intv x0, x1, vx0, vx1, y0, y1, vy0, vy1;
    b.tx = axis_setup_v(px, nx, &x0, &x1, &vx0, &vx1);
    b.ty = axis_setup_v(py, ny, &y0, &y1, &vy0, &vy1);
    b.o00 = x0 + nx * y0;
    b.o10 = x1 + nx * y0;
    b.o01 = x0 + nx * y1;
    b.o11 = x1 + nx * y1;
    b.v00 = vx0 & vy0;
    b.v10 = vx1 & vy0;
    b.v01 = vx0 & vy1;
    b.v11 = vx1 & vy1;
    b.whole = ALL_LANES((b.o00 == (intv)(b.o00.s0) + LANES) & (b.o10 - b.o00 == (intv)(b.o10.s0 - b.o00.s0)) &
                        (b.o01 - b.o00 == (intv)(b.o01.s0 - b.o00.s0)) &
                        (b.o11 - b.o00 == (intv)(b.o11.s0 - b.o00.s0)) & b.v00 & b.v10 & b.v01 & b.v11);
    return b;
}

INLINE realv bilinear_sample_v(const __global float *restrict q, const int s, const bilinear_v b)
{
    realv c00, c10, c01, c11;
    if (b.whole) {
        const __global float *p = q + s + b.o00.s0;
        c00 = VLOAD(p);
        c10 = VLOAD(p + (b.o10.s0 - b.o00.s0));
        c01 = VLOAD(p + (b.o01.s0 - b.o00.s0));
        c11 = VLOAD(p + (b.o11.s0 - b.o00.s0));
    } else {
        const realv a00 = GATHER(q, s + b.o00), a10 = GATHER(q, s + b.o10);
        const realv a01 = GATHER(q, s + b.o01), a11 = GATHER(q, s + b.o11);
        c00 = b.v00 ? a00 : (realv)0.0f;
        c10 = b.v10 ? a10 : (realv)0.0f;
        c01 = b.v01 ? a01 : (realv)0.0f;
        c11 = b.v11 ? a11 : (realv)0.0f;
    }
    return LERP(LERP(c00, c10, b.tx), LERP(c01, c11, b.tx), b.ty);
}

__kernel void warp_blend_weighted_vec(__global const float *restrict field1,
                                      __global const float *restrict map1,
                                      __global const float *restrict w1,
                                      __global const float *restrict field2,
                                      __global const float *restrict map2,
                                      __global const float *restrict w2, const float wa, const float wb,
                                      const int nx, const int ny, const int nz, const int kchunk,
                                      __global float *restrict out)
{
    const int i0 = get_global_id(0) * VW, j = get_global_id(1);
    const int k0 = get_global_id(2) * kchunk;
    if (i0 >= nx || j >= ny || k0 >= nz)
        return;
    const int k1 = MINF(k0 + kchunk, nz);
    const intv i = MINF((intv)i0 + LANES, (intv)(nx - 1));
    const int full = i0 + VW <= nx;
    const bilinear_v b1 = bilinear_setup_v(map1, i, j, nx, ny);
    const bilinear_v b2 = bilinear_setup_v(map2, i, j, nx, ny);
    const realv ua = w1 ? GATHER(w1, i + nx * j) : (realv)wa;
    const realv ub = w1 ? GATHER(w2, i + nx * j) : (realv)wb;
    const int slice = nx * ny;
    for (int k = k0; k < k1; ++k) {
        const int o = k * slice;
        const realv a = bilinear_sample_v(field1, o, b1);
        const realv c = bilinear_sample_v(field2, o, b2);
        const realv v = ua * a + ub * c;
        __global float *dst = out + o + i0 + nx * j;
        if (full) {
            VSTORE(dst, v);
        } else {
            for (int l = 0; l < nx - i0; ++l)
                dst[l] = ((const float *)&v)[l];
        }
    }
}
#endif

/* out = (1 - t) a + t b elementwise over n floats; 1D NDRange, contiguous. */
__kernel void blend(__global const float *restrict a, __global const float *restrict b,
                    const float t, const int n, __global float *restrict out)
{
    const int g = get_global_id(0);
    if (g >= n)
        return;
    out[g] = (1.0f - t) * a[g] + t * b[g];
}
