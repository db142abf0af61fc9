/* Advection on the MAC grid: semi-Lagrangian (RK2 back-trace) and MacCormack.
 *
 * Positions are in cell units: cell (i, j, k) has its centre at (i+.5, j+.5, k+.5),
 * u-face i sits at x = i.  Every field lives on a *sample lattice*: an array of
 * (sx, sy, sz) samples whose sample (a, b, c) sits at (a, b, c) + offset, with offset
 *   scalars (.5, .5, .5)   u (0, .5, .5)   v (.5, 0, .5)   w (.5, .5, 0).
 * A position p has lattice coordinate p - offset.
 *
 * Semi-Lagrangian step for a sample at position x (dt_h = dt / h, so dt_h * U is a
 * displacement in cells):
 *     x_mid = x - 0.5 * dt_h * U(x)
 *     x_src = x - dt_h * U(x_mid)
 *     q_new(x) = trilinear(q, x_src)
 * U(p) is the velocity at p, each component interpolated trilinearly on its own
 * lattice.  U(x) at the sample itself only needs the neighbouring faces (2 or 4
 * values per component), so each lattice has its own cheap velocity_at_* below.
 *
 * Clamp-to-edge: a lattice coordinate is clamped to [0, n-1] per axis before it is
 * interpolated, so anything traced outside the domain reads the nearest sample of the
 * lattice (for u that is the boundary face itself, for scalars the boundary cell).
 *
 * MacCormack (Selle et al. 2008), two launches, the program built with
 * -DMACCORMACK_BOUNDS=1:
 *     1. fwd = SL(q, dt) by the plain SL kernel, which with MACCORMACK_BOUNDS also
 *        stores lo, hi = min, max of the 8 samples of q it interpolated at x_src;
 *     2. maccormack_*: back = SL(fwd, -dt) at x, out = clamp(fwd + 0.5*(q - back), lo, hi).
 *   Storing lo/hi (2 contiguous writes + 2 contiguous reads) is cheaper than tracing
 *   x_src a second time (at least 24 gathered velocity reads).
 *
 * Solid cells: built with -DUSE_FLAGS=1, scalar kernels write 0 into cells whose flag
 * is CELL_SOLID (in both MacCormack launches, so the backward step sees them as 0).
 * The flags, lo and hi arguments are always present (dummy buffers when unused), so the
 * signatures do not depend on the defines.
 *
 * Explicit vectors (-DVW=1, 2, 4 or 8, chosen by the host from the device): each
 * work-item advects VW consecutive samples of a row, as realv/intv vectors (float and
 * int when VW is 1).  PoCL's implicit vectorisation of the work-item loop depends on
 * LLVM's cost model, which on a CPU target without fast gathers (AVX2 Zen, where PoCL
 * 3.0 compiles a Zen 4 as znver3) judges the 32 gathers of a sample not worth it and
 * leaves the whole kernel scalar; written as vectors the arithmetic is vector code
 * whatever the target, and the gathers become VW scalar loads each.  Lanes past the
 * end of a row are clamped onto its last sample (computed, not stored), so every read
 * stays inside the arrays; the samples of full vectors are read and written with
 * whole-vector loads and stores.  Every lane does exactly the arithmetic of the scalar code, in the same
 * order, so the result does not depend on VW.
 */

#ifndef USE_FLAGS
#define USE_FLAGS 0
#endif
#ifndef MACCORMACK_BOUNDS
#define MACCORMACK_BOUNDS 0
#endif
/* One axis of a trilinear lookup on a lattice of n >= 2 samples: lattice coordinate c
 * -> lower sample index (returned), step *d to the upper sample and its weight *t.
 * Clamp-to-edge: c is clamped to [0, n-1] first (a NaN becomes 0), after which
 * truncation is floor.  On the last sample *d is 0 (and *t is 0), so every read stays
 * in bounds without a branch. */
INLINE intv axis_corner(realv c, const int n, intv *d, realv *t)
{
    c = MAXF(c, (realv)0.0f);
    c = MINF(c, (realv)(float)(n - 1));
    const intv i = TO_INT(c);
    *t = c - TO_REAL(i);
    *d = i < (intv)(n - 1) ? (intv)1 : (intv)0;
    return i;
}

/* Lower corner index and strides/weights of the 8 samples around lattice coordinate
 * (cx, cy, cz) on a lattice of (sx, sy, sz) samples. */
