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

/* ---------------------------------------------------------------- buoyancy ------ */

/* v += dt * (beta * (T - ambient) - alpha * D) on the interior y-faces, with D and T the
 * averages of the cells below and above the face. Work-item (i, jj, k) owns y-face
 * j = jj + 1, so the NDRange is (nx, ny - 1, nz) and no work-item idles. The cell
 * above is the cell below plus one row (nx floats on), which the previous row of
 * work-items has already pulled into cache: each D and T value is fetched once. */
__kernel void buoyancy(__global float *v, __global const float *density,
                       __global const float *temperature, __global const uchar *flags,
                       const int nx, const int ny, const int nz, const float alpha,
                       const float beta, const float ambient, const float dt)
{
    const int i = get_global_id(0), j = get_global_id(1) + 1, k = get_global_id(2);
    const int below = IDX3(i, j - 1, k, nx, ny);
    const int above = below + nx;
    const float d = 0.5f * (density[below] + density[above]);
    const float t = 0.5f * (temperature[below] + temperature[above]);
    /* every face is read and written back (unchanged where a cell is solid): the loop
     * vectorizer turns a select into vector code, a conditional store it leaves scalar */
    const int f = IDX3(i, j, k, nx, ny + 1);
    const float vf = v[f];
    v[f] = FLUID(below) && FLUID(above) ? vf + dt * (beta * (t - ambient) - alpha * d) : vf;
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
__kernel void vorticity(__global const float *u, __global const float *v,
                        __global const float *w, __global float *ox, __global float *oy,
                        __global float *oz, __global float *om, const int nx, const int ny,
                        const int nz, const float inv_h)
{
    const int i = get_global_id(0), j = get_global_id(1), k = get_global_id(2);
    const int xl = MAXI(i - 1, 0), xh = MINI(i + 1, nx - 1);
    const int yl = MAXI(j - 1, 0), yh = MINI(j + 1, ny - 1);
    const int zl = MAXI(k - 1, 0), zh = MINI(k + 1, nz - 1);
    const float sx = inv_h / (float)(xh - xl);
    const float sy = inv_h / (float)(yh - yl);
    const float sz = inv_h / (float)(zh - zl);

    const float dw_dy = (WC(i, yh, k) - WC(i, yl, k)) * sy;
    const float dv_dz = (VC(i, j, zh) - VC(i, j, zl)) * sz;
    const float du_dz = (UC(i, j, zh) - UC(i, j, zl)) * sz;
    const float dw_dx = (WC(xh, j, k) - WC(xl, j, k)) * sx;
    const float dv_dx = (VC(xh, j, k) - VC(xl, j, k)) * sx;
    const float du_dy = (UC(i, yh, k) - UC(i, yl, k)) * sy;

    const float a = dw_dy - dv_dz, b = du_dz - dw_dx, c = dv_dx - du_dy;
    const int o = IDX3(i, j, k, nx, ny);
    ox[o] = a;
    oy[o] = b;
    oz[o] = c;
    /* sqrt of the sum of squares, not length(): length() guards against overflow with
     * a rescaling that PoCL does not vectorise, and |omega| is nowhere near 1e19 */
    om[o] = SQRTF(a * a + b * b + c * c);
}

/* Pass 2. Work-item = cell: N from the |omega| of the six (clamped) neighbours, then
 * N x omega, written in place over omega. In place is safe: a work-item reads ox, oy,
 * oz only at its own cell, and the neighbours' values it needs are in om, which this
 * pass does not write. The floor 1e-20 makes a flat |omega| (zero flow, uniform flow,
 * rigid rotation) give N = 0 and hence exactly no force. The caller scales the result
 * by epsilon * h * dt. */
__kernel void confinement_force(__global float *ox, __global float *oy, __global float *oz,
                                __global const float *om, const int nx, const int ny,
                                const int nz, const float inv_h)
{
    const int i = get_global_id(0), j = get_global_id(1), k = get_global_id(2);
    const int xl = MAXI(i - 1, 0), xh = MINI(i + 1, nx - 1);
    const int yl = MAXI(j - 1, 0), yh = MINI(j + 1, ny - 1);
    const int zl = MAXI(k - 1, 0), zh = MINI(k + 1, nz - 1);
    const float gx = (om[IDX3(xh, j, k, nx, ny)] - om[IDX3(xl, j, k, nx, ny)]) * inv_h / (float)(xh - xl);
    const float gy = (om[IDX3(i, yh, k, nx, ny)] - om[IDX3(i, yl, k, nx, ny)]) * inv_h / (float)(yh - yl);
    const float gz = (om[IDX3(i, j, zh, nx, ny)] - om[IDX3(i, j, zl, nx, ny)]) * inv_h / (float)(zh - zl);
    const float s = 1.0f / (SQRTF(gx * gx + gy * gy + gz * gz) + 1e-20f);
    const float n0 = gx * s, n1 = gy * s, n2 = gz * s;
    const int c = IDX3(i, j, k, nx, ny);
    const float o0 = ox[c], o1 = oy[c], o2 = oz[c];
    ox[c] = n1 * o2 - n2 * o1;
    oy[c] = n2 * o0 - n0 * o2;
    oz[c] = n0 * o1 - n1 * o0;
}

/* Pass 3. Work-item = cell c = (i, j, k); it owns the faces on its low side: u-face i,
 * v-face j and w-face k, between c and its -x, -y, -z neighbours (cell 0's low faces
 * are domain faces and skipped, so is the high face of the last cell). Each face is
 * written by exactly one work-item, with scale = epsilon * h * dt / 2 (force factor and
 * two-cell average). */
__kernel void add_cell_force(__global float *u, __global float *v, __global float *w,
                             __global const float *fx, __global const float *fy,
                             __global const float *fz, __global const uchar *flags,
                             const int nx, const int ny, const int nz, const float scale)
{
    const int i = get_global_id(0), j = get_global_id(1), k = get_global_id(2);
    const int c = IDX3(i, j, k, nx, ny);
    if (!FLUID(c))
        return;
    if (i > 0 && FLUID(c - 1))
        U(i, j, k) += scale * (fx[c] + fx[c - 1]);
    if (j > 0 && FLUID(c - nx))
        V(i, j, k) += scale * (fy[c] + fy[c - nx]);
    if (k > 0 && FLUID(c - nx * ny))
        W(i, j, k) += scale * (fz[c] + fz[c - nx * ny]);
}
