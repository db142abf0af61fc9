/* External forces on the MAC velocity (Fedkiw, Stam, Jensen 2001): buoyancy, vorticity
 * confinement, and the horizontal wind (x and z components).
 *
 * Every force adds dt * acceleration to *interior* faces whose two cells are both
 * fluid. Domain-boundary faces and faces touching a solid cell are fixed faces, owned
 * by kernels/boundary.cl, and are never written here, so forces and boundary
 * conditions commute.
 *
 * Index conventions: u (nz, ny, nx+1), v (nz, ny+1, nx), w (nz+1, ny, nx); face index i
 * of u lies between cells i-1 and i. Dimension 0 of every NDRange is x, so
 * neighbouring work-items read and write neighbouring addresses.
 */

#define FLUID(c) (flags[c] == CELL_FLUID)
/* Neither min/max nor sqrt of the OpenCL library: PoCL 3.0 builds its library for the
 * CPU's full feature set (AVX-512 on a Zen 4) and the kernels for the CPU name LLVM 14
 * knows (znver3, no AVX-512), so those functions cannot be inlined ("conflicting
 * attributes"), and a call in the work-item loop keeps it scalar. Integer clamps are
 * selects; __builtin_sqrtf is LLVM's sqrt intrinsic, correctly rounded like sqrt(). */
#define MINI(a, b) ((a) < (b) ? (a) : (b))
#define MAXI(a, b) ((a) > (b) ? (a) : (b))
#define SQRTF(x) __builtin_sqrtf(x)

/* Row kernels (common.h): buoyancy, vorticity, confinement_force and add_cell_force do
 * VW cells of a row per work-item, with the arithmetic of one cell per work-item in
 * the same order (the same bits whatever VW). The rows they read are at most one row
 * and one slice away, in the cell arrays and the face arrays alike; a work-item's whole
 * vectors stay inside every array unless it is the very first (c - 1) or reads the
 * last row of one (the lanes past a row's end read into the next row): the last two
 * rows of the last slice and the last row of the slice before. A grid narrower than
 * VW gathers everywhere. */
INLINE bool force_rows_fit(const int nx, const int ny, const int nz, const int j)
{
    const int i0 = get_global_id(0) * VW, k = get_global_id(2);
    const bool last_rows = (k == nz - 1 && j >= ny - 2) || (k == nz - 2 && j == ny - 1);
    return VW == 1 || (IDX3(i0, j, k, nx, ny) >= 1 && nx >= VW && !last_rows);
}
#define FORCE_DISPATCH(j, fn, ...) ROW_DISPATCH_IF(force_rows_fit(nx, ny, nz, j), fn, __VA_ARGS__)
#define FLUIDV(m) ((m) == (intv)CELL_FLUID)
/* per-lane sqrt (__builtin_sqrtf is scalar; the OpenCL sqrt is a call here, see above) */
#if VW == 1
#define SQRTV(x) SQRTF(x)
#else
INLINE realv sqrtv(realv x)
{
    float *p = (float *)&x;
    for (int l = 0; l < VW; ++l)
        p[l] = SQRTF(p[l]);
    return x;
}
#define SQRTV(x) sqrtv(x)
#endif

/* ---------------------------------------------------------------- buoyancy ------ */

/* v += dt * (beta * (T - ambient) - alpha * D) on the interior y-faces, with D and T the
 * averages of the cells below and above the face. Work-item (i, jj, k) owns y-face
 * j = jj + 1, so the NDRange is (nx, ny - 1, nz) and no work-item idles. The cell
 * above is the cell below plus one row (nx floats on), which the previous row of
 * work-items has already pulled into cache: each D and T value is fetched once. */
INLINE void buoyancy_row(__global float *v, __global const float *density,
                         __global const float *temperature, __global const uchar *flags,
                         const int nx, const int ny, const int nz, const float alpha,
                         const float beta, const float ambient, const float dt, const bool vec)
{
    const int i0 = get_global_id(0) * VW, j = get_global_id(1) + 1, k = get_global_id(2);
    if (i0 >= nx) return; /* padding work-items */
    const int nlanes = nx - i0 < VW ? nx - i0 : VW;
    const bool full = nlanes == VW;
    const intv i = MINF((intv)i0 + LANES, (intv)(nx - 1));
    const intv below = IDX3(i, j - 1, k, nx, ny);
    const intv above = below + nx;
    const realv d = 0.5f * (RL(density, below) + RL(density, above));
    const realv t = 0.5f * (RL(temperature, below) + RL(temperature, above));
    /* every face is read and written back (unchanged where a cell is solid) */
    const intv f = IDX3(i, j, k, nx, ny + 1);
    const realv vf = RL(v, f);
    STORE(v, f, (FLUIDV(RLU8(flags, below)) & FLUIDV(RLU8(flags, above)))
                    ? vf + dt * (beta * (t - ambient) - alpha * d) : vf);
}
/* NDRange (ceil(nx / VW), ny - 1, nz): work-item (i0 / VW, jj, k) does y-faces
 * j = jj + 1 of row k, so no work-item idles. */
