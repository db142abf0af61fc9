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
 * Memory access: work-item dimension 0 is x, the contiguous axis, so the 8 gathers of a
 * trilinear sample of neighbouring work-items hit neighbouring addresses whenever the
 * flow is smooth; reads at the sample itself (U(x), q, fwd, lo, hi) are contiguous.
 * The cost is dominated by the gathers: 32 per RK2 sample (24 for U(x_mid), 8 for q),
 * each 8-lane vgatherdps about 5 cycles, i.e. bound by the 8 load uops it issues; at
 * (100, 100, 50) they are over half of the loop's time.  The sampler is branch-free
 * (compare-and-select only) so PoCL can vectorise the work-group loop across x.
 * Tried and dropped: reading the x-neighbours c0/c1 of a trilinear sample as one
 * 64-bit load (half the load uops) makes i64 the widest type in the loop, so LLVM
 * vectorises 4 wide instead of 8 (no faster overall), and the SLP vectorizer packs
 * the two halves into <2 x float>, which stops the loop vectorizer altogether.
 * Sharing the per-axis corner arithmetic of the three staggered lattices in U(x_mid)
 * (each axis has only the two lattice coordinates p and p - 0.5) needs no code:
 * LLVM already merges the identical inlined expressions.
 */

#ifndef USE_FLAGS
#define USE_FLAGS 0
#endif
#ifndef MACCORMACK_BOUNDS
#define MACCORMACK_BOUNDS 0
#endif

/* Vectorisation on PoCL: PoCL runs a work-group as a loop over work-items and lets
 * LLVM's loop vectorizer widen it along x.  Any call left in that loop stops it, and
 * this PoCL build calls the builtins fmin/fmax/floor/min out of line and does not
 * inline large helpers by itself.  Hence: every helper is always_inline, clamps are
 * plain comparisons (selects), floor is a truncation after clamping to >= 0, and the
 * math is scalar per axis (the loop vectorizer widens scalar code across work-items;
 * float3 code would stay 3-wide). */


/* One axis of a trilinear lookup on a lattice of n >= 2 samples: lattice coordinate c
 * -> lower sample index (returned), step *d to the upper sample and its weight *t.
 * Clamp-to-edge: c is clamped to [0, n-1] first (a NaN becomes 0), after which
 * truncation is floor.  On the last sample *d is 0 (and *t is 0), so every read stays
 * in bounds without a branch. */
INLINE int axis_corner(float c, const int n, int *d, float *t)
{
    c = MAXF(c, 0.0f);
    c = MINF(c, (float)(n - 1));
    const int i = (int)c;
    *t = c - (float)i;
    *d = i < n - 1 ? 1 : 0;
    return i;
}

/* Lower corner index and strides/weights of the 8 samples around lattice coordinate
 * (cx, cy, cz) on a lattice of (sx, sy, sz) samples. */
typedef struct {
    int base, dx, dy, dz;
    float tx, ty, tz;
} corner_t;

INLINE corner_t lattice_corner(const float cx, const float cy, const float cz,
                               const int sx, const int sy, const int sz)
{
    corner_t r;
    int d;
    const int i = axis_corner(cx, sx, &r.dx, &r.tx);
    const int j = axis_corner(cy, sy, &d, &r.ty);
    r.dy = d * sx;
    const int k = axis_corner(cz, sz, &d, &r.tz);
    r.dz = d * sx * sy;
    r.base = IDX3(i, j, k, sx, sy);
    return r;
}

/* The 8 gathers of a trilinear sample; neighbouring work-items read neighbouring
 * addresses as long as the flow is smooth, so the gathers stay within few cache lines.
 * Every read is q[int index], the array pointer uniform across work-items: the
 * vectorised gather is then vgatherdps with 32-bit indices off one base register.
 * Indexing a per-work-item pointer instead (p = q + base; p[dx]) made LLVM build a
 * vector of 64-bit addresses for every gather (sign-extend, shift, add: 3 extra vector
 * ops per gather, and vgatherqps, 4 lanes per register); about 5% of advect_velocity. */