typedef struct {
    intv base, dx, dy, dz;
    realv tx, ty, tz;
} corner_t;

INLINE corner_t lattice_corner(const realv cx, const realv cy, const realv cz,
                               const int sx, const int sy, const int sz)
{
    corner_t r;
    intv d;
    const intv i = axis_corner(cx, sx, &r.dx, &r.tx);
    const intv j = axis_corner(cy, sy, &d, &r.ty);
    r.dy = d * sx;
    const intv k = axis_corner(cz, sz, &d, &r.tz);
    r.dz = d * (sx * sy);
    r.base = IDX3(i, j, k, sx, sy);
    return r;
}

/* The 8 gathers of a trilinear sample; neighbouring lanes read neighbouring addresses
 * as long as the flow is smooth, so the gathers stay within few cache lines.
 * Contiguous fast path (VW > 1): where the lanes' corners are consecutive samples of
 * one row (base = base.s0 + lane) with the same steps dx, dy, dz on every lane (true
 * wherever the back-traced positions of neighbouring samples stay in neighbouring
 * cells, most of a smooth flow), each of the 8 corner vectors is one unaligned vector
 * load of exactly the addresses the gathers would read: the same values, so the same
 * result bit for bit, at a fraction of the instructions (a gather is VW scalar loads
 * and VW - 1 inserts on a CPU). */
#if VW > 1
#define CONTIGUOUS(r) (ALL_LANES(((r).base == (intv)((r).base.s0) + LANES) & ((r).dx == (intv)((r).dx.s0)) & \
                                 ((r).dy == (intv)((r).dy.s0)) & ((r).dz == (intv)((r).dz.s0))))
#define LOAD8(q, r)                                                                 \
    realv c000, c100, c010, c110, c001, c101, c011, c111;                           \
    if (CONTIGUOUS(r)) {                                                            \
        const __global float *p_ = (q) + (r).base.s0;                               \
        const int dx_ = (r).dx.s0, dy_ = (r).dy.s0, dz_ = (r).dz.s0;                \
        c000 = VLOAD(p_); c100 = VLOAD(p_ + dx_);                                   \
        c010 = VLOAD(p_ + dy_); c110 = VLOAD(p_ + dy_ + dx_);                       \
        c001 = VLOAD(p_ + dz_); c101 = VLOAD(p_ + dz_ + dx_);                       \
        c011 = VLOAD(p_ + dz_ + dy_); c111 = VLOAD(p_ + dz_ + dy_ + dx_);           \
    } else {                                                                        \
        const intv b_ = (r).base;                                                   \
        c000 = GATHER(q, b_); c100 = GATHER(q, b_ + (r).dx);                        \
        c010 = GATHER(q, b_ + (r).dy); c110 = GATHER(q, b_ + (r).dy + (r).dx);      \
        c001 = GATHER(q, b_ + (r).dz); c101 = GATHER(q, b_ + (r).dz + (r).dx);      \
        c011 = GATHER(q, b_ + (r).dz + (r).dy);                                     \
        c111 = GATHER(q, b_ + (r).dz + (r).dy + (r).dx);                            \
    }
#else
#define LOAD8(q, r)                                                                 \
    const intv b_ = (r).base;                                                       \
    const realv c000 = GATHER(q, b_), c100 = GATHER(q, b_ + (r).dx);                \
    const realv c010 = GATHER(q, b_ + (r).dy), c110 = GATHER(q, b_ + (r).dy + (r).dx); \
    const realv c001 = GATHER(q, b_ + (r).dz), c101 = GATHER(q, b_ + (r).dz + (r).dx); \
    const realv c011 = GATHER(q, b_ + (r).dz + (r).dy);                             \
    const realv c111 = GATHER(q, b_ + (r).dz + (r).dy + (r).dx)
#endif

#define TRILERP(r)                                                                  \
    LERP(LERP(LERP(c000, c100, (r).tx), LERP(c010, c110, (r).tx), (r).ty),          \
         LERP(LERP(c001, c101, (r).tx), LERP(c011, c111, (r).tx), (r).ty), (r).tz)

INLINE realv trilinear(const __global float *restrict q, const corner_t r)
{
    LOAD8(q, r);
    return TRILERP(r);
}

/* trilinear() that also returns the min and max of the 8 samples it read (MacCormack
 * limiter). */