__kernel void buoyancy(__global float *v, __global const float *density,
                       __global const float *temperature, __global const uchar *flags,
                       const int nx, const int ny, const int nz, const float alpha,
                       const float beta, const float ambient, const float dt)
{
    /* the cells read are rows j - 1 and j of a work-item's face row j */
    FORCE_DISPATCH(get_global_id(1) + 1, buoyancy_row, v, density, temperature, flags, nx, ny, nz,
                   alpha, beta, ambient, dt);
}

/* -------------------------------------------------------------------- wind ------ */

/* u += du (= dt * acceleration) on the interior x-faces of rows j_lo <= j < j_hi. The
 * NDRange (nx - 1, j_hi - j_lo, nz) covers exactly those faces: work-item (ii, jj, k)
 * owns u-face i = ii + 1 of row j = j_lo + jj. */
__kernel void wind(__global float *u, __global const uchar *flags, const int nx,
                   const int ny, const int nz, const int j_lo, const float du)
{
    const int i = get_global_id(0) + 1, j = get_global_id(1) + j_lo, k = get_global_id(2);
    const int right = IDX3(i, j, k, nx, ny);
    if (FLUID(right - 1) && FLUID(right))
        u[IDX3(i, j, k, nx + 1, ny)] += du;
}

/* w += dw (= dt * acceleration * direction_z) on the interior z-faces of rows
 * j_lo <= j < j_hi: the depth component of a force-mode wind blowing at an angle in
 * the horizontal plane (kernels/forces.cl `wind` carries the x component). The NDRange
 * (nx, j_hi - j_lo, nz - 1) covers exactly those faces: work-item (i, jj, kk) owns
 * w-face k = kk + 1 of row j = j_lo + jj, between cells k - 1 and k, one slice
 * (nx * ny cells) apart; both must be fluid. */
__kernel void wind_z(__global float *w, __global const uchar *flags, const int nx,
                     const int ny, const int nz, const int j_lo, const float dw)
{
    const int i = get_global_id(0), j = get_global_id(1) + j_lo, k = get_global_id(2) + 1;
    const int front = IDX3(i, j, k, nx, ny);
    if (FLUID(front - nx * ny) && FLUID(front))
        w[IDX3(i, j, k, nx, ny)] += dw;
}

/* ---------------------------------------------------- vorticity confinement ----- */

/* Discretisation (all at cell centres, h = cell size, 1/h = inv_h):
 *   1. cell-centred velocity: the average of the two faces bounding the cell along
 *      each axis, e.g. uc(i) = (u[i] + u[i+1]) / 2;
 *   2. omega = curl(uc, vc, wc) with central differences (f[i+1] - f[i-1]) / 2h, and
 *      one-sided differences (f[1] - f[0]) / h, (f[n-1] - f[n-2]) / h on the first and
 *      last cell of each axis (the domain has no cells beyond them);
 *   3. eta = |omega|, N = grad eta / (|grad eta| + 1e-20) with the same differences;
 *   4. f = epsilon * h * (N x omega), an acceleration in m/s^2;
 *   5. each interior fluid face gets dt * the average of the matching component of f
 *      in its two cells.
 * Three passes, each a streaming sweep over the cells:
 *   vorticity         u, v, w          -> ox, oy, oz, om (= |omega|)
 *   confinement_force ox, oy, oz, om   -> N x omega, written over ox, oy, oz
 *   add_cell_force    u, v, w, f       -> u, v, w
 * The scratch is structure-of-arrays (one float array per component), so neighbouring
 * work-items along x load and store neighbouring floats and PoCL's vectoriser issues
 * plain vector loads. A fused "compute f at the cell and its three low neighbours,
 * then update the faces" kernel saves the third pass but was 3x slower on PoCL: the
 * per-face branches around the recomputation defeat the vectoriser. */

#define U(x, y, z) u[IDX3(x, y, z, nx + 1, ny)]
#define V(x, y, z) v[IDX3(x, y, z, nx, ny + 1)]
#define W(x, y, z) w[IDX3(x, y, z, nx, ny)]
/* cell-centred velocity components */
#define UC(x, y, z) (0.5f * (U(x, y, z) + U((x) + 1, y, z)))
#define VC(x, y, z) (0.5f * (V(x, y, z) + V(x, (y) + 1, z)))
#define WC(x, y, z) (0.5f * (W(x, y, z) + W(x, y, (z) + 1)))