#define LOAD8(q, r)                                                                 \
    const int b_ = (r).base;                                                        \
    const float c000 = (q)[b_], c100 = (q)[b_ + (r).dx];                            \
    const float c010 = (q)[b_ + (r).dy], c110 = (q)[b_ + (r).dy + (r).dx];          \
    const float c001 = (q)[b_ + (r).dz], c101 = (q)[b_ + (r).dz + (r).dx];          \
    const float c011 = (q)[b_ + (r).dz + (r).dy], c111 = (q)[b_ + (r).dz + (r).dy + (r).dx]

#define TRILERP(r)                                                                  \
    LERP(LERP(LERP(c000, c100, (r).tx), LERP(c010, c110, (r).tx), (r).ty),          \
         LERP(LERP(c001, c101, (r).tx), LERP(c011, c111, (r).tx), (r).ty), (r).tz)

INLINE float trilinear(const __global float *restrict q, const corner_t r)
{
    LOAD8(q, r);
    return TRILERP(r);
}

/* trilinear() that also returns the min and max of the 8 samples it read (MacCormack
 * limiter). */
INLINE float trilinear_minmax(const __global float *restrict q, const corner_t r,
                              float *lo, float *hi)
{
    LOAD8(q, r);
    /* linear chains, not trees: the SLP vectorizer would pack the independent
     * branches of a tree into 2-wide vectors, and vector types inside the work-item
     * loop stop PoCL's loop vectorizer */
    float m = c000, M = c000;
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

/* Velocity at an arbitrary position (px, py, pz) in cell units: each component on its
 * own lattice (u at (i, j+.5, k+.5), v at (i+.5, j, k+.5), w at (i+.5, j+.5, k));
 * 3 x 8 gathers. */
INLINE void velocity_at(VEL_ARGS, const float px, const float py, const float pz,
                        float *vx, float *vy, float *vz)
{
    *vx = trilinear(u, lattice_corner(px, py - 0.5f, pz - 0.5f, nx + 1, ny, nz));
    *vy = trilinear(v, lattice_corner(px - 0.5f, py, pz - 0.5f, nx, ny + 1, nz));
    *vz = trilinear(w, lattice_corner(px - 0.5f, py - 0.5f, pz, nx, ny, nz + 1));
}

/* The velocity at a sample of a lattice only needs the faces next to it (2 or 4 per
 * component instead of 8): the weights are exactly 0.5 or 0, and the sums below are
 * in the order trilinear() would take them. */

/* centre of cell (i, j, k) */
INLINE void velocity_at_cell(VEL_ARGS, const int i, const int j, const int k,
                             float *vx, float *vy, float *vz)
{
    const int iu = IDX3(i, j, k, nx + 1, ny);
    const int iv = IDX3(i, j, k, nx, ny + 1);
    const int iw = IDX3(i, j, k, nx, ny);
    *vx = LERP(u[iu], u[iu + 1], 0.5f);
    *vy = LERP(v[iv], v[iv + nx], 0.5f);
    *vz = LERP(w[iw], w[iw + nx * ny], 0.5f);
}

/* mean of q[b + a0], q[b + a1], q[b + db + a0], q[b + db + a1], first axis first */
#define MEAN4(q, a0, a1, b, db) \
    LERP(LERP((q)[(b) + (a0)], (q)[(b) + (a1)], 0.5f), \
         LERP((q)[(b) + (db) + (a0)], (q)[(b) + (db) + (a1)], 0.5f), 0.5f)

/* MEAN4(q, a0, a1, b, db) for the cells a0 = max(i-1, 0), a1 = min(i, nx-1) next to
 * u-face i, without gathers: a clamped index (max/min of i) is not affine in the
 * work-item id, so reading q[b + a0] made LLVM gather.  Instead each row is read as
 * q[b + i - 1] (only where i > 0) and q[b + i] (only where i < nx): both indices are
 * i plus a uniform offset, so the vectorised loop reads them with contiguous masked
 * loads, and a masked-off lane reads nothing (q[b - 1] and q[b + nx] may lie outside
 * the array).  On the boundary faces the missing cell is the clamped one's copy, as
 * before; the sums are in MEAN4's order, so the result is bit-identical. */
INLINE float mean4_xclamped(const __global float *restrict q, const int i, const int nx,
                            const int b, const int db)
{
    const float l0 = i > 0 ? q[b + i - 1] : 0.0f, r0 = i < nx ? q[b + i] : 0.0f;
    const float l1 = i > 0 ? q[b + db + i - 1] : 0.0f, r1 = i < nx ? q[b + db + i] : 0.0f;
    const float a00 = i > 0 ? l0 : r0, a10 = i < nx ? r0 : l0;
    const float a01 = i > 0 ? l1 : r1, a11 = i < nx ? r1 : l1;
    return LERP(LERP(a00, a10, 0.5f), LERP(a01, a11, 0.5f), 0.5f);
}

/* u-face (i, j, k) at (i, j+.5, k+.5): u is stored there; v and w average the cells
 * i-1 and i, clamped to the domain on the boundary faces i = 0 and i = nx
 * (clamp-to-edge, as trilinear() would do).  The clamp is along x, so it is done by
 * mean4_xclamped with masked contiguous loads (the other lattices clamp along y or z,
 * uniform over a row, and stay contiguous anyway). */
INLINE void velocity_at_uface(VEL_ARGS, const int i, const int j, const int k,
                              float *vx, float *vy, float *vz)
{
    *vx = u[IDX3(i, j, k, nx + 1, ny)];
    *vy = mean4_xclamped(v, i, nx, IDX3(0, j, k, nx, ny + 1), nx);
    *vz = mean4_xclamped(w, i, nx, IDX3(0, j, k, nx, ny), nx * ny);
}

/* v-face (i, j, k) at (i+.5, j, k+.5): cells j-1 and j clamped */
INLINE void velocity_at_vface(VEL_ARGS, const int i, const int j, const int k,
                              float *vx, float *vy, float *vz)
{
    const int b0 = j > 0 ? j - 1 : 0, b1 = j < ny ? j : ny - 1;
    *vx = MEAN4(u, i, i + 1, IDX3(0, b0, k, nx + 1, ny), (b1 - b0) * (nx + 1));
    *vy = v[IDX3(i, j, k, nx, ny + 1)];
    /* w: x exact (column i), y between rows b0, b1, then z between faces k, k+1 */
    *vz = MEAN4(w, IDX3(i, b0, 0, nx, ny), IDX3(i, b1, 0, nx, ny), k * nx * ny, nx * ny);
}

/* w-face (i, j, k) at (i+.5, j+.5, k): cells k-1 and k clamped */
INLINE void velocity_at_wface(VEL_ARGS, const int i, const int j, const int k,
                              float *vx, float *vy, float *vz)
{
    const int c0 = k > 0 ? k - 1 : 0, c1 = k < nz ? k : nz - 1;
    const int su = (nx + 1) * ny, sv = nx * (ny + 1);
    /* u: x between faces i, i+1, y exact, z between slices c0, c1 */
    *vx = MEAN4(u, i, i + 1, IDX3(0, j, c0, nx + 1, ny), (c1 - c0) * su);
    /* v: x exact, y between faces j, j+1, z between slices c0, c1 */
    *vy = MEAN4(v, IDX3(i, j, c0, nx, ny + 1), IDX3(i, j + 1, c0, nx, ny + 1), 0,
                (c1 - c0) * sv);
    *vz = w[IDX3(i, j, k, nx, ny)];
}

/* RK2 (midpoint) back-trace of (x, y, z) over dt_h = dt/h, given the velocity
 * (ux, uy, uz) at the start point: departure point (*px, *py, *pz). */
INLINE void backtrace(VEL_ARGS, const float x, const float y, const float z,
                      const float ux, const float uy, const float uz, const float dt_h,
                      float *px, float *py, float *pz)
{
    const float hdt = 0.5f * dt_h;
    float mx, my, mz;
    velocity_at(VEL_PASS, x - hdt * ux, y - hdt * uy, z - hdt * uz, &mx, &my, &mz);
    *px = x - dt_h * mx;
    *py = y - dt_h * my;
    *pz = z - dt_h * mz;
}

/* ---------------------------------------------------------------- semi-Lagrangian */

/* Row padding: on a CPU the host pads the x extent of every launch (and its
 * work-group, one x-row) to a multiple of the vector width, so PoCL's vectorised
 * work-item loop covers the whole row; the padding work-items (i >= row length) return
 * at once, which the loop vectorizer turns into masked loads, gathers and stores.
 * Unpadded, the last (row length mod 8) samples of each row ran in the scalar
 * remainder loop, each about as costly as a whole 8-wide iteration: about 8% of the
 * advection time at nx = 100. */

/* Common start of the cell-centred kernels: the cell, its centre (x, y, z) and U there. */
#define SCALAR_PROLOGUE                                                             \
    const int i = get_global_id(0), j = get_global_id(1), k = get_global_id(2);     \
    if (i >= nx) return; /* row padding */                                          \
    const int idx = IDX3(i, j, k, nx, ny);                                          \
    const float x = i + 0.5f, y = j + 0.5f, z = k + 0.5f;                           \
    float ux, uy, uz;                                                               \
    velocity_at_cell(VEL_PASS, i, j, k, &ux, &uy, &uz)

/* Lattice corner of the departure point over dt of the sample at (x, y, z); the
 * lattice coordinate is the position minus the lattice offset. */
#define DEPARTURE_CORNER(name, dt, offx, offy, offz, SX, SY, SZ)                    \
    corner_t name;                                                                  \
    {                                                                               \
        float px, py, pz;                                                           \
        backtrace(VEL_PASS, x, y, z, ux, uy, uz, (dt), &px, &py, &pz);              \
        name = lattice_corner(px - (offx), py - (offy), pz - (offz), SX, SY, SZ);   \
    }

#if USE_FLAGS
#define IS_SOLID (flags[idx] == CELL_SOLID)
#else
#define IS_SOLID false
#endif

/* res = trilinear sample of q at corner r; with MACCORMACK_BOUNDS also store the range
 * of the 8 samples into lo[idx], hi[idx] for the correction launch. */
#if MACCORMACK_BOUNDS
#define SAMPLE_FWD(res, q, r, lo, hi)                                               \
    float res;                                                                      \
    {                                                                               \
        float lo_, hi_;                                                             \
        res = trilinear_minmax(q, r, &lo_, &hi_);                                   \
        lo[idx] = lo_;                                                              \
        hi[idx] = hi_;                                                              \
    }
#else
#define SAMPLE_FWD(res, q, r, lo, hi) const float res = trilinear(q, r)
#endif

#define OUT_ARG(name) __global float *restrict name

/* One cell-centred scalar.  NDRange (nx, ny, nz). */
__kernel void advect_scalar(const __global float *restrict q,
                            VEL_ARGS,
                            OUT_ARG(out), OUT_ARG(lo), OUT_ARG(hi),
                            const __global uchar *restrict flags,
                            const float dt_h)
{
    SCALAR_PROLOGUE;
    DEPARTURE_CORNER(r, dt_h, 0.5f, 0.5f, 0.5f, nx, ny, nz);
    SAMPLE_FWD(a, q, r, lo, hi);
    out[idx] = IS_SOLID ? 0.0f : a;
}

/* Two cell-centred scalars (density and temperature) along one back-trace: the 30
 * velocity reads of the trace and the corner arithmetic are shared.
 * NDRange (nx, ny, nz). */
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
    const bool solid = IS_SOLID;
    out1[idx] = solid ? 0.0f : a;
    out2[idx] = solid ? 0.0f : b;
}