INLINE realv trilinear_minmax(const __global float *restrict q, const corner_t r,
                              realv *lo, realv *hi)
{
    LOAD8(q, r);
    realv m = c000, M = c000;
    m = MINF(m, c100); m = MINF(m, c010); m = MINF(m, c110);
    m = MINF(m, c001); m = MINF(m, c101); m = MINF(m, c011); m = MINF(m, c111);
    M = MAXF(M, c100); M = MAXF(M, c010); M = MAXF(M, c110);
    M = MAXF(M, c001); M = MAXF(M, c101); M = MAXF(M, c011); M = MAXF(M, c111);
    *lo = m;
    *hi = M;
    return TRILERP(r);
}

#define VEL_ARGS const __global float *restrict u, const __global float *restrict v, \
                 const __global float *restrict w, const int nx, const int ny, const int nz
#define VEL_PASS u, v, w, nx, ny, nz

/* Velocity at arbitrary positions (px, py, pz) in cell units: each component on its
 * own lattice (u at (i, j+.5, k+.5), v at (i+.5, j, k+.5), w at (i+.5, j+.5, k));
 * 3 x 8 gathers. */
INLINE void velocity_at(VEL_ARGS, const realv px, const realv py, const realv pz,
                        realv *vx, realv *vy, realv *vz)
{
    /* Each axis has two lattice coordinates among the three lattices: the component's
     * own (p, on n + 1 samples) and the others' (p - 0.5, on n); each is clamped and
     * split once here, not once per lattice: the same corners lattice_corner gives. */
    corner_t cu, cv, cw;
    intv d;
    const intv iu = axis_corner(px, nx + 1, &cu.dx, &cu.tx);
    const intv ic = axis_corner(px - 0.5f, nx, &cv.dx, &cv.tx);
    cw.dx = cv.dx;
    cw.tx = cv.tx;
    const intv jv = axis_corner(py, ny + 1, &d, &cv.ty);
    cv.dy = d * nx;
    const intv jc = axis_corner(py - 0.5f, ny, &d, &cu.ty);
    cu.dy = d * (nx + 1);
    cw.dy = d * nx;
    cw.ty = cu.ty;
    const intv kw = axis_corner(pz, nz + 1, &d, &cw.tz);
    cw.dz = d * (nx * ny);
    const intv kc = axis_corner(pz - 0.5f, nz, &d, &cu.tz);
    cu.dz = d * ((nx + 1) * ny);
    cv.dz = d * (nx * (ny + 1));
    cv.tz = cu.tz;
    cu.base = IDX3(iu, jc, kc, nx + 1, ny);
    cv.base = IDX3(ic, jv, kc, nx, ny + 1);
    cw.base = IDX3(ic, jc, kw, nx, ny);
    *vx = trilinear(u, cu);
    *vy = trilinear(v, cv);
    *vz = trilinear(w, cw);
}

/* The velocity at a sample of a lattice only needs the faces next to it (2 or 4 values
 * per component instead of 8): the weights are exactly 0.5 or 0, and the sums below
 * are in the order trilinear() would take them.  i is the lanes' sample column, j and
 * k (the row) are uniform over a work-item. */

/* mean of q[b + a0], q[b + a1], q[b + db + a0], q[b + db + a1], first axis first; the
 * indices a0, a1 consecutive over the lanes (LOADC) */
#define MEAN4(q, a0, a1, b, db) \
    LERP(LERP(LOADC(q, (b) + (a0)), LOADC(q, (b) + (a1)), 0.5f), \
         LERP(LOADC(q, (b) + (db) + (a0)), LOADC(q, (b) + (db) + (a1)), 0.5f), 0.5f)

/* centre of cell (i, j, k) */
#define VEL_AT_CELL(ux, uy, uz)                                                     \
    do {                                                                            \
        const intv iu = IDX3(i, j, k, nx + 1, ny);                                  \
        const intv iv = IDX3(i, j, k, nx, ny + 1);                                  \
        const intv iw = IDX3(i, j, k, nx, ny);                                      \
        ux = LERP(LOADC(u, iu), LOADC(u, iu + 1), 0.5f);                            \
        uy = LERP(LOADC(v, iv), LOADC(v, iv + nx), 0.5f);                           \
        uz = LERP(LOADC(w, iw), LOADC(w, iw + nx * ny), 0.5f);                      \
    } while (0)