/* Pass 1. Work-item = cell. With the neighbour indices clamped to the grid,
 * (f[hi] - f[lo]) / ((hi - lo) h) is the central difference inside and the one-sided
 * difference on the first/last cell, without a branch per case. The 24 face reads per
 * cell are almost all cache hits: the x-neighbours are the adjacent work-items, the y-
 * and z-neighbours were read by the rows and slices just before. */
/* the row vector's values of a cell-centred component at the x neighbours, clamped to
 * the grid (the last cell's xh and the first cell's xl are the cell itself) */
#define AT_XH(q, ix) ((i < nx - 1) ? RLS(q, ix, 1, n_##q) : RL(q, ix))
#define AT_XL(q, ix) ((i > 0) ? RLS(q, ix, -1, n_##q) : RL(q, ix))
/* U, V, W of a row vector, and at its x neighbours */
#define UR(y, z) RL(u, IDX3(i, y, z, nx + 1, ny))
#define VR(y, z) RL(v, IDX3(i, y, z, nx, ny + 1))
#define WR(y, z) RL(w, IDX3(i, y, z, nx, ny))
#define UCR(y, z) (0.5f * (UR(y, z) + RLS(u, IDX3(i, y, z, nx + 1, ny), 1, n_u)))
#define VCR(y, z) (0.5f * (VR(y, z) + VR((y) + 1, z)))
#define WCR(y, z) (0.5f * (WR(y, z) + WR(y, (z) + 1)))

INLINE void vorticity_row(__global const float *u, __global const float *v,
                          __global const float *w, __global float *ox, __global float *oy,
                          __global float *oz, __global float *om, const int nx, const int ny,
                          const int nz, const float inv_h, const bool vec)
{
    ROW_PROLOGUE(nx, ny);
    const int n_u = (nx + 1) * ny * nz, n_v = nx * (ny + 1) * nz, n_w = nx * ny * (nz + 1);
    const intv xl = MAXI(i - 1, (intv)0), xh = MINI(i + 1, (intv)(nx - 1));
    const int yl = MAXI(j - 1, 0), yh = MINI(j + 1, ny - 1);
    const int zl = MAXI(k - 1, 0), zh = MINI(k + 1, nz - 1);
    const realv sx = inv_h / TO_REAL(xh - xl);
    const float sy = inv_h / (float)(yh - yl);
    const float sz = inv_h / (float)(zh - zl);
    /* w, v at the cell's own column, their x neighbours (xh, xl) */
    const intv cw = IDX3(i, j, k, nx, ny), cw1 = cw + nx * ny;
    const intv cv = IDX3(i, j, k, nx, ny + 1), cv1 = cv + nx;
    const realv wc_xh = 0.5f * (AT_XH(w, cw) + AT_XH(w, cw1)), wc_xl = 0.5f * (AT_XL(w, cw) + AT_XL(w, cw1));
    const realv vc_xh = 0.5f * (AT_XH(v, cv) + AT_XH(v, cv1)), vc_xl = 0.5f * (AT_XL(v, cv) + AT_XL(v, cv1));

    const realv dw_dy = (WCR(yh, k) - WCR(yl, k)) * sy;
    const realv dv_dz = (VCR(j, zh) - VCR(j, zl)) * sz;
    const realv du_dz = (UCR(j, zh) - UCR(j, zl)) * sz;
    const realv dw_dx = (wc_xh - wc_xl) * sx;
    const realv dv_dx = (vc_xh - vc_xl) * sx;
    const realv du_dy = (UCR(yh, k) - UCR(yl, k)) * sy;

    const realv a = dw_dy - dv_dz, b = du_dz - dw_dx, cc = dv_dx - du_dy;
    STORE(ox, c, a);
    STORE(oy, c, b);
    STORE(oz, c, cc);
    /* sqrt of the sum of squares, not length(): length() guards against overflow with
     * a rescaling, and |omega| is nowhere near 1e19 */
    STORE(om, c, SQRTV(a * a + b * b + cc * cc));
}
/* NDRange (ceil(nx / VW), ny, nz) (row kernel). */
__kernel void vorticity(__global const float *u, __global const float *v,
                        __global const float *w, __global float *ox, __global float *oy,
                        __global float *oz, __global float *om, const int nx, const int ny,
                        const int nz, const float inv_h)
{
    FORCE_DISPATCH(get_global_id(1), vorticity_row, u, v, w, ox, oy, oz, om, nx, ny, nz, inv_h);
}