/* Self-advection of one velocity component at its own faces; all three kernels read
 * the old u, v, w, so the outputs must be separate arrays.  NDRange = the component's
 * shape: (nx+1, ny, nz), (nx, ny+1, nz), (nx, ny, nz+1). */
#define FACE_PROLOGUE(VEL_AT, OFFX, OFFY, OFFZ, SX, SY)                             \
    const int i = get_global_id(0), j = get_global_id(1), k = get_global_id(2);     \
    if (i >= (SX)) return; /* row padding */                                        \
    const int idx = IDX3(i, j, k, SX, SY);                                          \
    const float x = i + (OFFX), y = j + (OFFY), z = k + (OFFZ);                     \
    float ux, uy, uz;                                                               \
    VEL_AT(VEL_PASS, i, j, k, &ux, &uy, &uz)

#define ADVECT_FACE(NAME, VEL_AT, OFFX, OFFY, OFFZ, SX, SY, SZ, FIELD)              \
__kernel void NAME(VEL_ARGS, OUT_ARG(out), OUT_ARG(lo), OUT_ARG(hi),               \
                   const float dt_h)                                                \
{                                                                                   \
    FACE_PROLOGUE(VEL_AT, OFFX, OFFY, OFFZ, SX, SY);                                \
    DEPARTURE_CORNER(r, dt_h, OFFX, OFFY, OFFZ, SX, SY, SZ);                        \
    SAMPLE_FWD(a, FIELD, r, lo, hi);                                                \
    out[idx] = a;                                                                   \
}