/* u-face (i, j, k) at (i, j+.5, k+.5): u is stored there; v and w average the cells
 * i-1 and i, clamped to the domain on the boundary faces i = 0 and i = nx
 * (clamp-to-edge, as trilinear() would do). Where no lane is clamped (faces 1 .. nx-1,
 * all but the first and last work-item of a row) the columns i-1 and i are whole
 * vectors from i0 - 1 and i0: the values the gathers of the clamped columns read. */
#if VW > 1
#define UFACE_COL(q, b, a, o) (unclamped ? VLOAD((q) + (b) + i0 + (o)) : GATHER(q, (b) + (a)))
#else
#define UFACE_COL(q, b, a, o) GATHER(q, (b) + (a))
#endif
#define VEL_AT_UFACE(ux, uy, uz)                                                    \
    do {                                                                            \
        const intv a0 = MAXF(i - 1, (intv)0), a1 = MINF(i, (intv)(nx - 1));         \
        const bool unclamped = i0 >= 1 && i0 + VW <= nx;                            \
        const int bv = IDX3(0, j, k, nx, ny + 1), bw = IDX3(0, j, k, nx, ny);       \
        ux = LOADC(u, IDX3(i, j, k, nx + 1, ny));                                   \
        uy = LERP(LERP(UFACE_COL(v, bv, a0, -1), UFACE_COL(v, bv, a1, 0), 0.5f),    \
                  LERP(UFACE_COL(v, bv + nx, a0, -1), UFACE_COL(v, bv + nx, a1, 0), 0.5f), 0.5f); \
        uz = LERP(LERP(UFACE_COL(w, bw, a0, -1), UFACE_COL(w, bw, a1, 0), 0.5f),    \
                  LERP(UFACE_COL(w, bw + nx * ny, a0, -1), UFACE_COL(w, bw + nx * ny, a1, 0), 0.5f), \
                  0.5f);                                                            \
        (void)unclamped;                                                            \
    } while (0)

/* v-face (i, j, k) at (i+.5, j, k+.5): cells j-1 and j clamped */
#define VEL_AT_VFACE(ux, uy, uz)                                                    \
    do {                                                                            \
        const int b0 = j > 0 ? j - 1 : 0, b1 = j < ny ? j : ny - 1;                 \
        ux = MEAN4(u, i, i + 1, IDX3(0, b0, k, nx + 1, ny), (b1 - b0) * (nx + 1));  \
        uy = LOADC(v, IDX3(i, j, k, nx, ny + 1));                                   \
        /* w: x exact (column i), y between rows b0, b1, then z between faces k, k+1 */ \
        uz = MEAN4(w, IDX3(i, b0, 0, nx, ny), IDX3(i, b1, 0, nx, ny), k * nx * ny, nx * ny); \
    } while (0)

/* w-face (i, j, k) at (i+.5, j+.5, k): cells k-1 and k clamped */
#define VEL_AT_WFACE(ux, uy, uz)                                                    \
    do {                                                                            \
        const int c0 = k > 0 ? k - 1 : 0, c1 = k < nz ? k : nz - 1;                 \
        const int su = (nx + 1) * ny, sv = nx * (ny + 1);                           \
        /* u: x between faces i, i+1, y exact, z between slices c0, c1 */           \
        ux = MEAN4(u, i, i + 1, IDX3(0, j, c0, nx + 1, ny), (c1 - c0) * su);        \
        /* v: x exact, y between faces j, j+1, z between slices c0, c1 */           \
        uy = MEAN4(v, IDX3(i, j, c0, nx, ny + 1), IDX3(i, j + 1, c0, nx, ny + 1), 0, \
                   (c1 - c0) * sv);                                                 \
        uz = LOADC(w, IDX3(i, j, k, nx, ny));                                       \
    } while (0)

/* RK2 (midpoint) back-trace of (x, y, z) over dt_h = dt/h, given the velocity
 * (ux, uy, uz) at the start point: departure point (*px, *py, *pz). */
INLINE void backtrace(VEL_ARGS, const realv x, const realv y, const realv z,
                      const realv ux, const realv uy, const realv uz, const float dt_h,
                      realv *px, realv *py, realv *pz)
{
    const float hdt = 0.5f * dt_h;
    realv mx, my, mz;
    velocity_at(VEL_PASS, x - hdt * ux, y - hdt * uy, z - hdt * uz, &mx, &my, &mz);
    *px = x - dt_h * mx;
    *py = y - dt_h * my;
    *pz = z - dt_h * mz;
}