/* Pass 2. Work-item = cell: N from the |omega| of the six (clamped) neighbours, then
 * N x omega, written in place over omega. In place is safe: a work-item reads ox, oy,
 * oz only at its own cell, and the neighbours' values it needs are in om, which this
 * pass does not write. The floor 1e-20 makes a flat |omega| (zero flow, uniform flow,
 * rigid rotation) give N = 0 and hence exactly no force. The caller scales the result
 * by epsilon * h * dt. */
INLINE void confinement_force_row(__global float *ox, __global float *oy, __global float *oz,
                                  __global const float *om, const int nx, const int ny,
                                  const int nz, const float inv_h, const bool vec)
{
    ROW_PROLOGUE(nx, ny);
    const int n_om = nx * ny * nz;
    const intv xl = MAXI(i - 1, (intv)0), xh = MINI(i + 1, (intv)(nx - 1));
    const int yl = MAXI(j - 1, 0), yh = MINI(j + 1, ny - 1);
    const int zl = MAXI(k - 1, 0), zh = MINI(k + 1, nz - 1);
    const realv gx = (AT_XH(om, c) - AT_XL(om, c)) * inv_h / TO_REAL(xh - xl);
    const realv gy = (RL(om, IDX3(i, yh, k, nx, ny)) - RL(om, IDX3(i, yl, k, nx, ny))) * inv_h / (float)(yh - yl);
    const realv gz = (RL(om, IDX3(i, j, zh, nx, ny)) - RL(om, IDX3(i, j, zl, nx, ny))) * inv_h / (float)(zh - zl);
    const realv s = 1.0f / (SQRTV(gx * gx + gy * gy + gz * gz) + 1e-20f);
    const realv n0 = gx * s, n1 = gy * s, n2 = gz * s;
    const realv o0 = RL(ox, c), o1 = RL(oy, c), o2 = RL(oz, c);
    STORE(ox, c, n1 * o2 - n2 * o1);
    STORE(oy, c, n2 * o0 - n0 * o2);
    STORE(oz, c, n0 * o1 - n1 * o0);
}
/* NDRange (ceil(nx / VW), ny, nz) (row kernel). */
__kernel void confinement_force(__global float *ox, __global float *oy, __global float *oz,
                                __global const float *om, const int nx, const int ny,
                                const int nz, const float inv_h)
{
    FORCE_DISPATCH(get_global_id(1), confinement_force_row, ox, oy, oz, om, nx, ny, nz, inv_h);
}

/* Pass 3. Work-item = cell c = (i, j, k); it owns the faces on its low side: u-face i,
 * v-face j and w-face k, between c and its -x, -y, -z neighbours (cell 0's low faces
 * are domain faces and skipped, so is the high face of the last cell). Each face is
 * written by exactly one work-item, with scale = epsilon * h * dt / 2 (force factor and
 * two-cell average). */
INLINE void add_cell_force_row(__global float *u, __global float *v, __global float *w,
                               __global const float *fx, __global const float *fy,
                               __global const float *fz, __global const uchar *flags,
                               const int nx, const int ny, const int nz, const float scale,
                               const bool vec)
{
    ROW_PROLOGUE(nx, ny);
    const int n_flags = nx * ny * nz, n_fx = n_flags;
    const intv fluid = FLUIDV(RLU8(flags, c));
    /* every owned face is read and written back (unchanged where not forced) */
    const intv cu = IDX3(i, j, k, nx + 1, ny);
    const intv left = (i > 0) ? FLUIDV(RLU8S(flags, c, -1, n_flags)) : (intv)0;
    const realv ur = RL(u, cu);
    STORE(u, cu, (fluid & left) ? ur + scale * (RL(fx, c) + RLS(fx, c, -1, n_fx)) : ur);
    if (j > 0) {
        const intv cv = IDX3(i, j, k, nx, ny + 1);
        const realv vr = RL(v, cv);
        STORE(v, cv, (fluid & FLUIDV(RLU8(flags, c - nx))) ? vr + scale * (RL(fy, c) + RL(fy, c - nx)) : vr);
    }
    if (k > 0) {
        const intv cw = IDX3(i, j, k, nx, ny);
        const realv wr = RL(w, cw);
        STORE(w, cw, (fluid & FLUIDV(RLU8(flags, c - nx * ny))) ? wr + scale * (RL(fz, c) + RL(fz, c - nx * ny)) : wr);
    }
}
/* NDRange (ceil(nx / VW), ny, nz) (row kernel). */
__kernel void add_cell_force(__global float *u, __global float *v, __global float *w,
                             __global const float *fx, __global const float *fy,
                             __global const float *fz, __global const uchar *flags,
                             const int nx, const int ny, const int nz, const float scale)
{
    FORCE_DISPATCH(get_global_id(1), add_cell_force_row, u, v, w, fx, fy, fz, flags, nx, ny, nz, scale);
}