ADVECT_FACE(advect_u, velocity_at_uface, 0.0f, 0.5f, 0.5f, nx + 1, ny, nz, u)
ADVECT_FACE(advect_v, velocity_at_vface, 0.5f, 0.0f, 0.5f, nx, ny + 1, nz, v)
ADVECT_FACE(advect_w, velocity_at_wface, 0.5f, 0.5f, 0.0f, nx, ny, nz + 1, w)

/* ---------------------------------------------------------------------- MacCormack */

/* Correction launch, given q, fwd = SL(q, dt) and the bounds lo, hi from the forward
 * launch (all on the same lattice, read contiguously at idx):
 *     out = clamp(fwd + 0.5 * (q - SL(fwd, -dt)), lo, hi)
 * The backward sample of fwd is the only gathered read besides the trace. */
#define IN_ARG(name) const __global float *restrict name
#define CORRECT(q, fwd, lo, hi, r) \
    MINF(MAXF((fwd)[idx] + 0.5f * ((q)[idx] - trilinear(fwd, r)), (lo)[idx]), (hi)[idx])

/* NDRange (nx, ny, nz). */
__kernel void maccormack_scalar(IN_ARG(q), IN_ARG(fwd), IN_ARG(lo), IN_ARG(hi),
                                VEL_ARGS,
                                OUT_ARG(out),
                                const __global uchar *restrict flags,
                                const float dt_h)
{
    SCALAR_PROLOGUE;
    DEPARTURE_CORNER(rb, -dt_h, 0.5f, 0.5f, 0.5f, nx, ny, nz);
    const float a = CORRECT(q, fwd, lo, hi, rb);
    out[idx] = IS_SOLID ? 0.0f : a;
}