/* ---------------------------------------------------------------- semi-Lagrangian */

/* Common start of every kernel: NDRange (ceil(SX / VW), SY, SZ) over a lattice of
 * (SX, SY, SZ) samples; the work-item's lanes i (clamped onto the row), its row j, k,
 * the sample indices idx, whether its lanes are all inside the row (full) and how many
 * are (nlanes), the sample positions (x, y, z) and the velocity (ux, uy, uz) there. */
#define POSITIONS(OFFX, OFFY, OFFZ, SX, SY)                                         \
    const int i0 = get_global_id(0) * VW, j = get_global_id(1), k = get_global_id(2); \
    if (i0 >= (SX)) return; /* padding work-items */                                \
    const int nlanes = (SX) - i0 < VW ? (SX) - i0 : VW;                             \
    const bool full = nlanes == VW;                                                 \
    const intv i = MINF((intv)i0 + LANES, (intv)((SX) - 1));                        \
    const intv idx = IDX3(i, j, k, SX, SY);                                         \
    const realv x = TO_REAL(i) + (OFFX);                                            \
    const realv y = (realv)((float)j + (OFFY)), z = (realv)((float)k + (OFFZ));     \
    (void)full; (void)nlanes
#define PROLOGUE(VEL_AT, OFFX, OFFY, OFFZ, SX, SY)                                  \
    POSITIONS(OFFX, OFFY, OFFZ, SX, SY);                                            \
    realv ux, uy, uz;                                                               \
    VEL_AT(ux, uy, uz)

#define SCALAR_PROLOGUE PROLOGUE(VEL_AT_CELL, 0.5f, 0.5f, 0.5f, nx, ny)

/* Lattice corner of the departure point over dt of the sample at (x, y, z); the
 * lattice coordinate is the position minus the lattice offset. */
#define DEPARTURE_CORNER(name, dt, offx, offy, offz, SX, SY, SZ)                    \
    corner_t name;                                                                  \
    {                                                                               \
        realv px, py, pz;                                                           \
        backtrace(VEL_PASS, x, y, z, ux, uy, uz, (dt), &px, &py, &pz);              \
        name = lattice_corner(px - (offx), py - (offy), pz - (offz), SX, SY, SZ);   \
    }

#if USE_FLAGS
#define SOLID_MASK (GATHER_INT(flags, idx) == (intv)CELL_SOLID)
#else
#define SOLID_MASK ((intv)0)
#endif
#define UNLESS_SOLID(a) (solid ? (realv)0.0f : (a))

/* res = trilinear sample of q at corner r; with MACCORMACK_BOUNDS also store the range
 * of the 8 samples into lo[idx], hi[idx] for the correction launch. */
#if MACCORMACK_BOUNDS
#define SAMPLE_FWD(res, q, r, lo, hi)                                               \
    realv res;                                                                      \
    {                                                                               \
        realv lo_, hi_;                                                             \
        res = trilinear_minmax(q, r, &lo_, &hi_);                                   \
        STORE(lo, idx, lo_);                                                        \
        STORE(hi, idx, hi_);                                                        \
    }
#else
#define SAMPLE_FWD(res, q, r, lo, hi) const realv res = trilinear(q, r)
#endif

#define OUT_ARG(name) __global float *restrict name

/* One cell-centred scalar.  NDRange (ceil(nx / VW), ny, nz). */
__kernel void advect_scalar(const __global float *restrict q,
                            VEL_ARGS,
                            OUT_ARG(out), OUT_ARG(lo), OUT_ARG(hi),
                            const __global uchar *restrict flags,
                            const float dt_h)
{
    SCALAR_PROLOGUE;
    DEPARTURE_CORNER(r, dt_h, 0.5f, 0.5f, 0.5f, nx, ny, nz);
    SAMPLE_FWD(a, q, r, lo, hi);
    const intv solid = SOLID_MASK;
    STORE(out, idx, UNLESS_SOLID(a));
}

/* Two cell-centred scalars (density and temperature) along one back-trace: the 30
 * velocity reads of the trace and the corner arithmetic are shared.
 * NDRange (ceil(nx / VW), ny, nz). */
__kernel void advect_scalars2(const __global float *restrict q1,
                              const __global float *restrict q2,
                              VEL_ARGS,
                              OUT_ARG(out1), OUT_ARG(lo1), OUT_ARG(hi1),
                              OUT_ARG(out2), OUT_ARG(lo2), OUT_ARG(hi2),
                              const __global uchar *restrict flags,
                              const float dt_h)
{
    SCALAR_PROLOGUE;
    DEPARTURE_CORNER(r, dt_h, 0.5f, 0.5f, 0.5f, nx, ny, nz);
    SAMPLE_FWD(a, q1, r, lo1, hi1);
    SAMPLE_FWD(b, q2, r, lo2, hi2);
    const intv solid = SOLID_MASK;
    STORE(out1, idx, UNLESS_SOLID(a));
    STORE(out2, idx, UNLESS_SOLID(b));
}

/* Self-advection of one velocity component at its own faces; all three kernels read
 * the old u, v, w, so the outputs must be separate arrays.  NDRange over the
 * component's shape: (ceil((nx+1) / VW), ny, nz), (ceil(nx / VW), ny+1, nz),
 * (ceil(nx / VW), ny, nz+1). */
#define ADVECT_FACE(NAME, VEL_AT, OFFX, OFFY, OFFZ, SX, SY, SZ, FIELD)              \
__kernel void NAME(VEL_ARGS, OUT_ARG(out), OUT_ARG(lo), OUT_ARG(hi),               \
                   const float dt_h)                                                \
{                                                                                   \
    PROLOGUE(VEL_AT, OFFX, OFFY, OFFZ, SX, SY);                                     \
    DEPARTURE_CORNER(r, dt_h, OFFX, OFFY, OFFZ, SX, SY, SZ);                        \
    SAMPLE_FWD(a, FIELD, r, lo, hi);                                                \
    STORE(out, idx, a);                                                             \
}

ADVECT_FACE(advect_u, VEL_AT_UFACE, 0.0f, 0.5f, 0.5f, nx + 1, ny, nz, u)
ADVECT_FACE(advect_v, VEL_AT_VFACE, 0.5f, 0.0f, 0.5f, nx, ny + 1, nz, v)
ADVECT_FACE(advect_w, VEL_AT_WFACE, 0.5f, 0.5f, 0.0f, nx, ny, nz + 1, w)

/* ------------------------------------------------ velocity faces traced by the cells */

/* velocity_trace "cells" (semi-Lagrangian only). The RK2 trace's costly part is the
 * velocity at the midpoint: 24 gathered reads on three lattices per sample. Traced per
 * face, the 3 velocity lattices and the cells make 4 such traces per cell; here only the
 * cells trace it,
 *     M_c = U(x_c - 0.5 dt_h U(x_c))                  (the scalars' own midpoint velocity)
 * and a face takes as its midpoint velocity the mean of M over the two cells it
 * separates (the one cell inside on a domain face, clamp-to-edge):
 *     x_src = x_f - dt_h * (M_lo + M_hi) / 2,        q_new(x_f) = trilinear(q, x_src)
 * The mean differs from U at the face's own midpoint by O(h^2) in a smooth flow, so the
 * trace stays second order; it reads 6 values of the cells' rows instead of gathering 24.
 * The scalars keep their own trace bit for bit: advect_scalars2_mid is advect_scalars2
 * storing M as well; midpoint_velocity stores M alone (advecting the velocity without the
 * scalars). */
#define MID_ARGS const __global float *restrict mid_x, const __global float *restrict mid_y, \
                 const __global float *restrict mid_z

/* M of the work-item's cells, (mx, my, mz), also stored into out_x, out_y, out_z */
#define CELL_MIDPOINT_STORED(dt)                                                    \
    realv mx, my, mz;                                                               \
    {                                                                               \
        const float hdt_ = 0.5f * (dt);                                             \
        velocity_at(VEL_PASS, x - hdt_ * ux, y - hdt_ * uy, z - hdt_ * uz, &mx, &my, &mz); \
    }                                                                               \
    STORE(out_x, idx, mx);                                                          \
    STORE(out_y, idx, my);                                                          \
    STORE(out_z, idx, mz)

/* Lattice corner of the departure point x - dt_h M of the samples at (x, y, z), given
 * their midpoint velocity M = (mx, my, mz): backtrace()'s last step, in its order. */
#define DEPARTURE_CORNER_VIA(mx, my, mz, dt, offx, offy, offz, SX, SY, SZ)          \
    lattice_corner(x - (dt) * (mx) - (offx), y - (dt) * (my) - (offy),              \
                   z - (dt) * (mz) - (offz), SX, SY, SZ)