/* Two scalars sharing the backward trace.  NDRange (nx, ny, nz). */
__kernel void maccormack_scalars2(IN_ARG(q1), IN_ARG(fwd1), IN_ARG(lo1), IN_ARG(hi1),
                                  IN_ARG(q2), IN_ARG(fwd2), IN_ARG(lo2), IN_ARG(hi2),
                                  VEL_ARGS,
                                  OUT_ARG(out1), OUT_ARG(out2),
                                  const __global uchar *restrict flags,
                                  const float dt_h)
{
    SCALAR_PROLOGUE;
    DEPARTURE_CORNER(rb, -dt_h, 0.5f, 0.5f, 0.5f, nx, ny, nz);
    const float a = CORRECT(q1, fwd1, lo1, hi1, rb);
    const float b = CORRECT(q2, fwd2, lo2, hi2, rb);
    const bool solid = IS_SOLID;
    out1[idx] = solid ? 0.0f : a;
    out2[idx] = solid ? 0.0f : b;
}

/* Velocity components: FIELD is the old component (q of the formula). */
#define MACCORMACK_FACE(NAME, VEL_AT, OFFX, OFFY, OFFZ, SX, SY, SZ, FIELD)          \
__kernel void NAME(VEL_ARGS, IN_ARG(fwd), IN_ARG(lo), IN_ARG(hi), OUT_ARG(out),    \
                   const float dt_h)                                                \
{                                                                                   \
    FACE_PROLOGUE(VEL_AT, OFFX, OFFY, OFFZ, SX, SY);                                \
    DEPARTURE_CORNER(rb, -dt_h, OFFX, OFFY, OFFZ, SX, SY, SZ);                      \
    out[idx] = CORRECT(FIELD, fwd, lo, hi, rb);                                     \
}

MACCORMACK_FACE(maccormack_u, velocity_at_uface, 0.0f, 0.5f, 0.5f, nx + 1, ny, nz, u)
MACCORMACK_FACE(maccormack_v, velocity_at_vface, 0.5f, 0.0f, 0.5f, nx, ny + 1, nz, v)
MACCORMACK_FACE(maccormack_w, velocity_at_wface, 0.5f, 0.5f, 0.0f, nx, ny, nz + 1, w)