/* NDRange (ceil(nx / VW), ny, nz). */
__kernel void midpoint_velocity(VEL_ARGS, OUT_ARG(out_x), OUT_ARG(out_y), OUT_ARG(out_z),
                                const float dt_h)
{
    SCALAR_PROLOGUE;
    CELL_MIDPOINT_STORED(dt_h);
}

/* advect_scalars2 (the same arithmetic, so the same bits) that also stores M.
 * NDRange (ceil(nx / VW), ny, nz). */
__kernel void advect_scalars2_mid(const __global float *restrict q1,
                                  const __global float *restrict q2,
                                  VEL_ARGS,
                                  OUT_ARG(out1), OUT_ARG(out2),
                                  OUT_ARG(out_x), OUT_ARG(out_y), OUT_ARG(out_z),
                                  const __global uchar *restrict flags,
                                  const float dt_h)
{
    SCALAR_PROLOGUE;
    CELL_MIDPOINT_STORED(dt_h);
    const corner_t r = DEPARTURE_CORNER_VIA(mx, my, mz, dt_h, 0.5f, 0.5f, 0.5f, nx, ny, nz);
    const realv a = trilinear(q1, r), b = trilinear(q2, r);
    const intv solid = SOLID_MASK;
    STORE(out1, idx, UNLESS_SOLID(a));
    STORE(out2, idx, UNLESS_SOLID(b));
}

/* The mean of M over a face's two cells; the cells' rows are read like the velocity in
 * VEL_AT_UFACE (columns i-1 and i) and VEL_AT_VFACE / VEL_AT_WFACE (rows j-1 and j,
 * slices k-1 and k), clamped to the domain. */
#define MEAN_COLS(q, bc) LERP(UFACE_COL(q, bc, a0, -1), UFACE_COL(q, bc, a1, 0), 0.5f)
#define MID_AT_UFACE(mx, my, mz)                                                    \
    do {                                                                            \
        const intv a0 = MAXF(i - 1, (intv)0), a1 = MINF(i, (intv)(nx - 1));         \
        const bool unclamped = i0 >= 1 && i0 + VW <= nx;                            \
        const int bc = IDX3(0, j, k, nx, ny);                                       \
        mx = MEAN_COLS(mid_x, bc);                                                  \
        my = MEAN_COLS(mid_y, bc);                                                  \
        mz = MEAN_COLS(mid_z, bc);                                                  \
        (void)unclamped;                                                            \
    } while (0)
/* (mx, my, mz) = the mean of M over the cells c0 and c1 (index vectors of the
 * work-item's lanes) */
#define MEAN_OVER(mx, my, mz, c0, c1)                                               \
    do {                                                                            \
        mx = LERP(LOADC(mid_x, c0), LOADC(mid_x, c1), 0.5f);                        \
        my = LERP(LOADC(mid_y, c0), LOADC(mid_y, c1), 0.5f);                        \
        mz = LERP(LOADC(mid_z, c0), LOADC(mid_z, c1), 0.5f);                        \
    } while (0)
/* v-face (i, j, k): rows j-1 and j; w-face (i, j, k): slices k-1 and k */
#define MID_AT_VFACE(mx, my, mz)                                                    \
    MEAN_OVER(mx, my, mz, IDX3(i, j > 0 ? j - 1 : 0, k, nx, ny), IDX3(i, j < ny ? j : ny - 1, k, nx, ny))
#define MID_AT_WFACE(mx, my, mz)                                                    \
    MEAN_OVER(mx, my, mz, IDX3(i, j, k > 0 ? k - 1 : 0, nx, ny), IDX3(i, j, k < nz ? k : nz - 1, nx, ny))

/* One component at its faces, FIELD the old component; NDRange as for ADVECT_FACE. */
#define ADVECT_FACE_CELLS(NAME, MID_AT, OFFX, OFFY, OFFZ, SX, SY, SZ, FIELD)        \
__kernel void NAME(VEL_ARGS, MID_ARGS, OUT_ARG(out), const float dt_h)              \
{                                                                                   \
    POSITIONS(OFFX, OFFY, OFFZ, SX, SY);                                            \
    realv mx, my, mz;                                                               \
    MID_AT(mx, my, mz);                                                             \
    const corner_t r = DEPARTURE_CORNER_VIA(mx, my, mz, dt_h, OFFX, OFFY, OFFZ, SX, SY, SZ); \
    STORE(out, idx, trilinear(FIELD, r));                                           \
}

ADVECT_FACE_CELLS(advect_u_cells, MID_AT_UFACE, 0.0f, 0.5f, 0.5f, nx + 1, ny, nz, u)
ADVECT_FACE_CELLS(advect_v_cells, MID_AT_VFACE, 0.5f, 0.0f, 0.5f, nx, ny + 1, nz, v)
ADVECT_FACE_CELLS(advect_w_cells, MID_AT_WFACE, 0.5f, 0.5f, 0.0f, nx, ny, nz + 1, w)

/* ---------------------------------------------------------------------- MacCormack */

/* Correction launch, given q, fwd = SL(q, dt) and the bounds lo, hi from the forward
 * launch (all on the same lattice, read at idx):
 *     out = clamp(fwd + 0.5 * (q - SL(fwd, -dt)), lo, hi)
 * The backward sample of fwd is the only gathered read besides the trace. */
#define IN_ARG(name) const __global float *restrict name
#define CORRECT(q, fwd, lo, hi, r) \
    MINF(MAXF(LOADC(fwd, idx) + 0.5f * (LOADC(q, idx) - trilinear(fwd, r)), LOADC(lo, idx)), \
         LOADC(hi, idx))

/* NDRange (ceil(nx / VW), ny, nz). */
__kernel void maccormack_scalar(IN_ARG(q), IN_ARG(fwd), IN_ARG(lo), IN_ARG(hi),
                                VEL_ARGS,
                                OUT_ARG(out),
                                const __global uchar *restrict flags,
                                const float dt_h)
{
    SCALAR_PROLOGUE;
    DEPARTURE_CORNER(rb, -dt_h, 0.5f, 0.5f, 0.5f, nx, ny, nz);
    const realv a = CORRECT(q, fwd, lo, hi, rb);
    const intv solid = SOLID_MASK;
    STORE(out, idx, UNLESS_SOLID(a));
}

/* Two scalars sharing the backward trace.  NDRange (ceil(nx / VW), ny, nz). */
__kernel void maccormack_scalars2(IN_ARG(q1), IN_ARG(fwd1), IN_ARG(lo1), IN_ARG(hi1),
                                  IN_ARG(q2), IN_ARG(fwd2), IN_ARG(lo2), IN_ARG(hi2),
                                  VEL_ARGS,
                                  OUT_ARG(out1), OUT_ARG(out2),
                                  const __global uchar *restrict flags,
                                  const float dt_h)
{
    SCALAR_PROLOGUE;
    DEPARTURE_CORNER(rb, -dt_h, 0.5f, 0.5f, 0.5f, nx, ny, nz);
    const realv a = CORRECT(q1, fwd1, lo1, hi1, rb);
    const realv b = CORRECT(q2, fwd2, lo2, hi2, rb);
    const intv solid = SOLID_MASK;
    STORE(out1, idx, UNLESS_SOLID(a));
    STORE(out2, idx, UNLESS_SOLID(b));
}

/* Velocity components: FIELD is the old component (q of the formula). */
#define MACCORMACK_FACE(NAME, VEL_AT, OFFX, OFFY, OFFZ, SX, SY, SZ, FIELD)          \
__kernel void NAME(VEL_ARGS, IN_ARG(fwd), IN_ARG(lo), IN_ARG(hi), OUT_ARG(out),    \
                   const float dt_h)                                                \
{                                                                                   \
    PROLOGUE(VEL_AT, OFFX, OFFY, OFFZ, SX, SY);                                     \
    DEPARTURE_CORNER(rb, -dt_h, OFFX, OFFY, OFFZ, SX, SY, SZ);                      \
    STORE(out, idx, CORRECT(FIELD, fwd, lo, hi, rb));                               \
}

MACCORMACK_FACE(maccormack_u, VEL_AT_UFACE, 0.0f, 0.5f, 0.5f, nx + 1, ny, nz, u)
MACCORMACK_FACE(maccormack_v, VEL_AT_VFACE, 0.5f, 0.0f, 0.5f, nx, ny + 1, nz, v)
MACCORMACK_FACE(maccormack_w, VEL_AT_WFACE, 0.5f, 0.5f, 0.0f, nx, ny, nz + 1, w)
