/* Pressure projection: divergence, the masked 7-point operator, the vector updates
 * of a matrix-free conjugate gradient, and the kernels of its geometric multigrid
 * cycle preconditioner (MGPCG). Driven by clfluid/sim/pressure.py; CG's dot
 * products are taken by kernels/reduce.cl, except r.r, fused into update_solution.
 *
 * The system. In grid units, for every fluid cell c
 *     (L phi)_c = sum over the non-fixed faces f of c of (phi_c - phi_nbr(f))
 * where phi_nbr is the fluid neighbour across f, or a ghost with phi = 0 beyond an
 * "open" domain face (Dirichlet). Fixed faces (walls, faces touching a solid cell)
 * contribute nothing (Neumann). L is symmetric positive (semi)definite. We solve
 *     L phi = b,   b = -div(u)
 * and set u_f -= phi_hi - phi_lo on every non-fixed face; then div(u_new) = div(u) +
 * L phi = -r, minus the CG residual r: the projected field's divergence is the
 * residual, up to float rounding of the subtraction.
 *
 * Cell masks. The boundary kinds, the obstacle flags and the grid edges are folded
 * once (build_masks) into one uchar per cell:
 *     bits 0..5  face xlo, xhi, ylo, yhi, zlo, zhi is non-fixed (coupled)
 *     bit  6     the cell is fluid
 * A solid cell has mask 0. The diagonal of L is the number of set face bits. A set
 * bit on a domain face means "open, ghost 0"; a set bit inside means "couple to the
 * fluid neighbour". So a stencil reads one mask byte per cell instead of six flags
 * and six boundary tests. Cells with diagonal 0 (solid, or fluid boxed in by fixed
 * faces) are outside the system: every kernel keeps every vector at exactly 0 there,
 * which is what makes the unconditional neighbour arithmetic below safe.
 *
 * Vectorisation. PoCL runs a work-group as a loop over its work-items and vectorises
 * that loop along NDRange dimension 0 (x, contiguous), 8 floats wide here. What this
 * file does for it, each measured on the 2-core CPU:
 *   - no data-dependent branches in the stencils: a neighbour is loaded under a
 *     grid-edge test only, then multiplied by its 0/1 coupling bit (selecting on the
 *     bit instead let the compiler sink the load into the condition: ~2x slower);
 *   - helpers are forced inline (INLINE): a plain C99 `inline`, or a large
 *     `static inline` called several times, stayed an out-of-line call, which stops
 *     vectorisation (3-5x slower);
 *   - no OpenCL builtin that PoCL implements as a call (fmax, fabs, min, clamp,
 *     popcount) in a vectorised path: ternaries and bit sums instead;
 *   - no conditional uchar loads at a stride-2 (coarse-to-fine) pattern: those
 *     kernels read per-level float arrays (winv, sysf, pw) instead of neighbour
 *     masks;
 *   - no work-group reductions in the stencil kernels: a barrier plus the serial sum
 *     cost ~1 ms per pass at 0.5 Mcell, more than a separate reduction pass.
 *
 * Multigrid (see clfluid/sim/pressure.py for the V/W cycle). Level l+1 has ceil(n/2)
 * cells per axis; coarse cell I covers fine cells 2I and 2I+1 (the latter may lie
 * outside an odd-sized fine grid). A coarse cell is fluid if any in-domain child is
 * fluid; its mask is rebuilt from the coarse flags with the same boundary kinds
 * (rediscretisation). Smoother: one damped Jacobi sweep (weight w) before and one
 * after the coarse correction; from a zero start the first sweep is y = w D^-1 b,
 * never stored but recomputed where needed. Prolongation P: cell-centred trilinear
 * interpolation (see "trilinear transfer" below for the boundary rules). Restriction
 * R = P^T / 2 (for smooth e, P^T L_f P e ~ 2 L_c e). The same smoother before and
 * after, R proportional to P^T and a symmetric coarsest solve make the cycle a
 * symmetric positive (semi)definite operator, as PCG requires.
 */

#define M_XLO 0x01u
#define M_XHI 0x02u
#define M_YLO 0x04u
#define M_YHI 0x08u
#define M_ZLO 0x10u
#define M_ZHI 0x20u
#define M_FACES 0x3fu
#define M_FLUID 0x40u

/* helpers must be inlined for PoCL to vectorise the work-item loop (see the top) */

#define BITF(m, b) ((float)(((m) >> (b)) & 1u))

/* diagonal of L: the number of non-fixed faces (a sum of bits: popcount did not
 * vectorise and made the stencils ~2x slower) */
INLINE float diag_of(uint m)
{
    return BITF(m, 0) + BITF(m, 1) + BITF(m, 2) + BITF(m, 3) + BITF(m, 4) + BITF(m, 5);
}

/* --- explicit-vector stencils ----------------------------------------------------
 * The kernels run every pass over a level (stencils and CG updates) do VW cells of a
 * row per work-item (-DVW, common.h): work-item (i0 / VW, j, k) of the NDRange
 * (ceil(nx / VW), ny, nz) (PressureSolver's row_nd) does cells i0 .. i0 + VW - 1;
 * lanes past the row's end are clamped onto its last cell, computed and never
 * stored. The x neighbours are unaligned vectors at c - 1 and c + 1 (selected 0 at
 * the grid edge, like the scalar expressions), the y and z neighbours whole rows under
 * a test that is the same for every lane. Each lane does the arithmetic of the scalar
 * expressions of the one-cell-per-work-item kernels they replaced, in their order, so the results do not depend on VW. (PoCL's
 * implicit vectorisation of the one-cell-per-work-item stencils spent most of their
 * instructions on per-lane 64-bit index arithmetic: 2-3x slower, docs/benchmarks.md.) */

/* the row vector of a row function: (gx, gy, gz), a work-item's global id */
#define ROW_POS const int gx, const int gy, const int gz
/* Whether the work-item's whole-vector reads stay inside its level's arrays: the cell
 * arrays from c - 1 to the farthest neighbour row it reads plus VW, which also bounds
 * the face arrays' reads of the divergence kernels (each is larger by a row or slice). */
INLINE bool row_vectors_fit(const int nx, const int ny, const int nz, ROW_POS)
{
    const int i0 = gx * VW, j = gy, k = gz;
    const int c0 = IDX3(i0, j, k, nx, ny), ntot = nx * ny * nz;
    const int reach = (k < nz - 1) ? nx * ny : ((j < ny - 1) ? nx : 1);
    return VW == 1 || (c0 >= 1 && c0 + reach + VW <= ntot);
}
/* Whether the work-item's VW cells are all interior: every face coupled to a fluid
 * neighbour inside the grid (mask M_FLUID | M_FACES, and no cell on the grid's faces,
 * where a set bit means an open face with a ghost 0). There the stencils need no edge
 * tests and no coupling bits (each is 1, the diagonal 6): most of the cells of a smoke
 * simulation. Only called where row_vectors_fit. */
#ifndef ROW_INTERIOR
#define ROW_INTERIOR 1 /* 0: every row function runs its general copy (the tests compare the two) */
#endif
INLINE bool row_interior(__global const uchar* mask, const int nx, const int ny, const int nz, ROW_POS)
{
#if VW == 1 || !ROW_INTERIOR
    (void)mask; (void)nx; (void)ny; (void)nz; (void)gx; (void)gy; (void)gz;
    return false;
#else
    const int i0 = gx * VW;
    if (!(i0 > 0 && i0 + VW < nx && gy > 0 && gy < ny - 1 && gz > 0 && gz < nz - 1))
        return false;
    const intv m = TO_INT(*(const __global ucharv_u *)(mask + IDX3(i0, gy, gz, nx, ny)));
    return ALL_LANES(m == (intv)(M_FLUID | M_FACES));
#endif
}
/* Each row function x_row(..., ROW_POS, vec, inner) is compiled three times, each with
 * literal flags: gathers at the ends of an array (vec false), whole vectors, and whole
 * vectors of interior cells (inner: the edge tests and coupling bits below fold away;
 * 1.0 times a value is the value, so the same bits). The kernels name their cell mask
 * `mask`. */
#define ROW_DISPATCH(fn, ...) ROW_DISPATCH_AT(get_global_id(0), get_global_id(1), get_global_id(2), fn, __VA_ARGS__)
#define ROW_DISPATCH_AT(gx_, gy_, gz_, fn, ...)                                   \
    do {                                                                          \
        if (!row_vectors_fit(nx, ny, nz, gx_, gy_, gz_))                          \
            fn(__VA_ARGS__, gx_, gy_, gz_, false, false);                         \
        else if (row_interior(mask, nx, ny, nz, gx_, gy_, gz_))                   \
            fn(__VA_ARGS__, gx_, gy_, gz_, true, true);                           \
        else                                                                      \
            fn(__VA_ARGS__, gx_, gy_, gz_, true, false);                          \
    } while (0)
/* the two copies without the interior one, for a row function whose reads do not
 * depend on the coupling bits (divergence_row): a third copy would be the second */
#define ROW_DISPATCH_EDGES(fn, ...)                                               \
    do {                                                                          \
        const int gx_ = get_global_id(0), gy_ = get_global_id(1), gz_ = get_global_id(2); \
        if (row_vectors_fit(nx, ny, nz, gx_, gy_, gz_))                           \
            fn(__VA_ARGS__, gx_, gy_, gz_, true, false);                          \
        else                                                                      \
            fn(__VA_ARGS__, gx_, gy_, gz_, false, false);                         \
    } while (0)

/* coupling bit b of the mask as 0 / 1 (1 in an interior row function: `inner`) */
#define BITV(m, b) (inner ? (realv)1.0f : TO_REAL(((m) >> (b)) & 1))
#define FACES_SET(m) (inner ? (intv)(-1) : (((m) & (int)M_FACES) != 0))

/* Neighbour values of the row vector c of a cell array, 0 outside the domain (ntot:
 * the cells of the level) */
#define IN_GRID(cond, load) (inner ? (load) : ((cond) ? (load) : (realv)0.0f))
#define VLOAD_NEIGHBOURS(arr, pre)                                                \
    const realv pre##xl = IN_GRID(i > 0, RLS(arr, c, -1, ntot));                \
    const realv pre##xh = IN_GRID(i < nx - 1, RLS(arr, c, 1, ntot));            \
    const realv pre##yl = IN_GRID(j > 0, RL(arr, c - nx));                      \
    const realv pre##yh = IN_GRID(j < ny - 1, RL(arr, c + nx));                 \
    const realv pre##zl = IN_GRID(k > 0, RL(arr, c - sxy));                     \
    const realv pre##zh = IN_GRID(k < nz - 1, RL(arr, c + sxy));

/* sum of the coupled neighbour values (ghosts beyond open faces are 0) */
#define VCOUPLED_SUM(m, pre)                                                      \
    (BITV(m, 0) * pre##xl + BITV(m, 1) * pre##xh + BITV(m, 2) * pre##yl +         \
     BITV(m, 3) * pre##yh + BITV(m, 4) * pre##zl + BITV(m, 5) * pre##zh)

/* diagonal of L: the number of non-fixed faces (diag_of) */
#define VDIAG(m) (BITV(m, 0) + BITV(m, 1) + BITV(m, 2) + BITV(m, 3) + BITV(m, 4) + BITV(m, 5))

/* (L x) at the row vector c; the caller has sxy, ntot, full, nlanes */
#define VAPPLY(x, m, res_)                                                        \
    realv res_;                                                                   \
    {                                                                             \
        VLOAD_NEIGHBOURS(x, n_)                                                   \
        res_ = VDIAG(m) * RL(x, c) - VCOUPLED_SUM(m, n_);                      \
    }

/* The sum over a row vector's own cells (lanes past the row's end, clamped copies of
 * its last cell, excluded): a work-item's partial of a dot product that its kernel
 * computes beside its stores ("the fused dots" below), in float32 like the chunk
 * reductions' partials (kernels/reduce.cl). */
INLINE float lanes_sum(const realv a, const int nlanes)
{
#if VW == 1
    (void)nlanes;
    return a;
#else
    const realv v = (LANES < (intv)nlanes) ? a : (realv)0.0f;
#if VW == 2
    return v.x + v.y;
#elif VW == 4
    const float2 h2 = v.lo + v.hi;
    return h2.x + h2.y;
#else
    float out;
    HSUM8(v, out);
    return out;
#endif
#endif
}
/* The maximum of a row vector's own cells' values (lanes past the row's end
 * excluded), NaNs skipped and never below 0: values not above 0 (and NaNs, for which
 * every comparison is false) count as 0. */
#define VMAX_(x, y) (((x) > (y)) ? (x) : (y))
INLINE float lanes_max(const realv a, const int nlanes)
{
#if VW == 1
    (void)nlanes;
    return a > 0.0f ? a : 0.0f;
#else
    const realv v = ((LANES < (intv)nlanes) & (a > (realv)0.0f)) ? a : (realv)0.0f;
#if VW == 2
    return VMAX_(v.x, v.y);
#elif VW == 4
    const float2 h2 = VMAX_(v.lo, v.hi);
    return VMAX_(h2.x, h2.y);
#else
    const float4 h4 = VMAX_(v.lo, v.hi);
    const float2 h2 = VMAX_(h4.lo, h4.hi);
    return VMAX_(h2.x, h2.y);
#endif
#endif
}
#undef VMAX_
/* the index of row vector (gx, gy, gz) among a row kernel's work-items: its partial's slot */
#define ROW_ITEM(gx, gy, gz, nx, ny) ((gx) + ((nx) + VW - 1) / VW * ((gy) + (ny) * (gz)))

/* ------------------------------------------------------------------------------ */
/* Setup: masks and coarse flags (run when the obstacle flags change).            */

/* Fold flags, grid edges and the BC_* boundary kinds into the cell mask. */
__kernel void build_masks(__global const uchar* flags, __global uchar* mask,
                          int nx, int ny, int nz)
{
    const int i = get_global_id(0), j = get_global_id(1), k = get_global_id(2);
    const int sxy = nx * ny;
    const int c = IDX3(i, j, k, nx, ny);
    if (flags[c] != CELL_FLUID) {
        mask[c] = 0;
        return;
    }
    uint m = M_FLUID;
    if (i > 0) { if (flags[c - 1] == CELL_FLUID) m |= M_XLO; } else if (BC_XLO == BC_OPEN) m |= M_XLO;
    if (i < nx - 1) { if (flags[c + 1] == CELL_FLUID) m |= M_XHI; } else if (BC_XHI == BC_OPEN) m |= M_XHI;
    if (j > 0) { if (flags[c - nx] == CELL_FLUID) m |= M_YLO; } else if (BC_YLO == BC_OPEN) m |= M_YLO;
    if (j < ny - 1) { if (flags[c + nx] == CELL_FLUID) m |= M_YHI; } else if (BC_YHI == BC_OPEN) m |= M_YHI;
    if (k > 0) { if (flags[c - sxy] == CELL_FLUID) m |= M_ZLO; } else if (BC_ZLO == BC_OPEN) m |= M_ZLO;
    if (k < nz - 1) { if (flags[c + sxy] == CELL_FLUID) m |= M_ZHI; } else if (BC_ZHI == BC_OPEN) m |= M_ZHI;
    mask[c] = (uchar)m;
}

/* Coarse cell (I, J, K) is fluid if any in-domain child (2I+a, 2J+b, 2K+c) is. */
__kernel void coarsen_flags(__global const uchar* fine, __global uchar* coarse,
                            int nx, int ny, int nz, int nxc, int nyc, int nzc)
{
    const int I = get_global_id(0), J = get_global_id(1), K = get_global_id(2);
    const int i = 2 * I, j = 2 * J, k = 2 * K;
    const int hi = (i + 1 < nx), hj = (j + 1 < ny), hk = (k + 1 < nz);
    const int c = IDX3(i, j, k, nx, ny), sxy = nx * ny;
    int fluid = fine[c] == CELL_FLUID;
    fluid |= hi && fine[c + 1] == CELL_FLUID;
    fluid |= hj && fine[c + nx] == CELL_FLUID;
    fluid |= hi && hj && fine[c + nx + 1] == CELL_FLUID;
    fluid |= hk && fine[c + sxy] == CELL_FLUID;
    fluid |= hk && hi && fine[c + sxy + 1] == CELL_FLUID;
    fluid |= hk && hj && fine[c + sxy + nx] == CELL_FLUID;
    fluid |= hk && hi && hj && fine[c + sxy + nx + 1] == CELL_FLUID;
    coarse[IDX3(I, J, K, nxc, nyc)] = fluid ? CELL_FLUID : CELL_SOLID;
}

/* ------------------------------------------------------------------------------ */
/* Velocity side: divergence, gradient subtraction.                               */

/* div_c = (u[i+1]-u[i]) + (v[j+1]-v[j]) + (w[k+1]-w[k]) on fluid cells, 0 on solid.
 * All six faces count, fixed ones included (a prescribed inflow is a real source). */
/* (u[i+1]-u[i]) + (v[j+1]-v[j]) + (w[k+1]-w[k]) at the row vector c */
#define VDIVERGENCE(d_)                                                           \
    realv d_;                                                                     \
    {                                                                             \
        const intv cu = IDX3(i, j, k, nx + 1, ny);                                \
        const intv cv = IDX3(i, j, k, nx, ny + 1);                                \
        const intv cw = IDX3(i, j, k, nx, ny);                                    \
        d_ = (RLS(u, cu, 1, (nx + 1) * ny * nz) - RL(u, cu))            \
           + (RL(v, cv + nx) - RL(v, cv)) + (RL(w, cw + nx * ny) - RL(w, cw)); \
    }

/* NDRange row_nd (the explicit-vector stencils above), as every kernel below that
 * starts with ROW_PROLOGUE. */
INLINE void divergence_row(__global const float* u, __global const float* v,
                           __global const float* w, __global const uchar* mask,
                           __global float* div, int nx, int ny, int nz,
                           ROW_POS, const bool vec, const bool inner)
{
    ROW_PROLOGUE_AT(nx, ny, gx, gy, gz);
    VDIVERGENCE(d);
    STORE(div, c, ((RLU8(mask, c) & (int)M_FLUID) != 0) ? d : (realv)0.0f);
}
__kernel void divergence(__global const float* u, __global const float* v,
                         __global const float* w, __global const uchar* mask,
                         __global float* div, int nx, int ny, int nz)
{
    ROW_DISPATCH_EDGES(divergence_row, u, v, w, mask, div, nx, ny, nz);
}

/* max |div| of the work-item's fluid cells into its slot of part (PressureSolver's
 * max_divergence: the reducer's max over the slots, one float per VW cells, instead of
 * storing div and reducing it). NaNs are skipped and infinities count, as in
 * kernels/reduce.cl's max_abs, so the maximum is the same number. */
INLINE void divergence_max_row(__global const float* u, __global const float* v,
                               __global const float* w, __global const uchar* mask,
                               __global float* part, int nx, int ny, int nz,
                               ROW_POS, const bool vec, const bool inner)
{
    ROW_PROLOGUE_AT(nx, ny, gx, gy, gz);
    VDIVERGENCE(d);
    const realv a = ((RLU8(mask, c) & (int)M_FLUID) != 0) ? d : (realv)0.0f;
    const realv m = (a < (realv)0.0f) ? -a : a;
    part[ROW_ITEM(gx, gy, gz, nx, ny)] = lanes_max(m, nlanes);
}
__kernel void divergence_max(__global const float* u, __global const float* v,
                             __global const float* w, __global const uchar* mask,
                             __global float* part, int nx, int ny, int nz)
{
    ROW_DISPATCH_EDGES(divergence_max_row, u, v, w, mask, part, nx, ny, nz);
}

/* First CG pass, one read of the velocities: b = -div u on system cells (0 elsewhere)
 * and r = b - L x for the warm start x, and the work-item's partials of b.b and r.r
 * (the fused dots: a pass over b and r fewer than reducing them afterwards). */
INLINE void divergence_residual_dots_row(__global const float* u, __global const float* v,
                                         __global const float* w, __global const uchar* mask,
                                         __global const float* x, __global float* b,
                                         __global float* r, __global float* bb, __global float* rr,
                                         int nx, int ny, int nz,
                                         ROW_POS, const bool vec, const bool inner)
{
    ROW_PROLOGUE_AT(nx, ny, gx, gy, gz);
    const int sxy = nx * ny, ntot = sxy * nz;
    const intv m = RLU8(mask, c);
    VDIVERGENCE(d);
    const realv bc = FACES_SET(m) ? -d : (realv)0.0f;
    VAPPLY(x, m, lx);
    const realv rc = bc - lx;
    STORE(b, c, bc);
    STORE(r, c, rc);
    const int item = ROW_ITEM(gx, gy, gz, nx, ny);
    bb[item] = lanes_sum(bc * bc, nlanes);
    rr[item] = lanes_sum(rc * rc, nlanes);
}
__kernel void divergence_residual_dots(__global const float* u, __global const float* v,
                                       __global const float* w, __global const uchar* mask,
                                       __global const float* x, __global float* b,
                                       __global float* r, __global float* bb, __global float* rr,
                                       int nx, int ny, int nz)
{
    ROW_DISPATCH(divergence_residual_dots_row, u, v, w, mask, x, b, r, bb, rr, nx, ny, nz);
}

/* the lane of a vector that holds the last cell of the row (i == nx - 1) */
#define LAST_OF(vec) (((const float *)&(vec))[nlanes - 1])
#define LAST_OF_INT(vec) (((const int *)&(vec))[nlanes - 1])

/* u_f -= phi_hi - phi_lo on every non-fixed face (ghost phi = 0 beyond open faces),
 * fixed faces untouched. Work-item (i, j, k) owns the low faces u[i], v[j], w[k] of
 * its cells and, on the last layer, the domain's high faces too, so every face is
 * written exactly once, and only faces it owns are read (the update is in place, so
 * reading a neighbour-owned face would race with its owner's write).
 * The low face of a solid cell may be the high face of a fluid neighbour: its bit is
 * 0 in the solid cell's mask (0) and in the neighbour's, so both agree it is fixed. */
INLINE void subtract_gradient_row(__global float* u, __global float* v, __global float* w,
                                  __global const uchar* mask, __global const float* phi,
                                  int nx, int ny, int nz,
                                  ROW_POS, const bool vec, const bool inner)
{
    ROW_PROLOGUE_AT(nx, ny, gx, gy, gz);
    const int sxy = nx * ny, ntot = sxy * nz;
    const intv m = RLU8(mask, c);
    const realv p = RL(phi, c);
    VLOAD_NEIGHBOURS(phi, n_)
    const intv cu = IDX3(i, j, k, nx + 1, ny);
    const intv cv = IDX3(i, j, k, nx, ny + 1);
    const intv cw = IDX3(i, j, k, nx, ny);
    /* BITV = 0 keeps a fixed face as it is */
    STORE(u, cu, RL(u, cu) - BITV(m, 0) * (p - n_xl));
    STORE(v, cv, RL(v, cv) - BITV(m, 2) * (p - n_yl));
    STORE(w, cw, RL(w, cw) - BITV(m, 4) * (p - n_zl));
    if (i0 + nlanes == nx) { /* the row's last cell owns the high x face */
        const realv gx = BITV(m, 1) * (n_xh - p);
        u[LAST_OF_INT(cu) + 1] -= LAST_OF(gx);
    }
    if (j == ny - 1) STORE(v, cv + nx, RL(v, cv + nx) - BITV(m, 3) * (n_yh - p));
    if (k == nz - 1) STORE(w, cw + sxy, RL(w, cw + sxy) - BITV(m, 5) * (n_zh - p));
}
__kernel void subtract_gradient(__global float* u, __global float* v, __global float* w,
                                __global const uchar* mask, __global const float* phi,
                                int nx, int ny, int nz)
{
    ROW_DISPATCH(subtract_gradient_row, u, v, w, mask, phi, nx, ny, nz);
}

/* ------------------------------------------------------------------------------ */
/* Operator and CG vector updates.                                                */

/* y = L x */
INLINE void apply_operator_row(__global const float* x, __global const uchar* mask,
                               __global float* y, int nx, int ny, int nz,
                               ROW_POS, const bool vec, const bool inner)
{
    ROW_PROLOGUE_AT(nx, ny, gx, gy, gz);
    const int sxy = nx * ny, ntot = sxy * nz;
    const intv m = RLU8(mask, c);
    VAPPLY(x, m, lx);
    STORE(y, c, lx);
}
__kernel void apply_operator(__global const float* x, __global const uchar* mask,
                             __global float* y, int nx, int ny, int nz)
{
    ROW_DISPATCH(apply_operator_row, x, mask, y, nx, ny, nz);
}

/* --- CG's scalars on the device ------------------------------------------------
 * So that the host can enqueue whole CG iterations without waiting for a dot product
 * (a blocking read-back drains the queue, and PoCL's threads sleep and wake around
 * it), the scalars of an iteration are computed by one-work-item kernels from the
 * reductions' partials (kernels/reduce.cl, still on the device), and the update
 * kernels read them from the float vector cg:
 *     cg[CG_ALPHA], cg[CG_BETA], cg[CG_ZMEAN]: the iteration's alpha, beta and the mean of z;
 *     cg[CG_SKIP] != 0: CG has stopped (converged or broken down): update_search and
 *         update_solution do nothing, so iterations enqueued past the stop change
 *         nothing (CG's own vectors keep the values of the stop).
 * The state st (CG_REAL: double where the device has cl_khr_fp64, as the host's
 * scalars were) holds r.z, r.r, the stopping target, the iterations done, the flags
 * converged / broken down, and whether an update's r.r is still to be checked; the
 * host reads it once a batch of iterations. Each sum of partials runs in CG_REAL, one
 * after another; the formulas are those of the host loop they replace:
 *     cg_check:  r.r after the update, one iteration more, stop (converged) where
 *                sqrt(r.r) <= target (only once per update: CGS_PENDING);
 *     cg_search: the check of the last update first, then rz' = r.z (or r.r without a
 *                preconditioner), beta = rz' / rz (0 on the first iteration),
 *                zmean = sum(z) / n_system (pure Neumann, else 0);
 *     cg_alpha:  alpha = rz / p.q, or stop (broken down) unless p.q > 0 and rz > 0.
 * An iteration is cg_search, update_search, cg_alpha, update_solution; a batch ends
 * with cg_check. */
#ifndef CG_FP64
#define CG_FP64 0 /* the host passes 1 where the device has cl_khr_fp64 */
#endif
#if CG_FP64
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
typedef double CG_REAL;
#else
typedef float CG_REAL;
#endif
#if !defined(CG_ALPHA) || !defined(CG_BETA) || !defined(CG_ZMEAN) || !defined(CG_SKIP) || !defined(CGS_RZ) || \
    !defined(CGS_RR) || !defined(CGS_TARGET) || !defined(CGS_ITERATIONS) || !defined(CGS_CONVERGED) || \
    !defined(CGS_BREAKDOWN) || !defined(CGS_PENDING)
#error "CG_ALPHA .. CG_SKIP and CGS_BREAKDOWN .. CGS_TARGET (CG's scalar slots) are defined once in Python (clfluid/cl/constants.py) and passed as -D by clfluid.cl.load_kernels"
#endif

INLINE CG_REAL cg_sum(__global const float* part, const int n)
{
    CG_REAL s = (CG_REAL)0;
    for (int i = 0; i < n; ++i)
        s += (CG_REAL)part[i];
    return s;
}

INLINE void cg_check_update(__global const float* rr_part, const int n, __global CG_REAL* st,
                            __global float* cg)
{
    if (st[CGS_PENDING] == (CG_REAL)0)
        return;
    st[CGS_PENDING] = (CG_REAL)0;
    const CG_REAL rr = cg_sum(rr_part, n);
    st[CGS_RR] = rr;
    st[CGS_ITERATIONS] += (CG_REAL)1;
    if (sqrt(rr) <= st[CGS_TARGET]) {
        st[CGS_CONVERGED] = (CG_REAL)1;
        cg[CG_SKIP] = 1.0f;
    }
}

/* NDRange (1). rr_part: the n_rr partials of r.r from update_solution. */
__kernel void cg_check(__global const float* rr_part, int n_rr, __global CG_REAL* st, __global float* cg)
{
    cg_check_update(rr_part, n_rr, st, cg);
}

/* NDRange (1). rz_part: the n_rz partials of r.z (n_rz 0: r.z is st's r.r, no
 * preconditioner); z_part: the n_z partials of sum(z) (n_z 0: not pure Neumann). */
__kernel void cg_search(__global const float* rr_part, int n_rr,
                        __global const float* rz_part, int n_rz, __global const float* z_part, int n_z,
                        int n_system, int first, __global CG_REAL* st, __global float* cg)
{
    cg_check_update(rr_part, n_rr, st, cg);
    if (cg[CG_SKIP] != 0.0f)
        return;
    const CG_REAL rz = n_rz > 0 ? cg_sum(rz_part, n_rz) : st[CGS_RR];
    cg[CG_BETA] = first ? 0.0f : (float)(rz / st[CGS_RZ]);
    cg[CG_ZMEAN] = n_z > 0 ? (float)(cg_sum(z_part, n_z) / (CG_REAL)n_system) : 0.0f;
    st[CGS_RZ] = rz;
}

/* NDRange (1). pq_part: the n partials of p.q (q = L p). */
__kernel void cg_alpha(__global const float* pq_part, int n, __global CG_REAL* st, __global float* cg)
{
    if (cg[CG_SKIP] != 0.0f)
        return;
    const CG_REAL pq = cg_sum(pq_part, n), rz = st[CGS_RZ];
    if (!(pq > (CG_REAL)0 && rz > (CG_REAL)0)) { /* breakdown: rounding level reached */
        st[CGS_BREAKDOWN] = (CG_REAL)1;
        cg[CG_SKIP] = 1.0f;
        return;
    }
    cg[CG_ALPHA] = (float)(rz / pq);
    st[CGS_PENDING] = (CG_REAL)1;
}

/* New search direction and its image, fused (one stencil pass instead of an update
 * of p followed by L p):
 *     p <- (z - zmean) + beta p,   q <- L z + beta q   (= L p: L 1 = 0 in the
 * pure-Neumann case, the only one where zmean != 0).
 * first != 0: p and q are not read (they may hold anything) and beta is ignored.
 * Cells outside the system get p = q = 0. And the work-item's partial of the new p.q
 * (the fused dots: CG's alpha without a pass over p and q). beta and zmean come from
 * CG's scalars (cg_search below), as the whole iteration does: the host enqueues
 * iterations without waiting for their scalars. */
INLINE void update_search_dot_row(__global const float* z, __global const uchar* mask,
                                  __global float* p, __global float* q, __global float* pq,
                                  float beta, float zmean, int first, int nx, int ny, int nz,
                                  ROW_POS, const bool vec, const bool inner)
{
    ROW_PROLOGUE_AT(nx, ny, gx, gy, gz);
    const int sxy = nx * ny, ntot = sxy * nz;
    const intv m = RLU8(mask, c);
    VAPPLY(z, m, lz);
    const realv pold = first ? (realv)0.0f : RL(p, c);
    const realv qold = first ? (realv)0.0f : RL(q, c);
    const realv in_system = FACES_SET(m) ? (realv)1.0f : (realv)0.0f;
    const realv pn = in_system * ((RL(z, c) - zmean) + beta * pold);
    const realv qn = lz + beta * qold;
    STORE(p, c, pn);
    STORE(q, c, qn);
    pq[ROW_ITEM(gx, gy, gz, nx, ny)] = lanes_sum(pn * qn, nlanes);
}
__kernel void update_search_dot(__global const float* z, __global const uchar* mask,
                                __global float* p, __global float* q, __global float* pq,
                                __global const float* cg, int first, int nx, int ny, int nz)
{
    if (cg[CG_SKIP] != 0.0f)
        return;
    const float beta = cg[CG_BETA], zmean = cg[CG_ZMEAN];
    ROW_DISPATCH(update_search_dot_row, z, mask, p, q, pq, beta, zmean, first, nx, ny, nz);
}

/* x += alpha p, r -= alpha q, with partial sums of r.r for CG's stopping test.
 * Elementwise, so it runs on a 1D NDRange in the block layout of kernels/reduce.cl
 * (work-group g of UPD_WG work-items covers the UPD_BLOCK consecutive cells from
 * g * UPD_BLOCK; at each t the work-items touch consecutive cells), which makes the
 * in-group reduction cheap: a work-item adds UPD_ITEMS values, and work-item 0 the
 * UPD_WG results, into part[g]. (In the 3D stencil kernels one value per
 * work-item made a group reduction cost more than a separate pass.) */
#ifndef UPD_WG
#error "UPD_WG is defined once in Python (clfluid/cl/constants.py) and passed as -D by clfluid.cl.load_kernels"
#endif
#ifndef UPD_ITEMS
#error "UPD_ITEMS is defined once in Python (clfluid/cl/constants.py) and passed as -D by clfluid.cl.load_kernels"
#endif
#if UPD_WG % 8 != 0
#error "update_solution adds UPD_WG values in 8 chains: UPD_WG must be a multiple of 8"
#endif
#define UPD_BLOCK (UPD_WG * UPD_ITEMS)

/* Two kernels of one body: update_solution_full for the groups whose block lies inside
 * the n cells (no bounds test: a conditional store per work-item kept PoCL's work-item
 * loop scalar, 2.4 ms a launch at 0.5 Mcell on AVX2 Zen), update_solution for the last,
 * partial group, launched as group g0 = the number of full groups. */
#define UPDATE_SOLUTION(NAME, IN_RANGE)                                             \
__kernel void NAME(__global const float* p, __global const float* q,                \
                   __global float* x, __global float* r, __global const float* cg,  \
                   __global float* part, int n, int g0)                             \
{                                                                                   \
    if (cg[CG_SKIP] != 0.0f) /* the same for every work-item: before the barrier */  \
        return;                                                                     \
    const float alpha = cg[CG_ALPHA];                                               \
    __local float sh[UPD_WG];                                                       \
    const int l = get_local_id(0);                                                  \
    const int g = get_group_id(0) + g0;                                             \
    const int base = g * UPD_BLOCK + l;                                             \
    float rr = 0.0f;                                                                \
    _Pragma("unroll")                                                               \
    for (int t = 0; t < UPD_ITEMS; ++t) {                                           \
        const int c = base + UPD_WG * t;                                            \
        if (IN_RANGE(c)) {                                                          \
            x[c] += alpha * p[c];                                                   \
            const float rn = r[c] - alpha * q[c];                                   \
            r[c] = rn;                                                              \
            rr += rn * rn;                                                          \
        }                                                                           \
    }                                                                               \
    sh[l] = rr;                                                                     \
    barrier(CLK_LOCAL_MEM_FENCE);                                                   \
    if (l == 0) {  /* 8 independent chains: a single one is latency-bound */        \
        float a[8] = {0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};              \
        for (int t = 0; t < UPD_WG; t += 8)                                         \
            for (int u = 0; u < 8; ++u)                                             \
                a[u] += sh[t + u];                                                  \
        part[g] = ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7])); \
    }                                                                               \
}
#define IN_N(c) ((c) < n)
#define ALWAYS(c) 1
UPDATE_SOLUTION(update_solution, IN_N)
UPDATE_SOLUTION(update_solution_full, ALWAYS)
#undef IN_N
#undef ALWAYS

/* The same update in the chunk layout of kernels/reduce.cl (CPU devices): work-item g
 * alone updates the RED_CHUNK cells from g * RED_CHUNK as float8 vectors and adds their
 * r.r in four chains per lane into part[g]; one launch, no barrier (PressureSolver
 * takes the layout of its Reducer). Each cell's x and r are computed by the expressions
 * of update_solution, so only the sum's order differs between the two layouts. */
#ifndef RED_CHUNK
#error "RED_CHUNK is defined once in Python (clfluid/cl/constants.py) and passed as -D by clfluid.cl.load_kernels"
#endif
#if RED_CHUNK % 32 != 0
#error "update_solution_chunk updates RED_CHUNK cells in four chains of float8: RED_CHUNK must be a multiple of 32"
#endif
#define UPD_CHUNK_STEP(o, acc)                                                      \
    do {                                                                            \
        ST8(x + t + (o), LD8(x + t + (o)) + alpha * LD8(p + t + (o)));             \
        const float8 rn_ = LD8(r + t + (o)) - alpha * LD8(q + t + (o));            \
        ST8(r + t + (o), rn_);                                                      \
        (acc) += rn_ * rn_;                                                         \
    } while (0)
__kernel void update_solution_chunk(__global const float* p, __global const float* q,
                                    __global float* x, __global float* r, __global const float* cg,
                                    __global float* part, int n)
{
    if (cg[CG_SKIP] != 0.0f)
        return;
    const float alpha = cg[CG_ALPHA];
    const int g = get_global_id(0), e0 = g * RED_CHUNK;
    p += e0;
    q += e0;
    x += e0;
    r += e0;
    float rr = 0.0f;
    if (e0 + RED_CHUNK <= n) {
        float8 s0 = 0.0f, s1 = 0.0f, s2 = 0.0f, s3 = 0.0f;
        for (int t = 0; t < RED_CHUNK; t += 32) {
            UPD_CHUNK_STEP(0, s0);
            UPD_CHUNK_STEP(8, s1);
            UPD_CHUNK_STEP(16, s2);
            UPD_CHUNK_STEP(24, s3);
        }
        const float8 s = (s0 + s1) + (s2 + s3);
        HSUM8(s, rr);
    } else {
        for (int t = 0; t < n - e0; ++t) {
            x[t] += alpha * p[t];
            const float rn = r[t] - alpha * q[t];
            r[t] = rn;
            rr += rn * rn;
        }
    }
    part[g] = rr;
}

/* Extrapolated warm start: phi <- 2 phi - prev (the linear extrapolation of the last
 * two solutions), prev <- the old phi. Elementwise. */
__kernel void extrapolate_guess(__global float* phi, __global float* prev, int nx, int ny, int nz)
{
    const int c = IDX3(get_global_id(0), get_global_id(1), get_global_id(2), nx, ny);
    const float last = phi[c];
    phi[c] = 2.0f * last - prev[c];
    prev[c] = last;
}

/* r += value on system cells (pure Neumann: projects b onto the range of L). */
__kernel void add_on_system(__global float* r, __global const uchar* mask, float value,
                            int nx, int ny, int nz)
{
    const int c = IDX3(get_global_id(0), get_global_id(1), get_global_id(2), nx, ny);
    r[c] += (mask[c] & M_FACES) ? value : 0.0f;
}

/* Jacobi (diagonal) preconditioner z = r / diag (0 outside the system). */
__kernel void jacobi_precondition(__global const float* r, __global const uchar* mask,
                                  __global float* z, int nx, int ny, int nz)
{
    const int c = IDX3(get_global_id(0), get_global_id(1), get_global_id(2), nx, ny);
    const float d = diag_of(mask[c]);
    z[c] = r[c] / ((d > 0.0f) ? d : 1.0f);
}

/* ------------------------------------------------------------------------------ */
/* Multigrid V-cycle.                                                             */

/* Per level, once per set of flags: smoother weights winv = w / diag and the system
 * indicator sysf (1 in the system, else 0), as floats so that the fine-to-coarse
 * kernels can load them at stride-2 and gather patterns and stay vectorised. */
__kernel void level_weights(__global const uchar* mask, __global float* winv,
                            __global float* sysf, float omega, int nx, int ny, int nz)
{
    const int c = IDX3(get_global_id(0), get_global_id(1), get_global_id(2), nx, ny);
    const float d = diag_of(mask[c]);
    winv[c] = (d > 0.0f) ? omega / d : 0.0f;
    sysf[c] = (d > 0.0f) ? 1.0f : 0.0f;
}

/* Residual after the first smoothing sweep from zero, y = w D^-1 b:
 *     res = b - L y = (1 - w) b_c + sum_coupled winv_n b_n     (0 outside) */
INLINE void smoothed_residual_row(__global const float* b, __global const float* winv,
                                  __global const uchar* mask, __global float* res,
                                  int nx, int ny, int nz, float omega,
                                  ROW_POS, const bool vec, const bool inner)
{
    ROW_PROLOGUE_AT(nx, ny, gx, gy, gz);
    const int sxy = nx * ny, ntot = sxy * nz;
    const intv m = RLU8(mask, c);
    VLOAD_NEIGHBOURS(b, b_)
    VLOAD_NEIGHBOURS(winv, w_)
    const realv y_xl = b_xl * w_xl, y_xh = b_xh * w_xh;
    const realv y_yl = b_yl * w_yl, y_yh = b_yh * w_yh;
    const realv y_zl = b_zl * w_zl, y_zh = b_zh * w_zh;
    STORE(res, c, (1.0f - omega) * RL(b, c) + VCOUPLED_SUM(m, y_));
}
__kernel void smoothed_residual(__global const float* b, __global const float* winv,
                                __global const uchar* mask, __global float* res,
                                int nx, int ny, int nz, float omega)
{
    ROW_DISPATCH(smoothed_residual_row, b, winv, mask, res, nx, ny, nz, omega);
}

/* x + winv (b - L x) at the row vector c (0 outside the system): one damped Jacobi
 * sweep, stored by jacobi_sweep_row, added by jacobi_sweep_add_row; the caller has
 * sxy, ntot, full, nlanes, vec */
#define VJACOBI(x, b, winv, m, res_)                                              \
    realv res_;                                                                   \
    {                                                                             \
        VAPPLY(x, m, lx_);                                                        \
        res_ = FACES_SET(m) ? RL(x, c) + RL(winv, c) * (RL(b, c) - lx_) : (realv)0.0f; \
    }

/* One damped Jacobi sweep  out = x + winv (b - L x)  (0 outside the system). */
INLINE void jacobi_sweep_row(__global const float* x, __global const float* b,
                             __global const float* winv, __global const uchar* mask,
                             __global float* out, int nx, int ny, int nz,
                             ROW_POS, const bool vec, const bool inner)
{
    ROW_PROLOGUE_AT(nx, ny, gx, gy, gz);
    const int sxy = nx * ny, ntot = sxy * nz;
    const intv m = RLU8(mask, c);
    VJACOBI(x, b, winv, m, sweep);
    STORE(out, c, sweep);
}
__kernel void jacobi_sweep(__global const float* x, __global const float* b,
                           __global const float* winv, __global const uchar* mask,
                           __global float* out, int nx, int ny, int nz)
{
    ROW_DISPATCH(jacobi_sweep_row, x, b, winv, mask, out, nx, ny, nz);
}

/* The finest level's last sweep of the preconditioner, z = jacobi_sweep(x) with b = r,
 * and the work-item's partials of r.z and sum(z) (the fused dots: CG's beta and the
 * pure-Neumann mean of z without a pass over r and z). */
INLINE void jacobi_sweep_dots_row(__global const float* x, __global const float* b,
                                  __global const float* winv, __global const uchar* mask,
                                  __global float* out, __global float* bz, __global float* zs,
                                  int nx, int ny, int nz,
                                  ROW_POS, const bool vec, const bool inner)
{
    ROW_PROLOGUE_AT(nx, ny, gx, gy, gz);
    const int sxy = nx * ny, ntot = sxy * nz;
    const intv m = RLU8(mask, c);
    VJACOBI(x, b, winv, m, sweep);
    STORE(out, c, sweep);
    const int item = ROW_ITEM(gx, gy, gz, nx, ny);
    bz[item] = lanes_sum(RL(b, c) * sweep, nlanes);
    zs[item] = lanes_sum(sweep, nlanes);
}
__kernel void jacobi_sweep_dots(__global const float* x, __global const float* b,
                                __global const float* winv, __global const uchar* mask,
                                __global float* out, __global float* bz, __global float* zs,
                                int nx, int ny, int nz)
{
    ROW_DISPATCH(jacobi_sweep_dots_row, x, b, winv, mask, out, bz, zs, nx, ny, nz);
}

/* --- trilinear transfer ---------------------------------------------------------
 * (P e)_f for a fine cell f with parent C: the parent gets weight 27/64, and the
 * coarse neighbours on f's sides 9/64 (moved along one axis), 3/64 (two axes) or
 * 1/64 (three axes). A neighbour N is *usable* when it is inside the coarse grid
 * and in the coarse system; otherwise it stands for s * e(C), with the stand-in
 * sign s = -1 beyond an open face (the interpolant then vanishes at the face, as phi
 * does) and s = +1 beyond a wall or outside the system. Since e is exactly 0 on
 * coarse cells outside the system, and out-of-grid loads are skipped (0),
 *     (P e)_f = pw_f e(C) + sum over f's side neighbours N of w_N e(N)
 * with the parent weight pw_f = 27/64 + sum over the unusable N of w_N s_N, a
 * property of the flags only. parent_weights computes it once per level (with the
 * slow but plain sign logic); the V-cycle kernels are then branch-free: a first
 * version evaluating the signs on the fly spent 60 % of restrict_residual on them.
 */
#define W_0 0.421875f /* 27/64: the parent */
#define W_1 0.140625f /*  9/64: a neighbour along one axis */
#define W_2 0.046875f /*  3/64: along two axes */
#define W_3 0.015625f /*  1/64: along three axes */

INLINE int clampi(int a, int n)
{
    return (a < 0) ? 0 : ((a >= n) ? n - 1 : a);
}

/* stand-in sign of coarse cell (I, J, K): 0 usable, -1 beyond an open face, +1 other */
INLINE float stand_in_sign(__global const float* sysc, int I, int J, int K,
                           int nxc, int nyc, int nzc)
{
    const int inside = (I >= 0) & (I < nxc) & (J >= 0) & (J < nyc) & (K >= 0) & (K < nzc);
    const float s = sysc[IDX3(clampi(I, nxc), clampi(J, nyc), clampi(K, nzc), nxc, nyc)];
    const int open_out = ((I < 0) & (BC_XLO == BC_OPEN)) | ((I >= nxc) & (BC_XHI == BC_OPEN))
                       | ((J < 0) & (BC_YLO == BC_OPEN)) | ((J >= nyc) & (BC_YHI == BC_OPEN))
                       | ((K < 0) & (BC_ZLO == BC_OPEN)) | ((K >= nzc) & (BC_ZHI == BC_OPEN));
    return (inside & (s > 0.0f)) ? 0.0f : (open_out ? -1.0f : 1.0f);
}

/* Setup, per fine level: pw_f (0 outside the fine system). sysc: coarse sysf. */
__kernel void parent_weights(__global const uchar* mask, __global const float* sysc,
                             __global float* pw, int nx, int ny, int nz,
                             int nxc, int nyc, int nzc)
{
    const int i = get_global_id(0), j = get_global_id(1), k = get_global_id(2);
    const int I = i >> 1, J = j >> 1, K = k >> 1;
    const int sx = (i & 1) ? 1 : -1, sy = (j & 1) ? 1 : -1, sz = (k & 1) ? 1 : -1;
#define SG(a, b, c) stand_in_sign(sysc, I + (a), J + (b), K + (c), nxc, nyc, nzc)
    const float w = W_0 + W_1 * (SG(sx, 0, 0) + SG(0, sy, 0) + SG(0, 0, sz))
                  + W_2 * (SG(sx, sy, 0) + SG(sx, 0, sz) + SG(0, sy, sz)) + W_3 * SG(sx, sy, sz);
#undef SG
    const int c = IDX3(i, j, k, nx, ny);
    pw[c] = (mask[c] & M_FACES) ? w : 0.0f;
}

/* Prolongation and the pre-smoothed start of the post-smoothing:
 *     x_f = w D^-1 b_f + (P e)_f      (0 outside the fine system)
 * Work-item (I, j, k) does the two fine cells f = (2I, j, k) and (2I+1, j, k) (the
 * latter only when there is one), children of coarse cell (I, j >> 1, k >> 1):
 * coarse loads are at I-1, I, I+1 with offsets that are the same for all work-items
 * of a vector (j, k fixed), fine accesses at 2I and 2I+1 (a first version with one
 * work-item per fine cell computed i >> 1 per lane and ran on gathers). No store is
 * conditional per lane: `prolong` runs over the complete pairs as vectors, and for an
 * odd nx the last work-item of each row does the last fine column with prolong_at. */
INLINE void prolong_at(__global const float* b, __global const float* winv,
                       __global const uchar* mask, __global const float* pw,
                       __global const float* ec, __global float* x,
                       int nx, int ny, int nz, int nxc, int nyc, int nzc,
                       const int I, const int j, const int k, const int pair)
{
    const int J = j >> 1, K = k >> 1;
    const int C = IDX3(I, J, K, nxc, nyc);
    /* the coarse neighbours on the fine cells' y and z sides (s); along x, m and p */
    const int Js = (j & 1) ? J + 1 : J - 1, Ks = (k & 1) ? K + 1 : K - 1;
    const int in_m = I > 0, in_p = I + 1 < nxc;
    const int in_y = (Js >= 0) & (Js < nyc), in_z = (Ks >= 0) & (Ks < nzc);
    const int dy = (Js - J) * nxc, dz = (Ks - K) * nxc * nyc;
    /* e at the 3 x 2 x 2 coarse points, 0 outside the grid (guarded loads) */
    const float e_0 = ec[C];
    const float e_m = in_m ? ec[C - 1] : 0.0f, e_p = in_p ? ec[C + 1] : 0.0f;
    const float e_y = in_y ? ec[C + dy] : 0.0f;
    const float e_my = (in_m & in_y) ? ec[C - 1 + dy] : 0.0f;
    const float e_py = (in_p & in_y) ? ec[C + 1 + dy] : 0.0f;
    const float e_z = in_z ? ec[C + dz] : 0.0f;
    const float e_mz = (in_m & in_z) ? ec[C - 1 + dz] : 0.0f;
    const float e_pz = (in_p & in_z) ? ec[C + 1 + dz] : 0.0f;
    const float e_yz = (in_y & in_z) ? ec[C + dy + dz] : 0.0f;
    const float e_myz = (in_m & in_y & in_z) ? ec[C - 1 + dy + dz] : 0.0f;
    const float e_pyz = (in_p & in_y & in_z) ? ec[C + 1 + dy + dz] : 0.0f;
    /* the parts shared by both children: moves along y and z only */
    const float yz = W_1 * (e_y + e_z) + W_2 * e_yz;
    const int f = IDX3(2 * I, j, k, nx, ny);
    const float pe_m = pw[f] * e_0 + yz + W_1 * e_m + W_2 * (e_my + e_mz) + W_3 * e_myz;
    x[f] = (mask[f] & M_FACES) ? b[f] * winv[f] + pe_m : 0.0f;
    if (pair) { /* a constant after inlining */
        const float pe_p = pw[f + 1] * e_0 + yz + W_1 * e_p + W_2 * (e_py + e_pz) + W_3 * e_pyz;
        x[f + 1] = (mask[f + 1] & M_FACES) ? b[f + 1] * winv[f + 1] + pe_p : 0.0f;
    }
}

/* The pairs as explicit vectors (common.h): work-item (I0 / VW, j, k) does the coarse
 * columns I = I0 .. I0 + VW - 1, i.e. the 2 VW consecutive fine cells from 2 I0, read
 * as one vector of 2 VW and split into the even (2I) and odd (2I+1) children, written
 * back interleaved; the coarse neighbours along x (I-1, I+1) are gathered, clamped,
 * selected 0 outside the grid. The arithmetic is prolong_at's, in its order. PoCL's
 * implicit vectorisation left the pair loop scalar on AVX2 Zen (stride-2 accesses). */
#if VW == 1
#define VW2 2
#define INTERLEAVE(a, b) ((float2)((a), (b)))
#define UCHAR_TO_INTV(x) ((int)(x))
#elif VW == 2
#define VW2 4
#define INTERLEAVE(a, b) __builtin_shufflevector((a), (b), 0, 2, 1, 3)
#elif VW == 4
#define VW2 8
#define INTERLEAVE(a, b) __builtin_shufflevector((a), (b), 0, 4, 1, 5, 2, 6, 3, 7)
#elif VW == 8
#define VW2 16
#define INTERLEAVE(a, b) __builtin_shufflevector((a), (b), 0, 8, 1, 9, 2, 10, 3, 11, 4, 12, 5, 13, 6, 14, 7, 15)
#endif
#ifndef UCHAR_TO_INTV
#define UCHAR_TO_INTV(x) CAT(convert_int, VW)(x)
#endif
typedef CAT(float, VW2) realv2;
/* unaligned vectors of the 2 VW children (not vloadN/vstoreN: common.h, VLOAD) */
typedef float realv2_u __attribute__((ext_vector_type(VW2), aligned(4)));
typedef uchar ucharv2_u __attribute__((ext_vector_type(VW2), aligned(1)));

INLINE void prolong_pairs(__global const float* b, __global const float* winv,
                          __global const uchar* mask, __global const float* pw,
                          __global const float* ec, __global float* x,
                          int nx, int ny, int nz, int nxc, int nyc, int nzc, ROW_POS,
                          const bool vec)
{
    const int npairs = nx / 2;
    const int I0 = gx * VW, j = gy, k = gz;
    if (I0 >= npairs) return; /* padding work-items */
    const int nlanes = npairs - I0 < VW ? npairs - I0 : VW;
    const bool full = nlanes == VW;
    const intv I = MINF((intv)I0 + LANES, (intv)(npairs - 1));
    const int J = j >> 1, K = k >> 1;
    const intv C = IDX3(I, J, K, nxc, nyc);
    const int Js = (j & 1) ? J + 1 : J - 1, Ks = (k & 1) ? K + 1 : K - 1;
    const intv in_m = I > 0, in_p = I + 1 < nxc;
    const int in_y = (Js >= 0) & (Js < nyc), in_z = (Ks >= 0) & (Ks < nzc);
    const int dy = (Js - J) * nxc, dz = (Ks - K) * nxc * nyc;
    const intv Cm = in_m ? C - 1 : C, Cp = in_p ? C + 1 : C; /* in bounds */
    const realv zero = (realv)0.0f;
    /* vec (prolong_fits): every vector read below lies inside its array, so the coarse
     * values at C + o (o: -1, 0, 1 along x, plus the y and z offsets) are unaligned
     * vectors from LANE0(C) + o, and the children whole vectors of 2 VW; selected 0
     * outside the grid like the gathers (the lanes past a row's end read the next row
     * and are never stored). Else clamped gathers. */
#if VW > 1
#define E_LD(idx, o) (vec ? VLOAD(ec + LANE0(C) + (o)) : GATHER(ec, idx))
#else
#define E_LD(idx, o) (ec[idx])
#endif
#define E_M(o) (in_m ? E_LD(Cm + (o), (o) - 1) : zero)
#define E_P(o) (in_p ? E_LD(Cp + (o), (o) + 1) : zero)
#define E_0(o) E_LD(C + (o), o)
    /* e at the 3 x 2 x 2 coarse points, 0 outside the grid */
    const realv e_0 = E_0(0);
    const realv e_m = E_M(0), e_p = E_P(0);
    const realv e_y = in_y ? E_0(dy) : zero;
    const realv e_my = in_y ? E_M(dy) : zero;
    const realv e_py = in_y ? E_P(dy) : zero;
    const realv e_z = in_z ? E_0(dz) : zero;
    const realv e_mz = in_z ? E_M(dz) : zero;
    const realv e_pz = in_z ? E_P(dz) : zero;
    const realv e_yz = (in_y & in_z) ? E_0(dy + dz) : zero;
    const realv e_myz = (in_y & in_z) ? E_M(dy + dz) : zero;
    const realv e_pyz = (in_y & in_z) ? E_P(dy + dz) : zero;
#undef E_0
#undef E_M
#undef E_P
#undef E_LD
    const realv yz = W_1 * (e_y + e_z) + W_2 * e_yz;
    /* the children: even 2I, odd 2I+1 */
    const int fb = IDX3(2 * I0, j, k, nx, ny);
    const intv f = fb + 2 * (I - I0);
    realv pw_e, pw_o, b_e, b_o, wi_e, wi_o;
    intv m_e, m_o;
    if (vec) {
        const realv2 p2 = *(const __global realv2_u *)(pw + fb);
        const realv2 b2 = *(const __global realv2_u *)(b + fb);
        const realv2 w2 = *(const __global realv2_u *)(winv + fb);
        const ucharv2_u m2 = *(const __global ucharv2_u *)(mask + fb);
        pw_e = p2.even; pw_o = p2.odd; b_e = b2.even; b_o = b2.odd;
        wi_e = w2.even; wi_o = w2.odd;
        m_e = UCHAR_TO_INTV(m2.even); m_o = UCHAR_TO_INTV(m2.odd);
    } else {
        pw_e = GATHER(pw, f); pw_o = GATHER(pw, f + 1);
        b_e = GATHER(b, f); b_o = GATHER(b, f + 1);
        wi_e = GATHER(winv, f); wi_o = GATHER(winv, f + 1);
        m_e = GATHER_INT(mask, f); m_o = GATHER_INT(mask, f + 1);
    }
    const realv pe_m = pw_e * e_0 + yz + W_1 * e_m + W_2 * (e_my + e_mz) + W_3 * e_myz;
    const realv x_e = ((m_e & (int)M_FACES) != 0) ? b_e * wi_e + pe_m : zero;
    const realv pe_p = pw_o * e_0 + yz + W_1 * e_p + W_2 * (e_py + e_pz) + W_3 * e_pyz;
    const realv x_o = ((m_o & (int)M_FACES) != 0) ? b_o * wi_o + pe_p : zero;
    if (full) {
        *(__global realv2_u *)(x + fb) = INTERLEAVE(x_e, x_o);
    } else {
        for (int l = 0; l < nlanes; ++l) {
            x[fb + 2 * l] = ((const float *)&x_e)[l];
            x[fb + 2 * l + 1] = ((const float *)&x_o)[l];
        }
    }
}

/* Whether prolong_pairs' vector reads of work-item (gx, gy, gz) stay inside the arrays:
 * the coarse ones from C - 1 (and the row and slice before) to C + VW (and after),
 * the children 2 VW from the first. */
INLINE bool prolong_fits(int nx, int ny, int nz, int nxc, int nyc, int nzc, ROW_POS)
{
    const int c0 = IDX3(gx * VW, gy >> 1, gz >> 1, nxc, nyc), sc = nxc * nyc;
    return c0 - 1 - nxc - sc >= 0 && c0 + VW + 1 + nxc + sc <= sc * nzc
        && IDX3(2 * gx * VW, gy, gz, nx, ny) + 2 * VW <= nx * ny * nz;
}

INLINE void prolong_row(__global const float* b, __global const float* winv,
                        __global const uchar* mask, __global const float* pw,
                        __global const float* ec, __global float* x,
                        int nx, int ny, int nz, int nxc, int nyc, int nzc, ROW_POS)
{
    /* the last work-item of the row (the only one when there is no pair) */
    if ((nx & 1) && gx == MAXF((nx / 2 + VW - 1) / VW, 1) - 1)
        prolong_at(b, winv, mask, pw, ec, x, nx, ny, nz, nxc, nyc, nzc, nxc - 1, gy, gz, 0);
    if (VW == 1 || prolong_fits(nx, ny, nz, nxc, nyc, nzc, gx, gy, gz))
        prolong_pairs(b, winv, mask, pw, ec, x, nx, ny, nz, nxc, nyc, nzc, gx, gy, gz, true);
    else
        prolong_pairs(b, winv, mask, pw, ec, x, nx, ny, nz, nxc, nyc, nzc, gx, gy, gz, false);
}

/* NDRange (max(ceil((nx / 2) / VW), 1), ny, nz) (PressureSolver's prolong_nd) */
__kernel void prolong(__global const float* b, __global const float* winv,
                      __global const uchar* mask, __global const float* pw,
                      __global const float* ec, __global float* x,
                      int nx, int ny, int nz, int nxc, int nyc, int nzc)
{
    prolong_row(b, winv, mask, pw, ec, x, nx, ny, nz, nxc, nyc, nzc,
                get_global_id(0), get_global_id(1), get_global_id(2));
}

/* Restriction bc = scale * P^T res, one lane per coarse cell C (fine loads at
 * 2C + const: stride 2), NDRange (ceil(nxc / VW), nyc, nzc). Column C of P holds the parent weight pw_f of each child
 * f, and for every other fine cell of the 4 x 4 x 4 block 2C-1 .. 2C+2 (the ring),
 * which has C as a side neighbour, the separable weight 3/4 (child) or 1/4 (ring)
 * per axis, provided C is usable: C in the coarse system, else bc = 0 anyway.
 * res is 0 outside the fine system; cells outside the fine grid are skipped. */
INLINE void restrict_residual_row(__global const float* res, __global const float* pw,
                                  __global const float* sysc, __global float* bc,
                                  int nx, int ny, int nz, int nxc, int nyc, int nzc, float scale,
                                  ROW_POS)
{
    /* explicit vectors (common.h): work-item (I0 / VW, J, K) does the VW coarse cells
     * I = I0 .. I0 + VW - 1 of a row; the stride-2 fine loads are gathers, which
     * PoCL's implicit vectorisation left scalar where gathers are slow (AVX2 Zen) */
    const int I0 = gx * VW, J = gy, K = gz;
    if (I0 >= nxc) return; /* padding work-items */
    const int nlanes = nxc - I0 < VW ? nxc - I0 : VW;
    const bool full = nlanes == VW;
    (void)full; (void)nlanes;
    const intv I = MINF((intv)I0 + LANES, (intv)(nxc - 1));
    const intv C = IDX3(I, J, K, nxc, nyc);
    const int sxy = nx * ny;
    const intv f0 = IDX3(2 * I, 2 * J, 2 * K, nx, ny);
    /* fine offsets -1, 0, 1, 2 along each axis: names n, 0, 1, 2; along x per lane (a
     * lane outside the fine grid reads a clamped cell and selects 0), along y and z
     * uniform over the work-item (a row outside contributes 0 without a load) */
    const intv in_xn = I > 0, in_x1 = 2 * I + 1 < nx, in_x2 = 2 * I + 2 < nx;
    const int in_yn = J > 0, in_y0 = 1, in_y1 = 2 * J + 1 < ny, in_y2 = 2 * J + 2 < ny;
    const int in_zn = K > 0, in_z0 = 1, in_z1 = 2 * K + 1 < nz, in_z2 = 2 * K + 2 < nz;
    const intv off_xn = MAXF(2 * I - 1, (intv)0) - 2 * I, off_x0 = (intv)0;
    const intv off_x1 = MINF(2 * I + 1, (intv)(nx - 1)) - 2 * I;
    const intv off_x2 = MINF(2 * I + 2, (intv)(nx - 1)) - 2 * I;
    const int off_yn = -nx, off_y0 = 0, off_y1 = nx, off_y2 = 2 * nx;
    const int off_zn = -sxy, off_z0 = 0, off_z1 = sxy, off_z2 = 2 * sxy;
    /* The fine values of one row (b, c) of the block: r<a>_<bc> = res at x offset a
     * (n = -1, 0, 1, 2) of every lane, 0 outside the grid. Each row is read as three
     * unaligned vectors of 2 VW (from 2 I0 - 2, 2 I0, 2 I0 + 2), whose odd and even
     * lanes are the values the gathers would read (so the same bits, for 3 loads
     * instead of 4 VW); the lanes outside the grid are selected 0 as the gathers' are.
     * Lanes clamped onto the end of the row read past it (into the next row: never
     * stored). Only a row whose vectors would leave the array is gathered. */
    const int nfine = sxy * nz;
#define IN_X_n(v) (in_xn ? (v) : (realv)0.0f)
#define IN_X_0(v) (v)
#define IN_X_1(v) (in_x1 ? (v) : (realv)0.0f)
#define IN_X_2(v) (in_x2 ? (v) : (realv)0.0f)
#define GATHER_X(arr, a, o) IN_X_##a(GATHER(arr, f0 + off_x##a + (o)))
#define V2(arr, o) (*(const __global realv2_u *)((arr) + LANE0(f0) + (o)))
#define IN_ARRAY(o) (LANE0(f0) + (o) >= 2 && LANE0(f0) + (o) + 2 * VW + 2 <= nfine)
#define ROW(b, c)                                                                   \
    realv rn_##b##c = (realv)0.0f, r0_##b##c = (realv)0.0f;                         \
    realv r1_##b##c = (realv)0.0f, r2_##b##c = (realv)0.0f;                         \
    if (in_y##b & in_z##c) {                                                        \
        const int o_ = off_y##b + off_z##c;                                         \
        if (IN_ARRAY(o_)) {                                                         \
            const realv2 v0_ = V2(res, o_);                                         \
            r0_##b##c = v0_.even; r1_##b##c = IN_X_1(v0_.odd);                      \
            rn_##b##c = IN_X_n(V2(res, o_ - 2).odd);                                \
            r2_##b##c = IN_X_2(V2(res, o_ + 2).even);                               \
        } else {                                                                    \
            rn_##b##c = GATHER_X(res, n, o_); r0_##b##c = GATHER_X(res, 0, o_);     \
            r1_##b##c = GATHER_X(res, 1, o_); r2_##b##c = GATHER_X(res, 2, o_);     \
        }                                                                           \
    }
#define PW_ROW(b, c)                                                                \
    realv p0_##b##c = (realv)0.0f, p1_##b##c = (realv)0.0f;                         \
    if (in_y##b & in_z##c) {                                                        \
        const int o_ = off_y##b + off_z##c;                                         \
        if (IN_ARRAY(o_)) {                                                         \
            const realv2 v0_ = V2(pw, o_);                                          \
            p0_##b##c = v0_.even; p1_##b##c = IN_X_1(v0_.odd);                      \
        } else {                                                                    \
            p0_##b##c = GATHER_X(pw, 0, o_); p1_##b##c = GATHER_X(pw, 1, o_);       \
        }                                                                           \
    }
    ROW(n, n) ROW(0, n) ROW(1, n) ROW(2, n)
    ROW(n, 0) ROW(0, 0) ROW(1, 0) ROW(2, 0)
    ROW(n, 1) ROW(0, 1) ROW(1, 1) ROW(2, 1)
    ROW(n, 2) ROW(0, 2) ROW(1, 2) ROW(2, 2)
    PW_ROW(0, 0) PW_ROW(1, 0) PW_ROW(0, 1) PW_ROW(1, 1)
#define RES(a, b, c) r##a##_##b##c
#define PW(a, b, c) p##a##_##b##c
    /* ring weight 1/4 per axis where the fine cell is outside the children */
#define ROW_RING(b, c) (0.25f * (RES(n, b, c) + RES(2, b, c)))
#define ROW_ALL(b, c) (ROW_RING(b, c) + 0.75f * (RES(0, b, c) + RES(1, b, c)))
    /* rows through the children (b, c in {0, 1}) without the children themselves */
#define PLANE_ALL(c) (0.25f * (ROW_ALL(n, c) + ROW_ALL(2, c)) + 0.75f * (ROW_ALL(0, c) + ROW_ALL(1, c)))
#define PLANE_INNER_RING(c) (0.25f * (ROW_ALL(n, c) + ROW_ALL(2, c)) + 0.75f * (ROW_RING(0, c) + ROW_RING(1, c)))
    const realv ring = 0.25f * (PLANE_ALL(n) + PLANE_ALL(2))
                     + 0.75f * (PLANE_INNER_RING(0) + PLANE_INNER_RING(1));
    const realv children = PW(0, 0, 0) * RES(0, 0, 0) + PW(1, 0, 0) * RES(1, 0, 0)
                         + PW(0, 1, 0) * RES(0, 1, 0) + PW(1, 1, 0) * RES(1, 1, 0)
                         + PW(0, 0, 1) * RES(0, 0, 1) + PW(1, 0, 1) * RES(1, 0, 1)
                         + PW(0, 1, 1) * RES(0, 1, 1) + PW(1, 1, 1) * RES(1, 1, 1);
#undef PLANE_INNER_RING
#undef PLANE_ALL
#undef ROW_ALL
#undef ROW_RING
#undef RES
#undef PW
#undef ROW
#undef PW_ROW
#undef V2
#undef IN_ARRAY
#undef GATHER_X
#undef IN_X_n
#undef IN_X_0
#undef IN_X_1
#undef IN_X_2
    /* sysc is exactly 0 or 1; a select here made the compiler branch around the whole
     * computation, which it then failed to vectorise */
    STORE(bc, C, LOADC(sysc, C) * scale * (ring + children));
}

__kernel void restrict_residual(__global const float* res, __global const float* pw,
                                __global const float* sysc, __global float* bc,
                                int nx, int ny, int nz, int nxc, int nyc, int nzc, float scale)
{
    restrict_residual_row(res, pw, sysc, bc, nx, ny, nz, nxc, nyc, nzc, scale,
                          get_global_id(0), get_global_id(1), get_global_id(2));
}

/* W-cycle, second visit of a coarse level: its right-hand side
 * out = b - L x (0 outside the system) ... */
INLINE void residual_row(__global const float* b, __global const float* x,
                         __global const uchar* mask, __global float* out, int nx, int ny, int nz,
                         ROW_POS, const bool vec, const bool inner)
{
    ROW_PROLOGUE_AT(nx, ny, gx, gy, gz);
    const int sxy = nx * ny, ntot = sxy * nz;
    const intv m = RLU8(mask, c);
    VAPPLY(x, m, lx);
    STORE(out, c, FACES_SET(m) ? RL(b, c) - lx : (realv)0.0f);
}
__kernel void residual(__global const float* b, __global const float* x,
                       __global const uchar* mask, __global float* out, int nx, int ny, int nz)
{
    ROW_DISPATCH(residual_row, b, x, mask, out, nx, ny, nz);
}

/* ... and, instead of the last jacobi_sweep of that second visit,
 * x += t + winv (b - L t): the sweep and the addition of its result in one pass. */
INLINE void jacobi_sweep_add_row(__global const float* t, __global const float* b,
                                 __global const float* winv, __global const uchar* mask,
                                 __global float* x, int nx, int ny, int nz,
                                 ROW_POS, const bool vec, const bool inner)
{
    ROW_PROLOGUE_AT(nx, ny, gx, gy, gz);
    const int sxy = nx * ny, ntot = sxy * nz;
    const intv m = RLU8(mask, c);
    VJACOBI(t, b, winv, m, sweep);
    STORE(x, c, RL(x, c) + sweep);
}
__kernel void jacobi_sweep_add(__global const float* t, __global const float* b,
                               __global const float* winv, __global const uchar* mask,
                               __global float* x, int nx, int ny, int nz)
{
    ROW_DISPATCH(jacobi_sweep_add_row, t, b, winv, mask, x, nx, ny, nz);
}

/* Coarsest level: x = A^+ b with the (pseudo-)inverse precomputed on the host as a
 * dense symmetric matrix, rows padded to a multiple of 8 with zeros (n8 columns).
 * Work-item g computes rows 8g .. 8g+7 with explicit float8 arithmetic: PoCL does
 * not vectorise a loop inside a kernel across work-items, so a row-per-work-item
 * loop ran scalar. A is symmetric, so column `col` of the rows is the contiguous
 * row `col` of the matrix (an unaligned float8 read, LD8 of common.h). */
INLINE void dense_rows(__global const float* ainv, __global const float* b,
                       __global float* x, int n, int n8, const int g)
{
    float8 acc = (float8)(0.0f);
    for (int col = 0; col < n; ++col)
        acc += LD8(ainv + (size_t)col * n8 + 8 * g) * b[col];
    const int row = 8 * g;
    /* store only the rows that exist */
    const float r[8] = {acc.s0, acc.s1, acc.s2, acc.s3, acc.s4, acc.s5, acc.s6, acc.s7};
    for (int t = 0; t < 8; ++t)
        if (row + t < n)
            x[row + t] = r[t];
}

__kernel void dense_solve(__global const float* ainv, __global const float* b,
                          __global float* x, int n, int n8)
{
    dense_rows(ainv, b, x, n, n8, get_global_id(0));
}

/* A whole visit of the last level above the coarsest, by one work-item: the cycle's
 * steps on level f (fine, nx x ny x nz) and the dense solve on level c (the coarsest),
 *   1. t = smoothed_residual(b),   2. bc = restrict(t),   3. ec = A^+ bc,
 *   4. t = w D^-1 b + P ec (prolong),
 *   5. x = jacobi_sweep(t) or, accumulate, x += jacobi_sweep(t)
 * with the row functions of the separate launches, looped over their row vectors, in
 * the same order: the same bits. On those small levels (13 x 13 x 7 at both paper
 * grids) each launch computed for a few microseconds and cost ~20 us of the device's
 * time between launches; a visit was 6 launches, 8 visits a cycle (W). */
#define FOR_ROWS(gxn, rows_, ny_, body)                                           \
    for (int r_ = 0; r_ < (rows_); ++r_)                                          \
        for (int g_ = 0; g_ < (gxn); ++g_) {                                      \
            const int gy_ = r_ % (ny_), gz_ = r_ / (ny_);                         \
            body;                                                                 \
        }
/* A visit's steps on its own level f, looped over the row vectors: down, 1 and 2 (t =
 * the smoothed residual of b, restricted into bc on the level below); up, 4 and 5 (t =
 * w D^-1 b + P ec, then the sweep into x, or added to x). */
INLINE void visit_down(__global const float* b, __global const float* winv, __global const uchar* mask,
                       __global float* t, __global const float* pw, __global const float* sysc,
                       __global float* bc, int nx, int ny, int nz, int nxc, int nyc, int nzc,
                       float omega, float scale)
{
    FOR_ROWS((nx + VW - 1) / VW, ny * nz, ny,
             ROW_DISPATCH_AT(g_, gy_, gz_, smoothed_residual_row, b, winv, mask, t, nx, ny, nz, omega));
    FOR_ROWS((nxc + VW - 1) / VW, nyc * nzc, nyc,
             restrict_residual_row(t, pw, sysc, bc, nx, ny, nz, nxc, nyc, nzc, scale, g_, gy_, gz_));
}
INLINE void visit_up(__global const float* b, __global const float* winv, __global const uchar* mask,
                     __global const float* pw, __global const float* ec, __global float* t, __global float* x,
                     int nx, int ny, int nz, int nxc, int nyc, int nzc, int accumulate)
{
    const int rows = ny * nz, gx_cells = (nx + VW - 1) / VW;
    FOR_ROWS(MAXF((nx / 2 + VW - 1) / VW, 1), rows, ny,
             prolong_row(b, winv, mask, pw, ec, t, nx, ny, nz, nxc, nyc, nzc, g_, gy_, gz_));
    if (accumulate) {
        FOR_ROWS(gx_cells, rows, ny, ROW_DISPATCH_AT(g_, gy_, gz_, jacobi_sweep_add_row, t, b, winv, mask, x, nx, ny, nz));
    } else {
        FOR_ROWS(gx_cells, rows, ny, ROW_DISPATCH_AT(g_, gy_, gz_, jacobi_sweep_row, t, b, winv, mask, x, nx, ny, nz));
    }
}
/* the residual b2 = b - L x of a level, looped over its row vectors */
INLINE void visit_residual(__global const float* b, __global const float* x, __global const uchar* mask,
                           __global float* b2, int nx, int ny, int nz)
{
    FOR_ROWS((nx + VW - 1) / VW, ny * nz, ny, ROW_DISPATCH_AT(g_, gy_, gz_, residual_row, b, x, mask, b2, nx, ny, nz));
}

INLINE void visit_above_coarsest(__global const float* b, __global float* x, __global float* t,
                                 __global const float* winv, __global const uchar* mask,
                                 __global const float* pw, __global const float* sysc,
                                 __global float* bc, __global float* ec, __global const float* ainv,
                                 int nx, int ny, int nz, int nxc, int nyc, int nzc,
                                 float omega, float scale, int n8, int accumulate)
{
    visit_down(b, winv, mask, t, pw, sysc, bc, nx, ny, nz, nxc, nyc, nzc, omega, scale);
    for (int g_ = 0; g_ < n8 / 8; ++g_)
        dense_rows(ainv, bc, ec, nxc * nyc * nzc, n8, g_);
    visit_up(b, winv, mask, pw, ec, t, x, nx, ny, nz, nxc, nyc, nzc, accumulate);
}

/* One work-item (global size 1): the visit above, and with twice != 0 (the W-cycle's
 * two visits from the level above) also b2 = b - L x (residual) and a second,
 * accumulating visit on b2: the 14 launches of the two visits in one. */
__kernel void coarse_visit(__global const float* b, __global float* x, __global float* t,
                           __global const float* winv, __global const uchar* mask,
                           __global const float* pw, __global const float* sysc,
                           __global float* bc, __global float* ec, __global const float* ainv,
                           __global float* b2, int nx, int ny, int nz, int nxc, int nyc, int nzc,
                           float omega, float scale, int n8, int accumulate, int twice)
{
    visit_above_coarsest(b, x, t, winv, mask, pw, sysc, bc, ec, ainv, nx, ny, nz, nxc, nyc, nzc,
                         omega, scale, n8, accumulate);
    if (twice) {
        visit_residual(b, x, mask, b2, nx, ny, nz);
        visit_above_coarsest(b2, x, t, winv, mask, pw, sysc, bc, ec, ainv, nx, ny, nz, nxc, nyc, nzc,
                             omega, scale, n8, 1);
    }
}
/* A whole visit of the level two above the coarsest (f), by one work-item: its steps
 * as in visit_above_coarsest, with the visit of the level below it (m, the level above
 * the coarsest) done in between as coarse_visit does it, twice for the W-cycle (twice_m):
 *   1. t = smoothed_residual(b),   2. bm = restrict(t),
 *   3. the visit of m on bm into xm (and, twice_m, bm2 = bm - L xm and an accumulating
 *      second visit on bm2),
 *   4. t = w D^-1 b + P xm (prolong),  5. x = jacobi_sweep(t) or x += it (accumulate).
 * The same row functions in the same order as the separate launches: the same bits.
 * On levels of a few thousand cells (25 x 25 x 13 at the paper's wind grid) its ~22
 * launches a W-cycle visit cost more between kernels than their work. */
INLINE void visit_two_above_coarsest(__global const float* b, __global float* x, __global float* t,
                                     __global const float* winv, __global const uchar* mask,
                                     __global const float* pw, __global const float* sysm,
                                     __global float* bm, __global float* xm, __global float* tm,
                                     __global const float* winvm, __global const uchar* maskm,
                                     __global const float* pwm, __global float* bm2,
                                     __global const float* sysc, __global float* bc, __global float* ec,
                                     __global const float* ainv,
                                     int nx, int ny, int nz, int nxm, int nym, int nzm,
                                     int nxc, int nyc, int nzc, float omega, float scale, int n8,
                                     int accumulate, int twice_m)
{
    visit_down(b, winv, mask, t, pw, sysm, bm, nx, ny, nz, nxm, nym, nzm, omega, scale);
    visit_above_coarsest(bm, xm, tm, winvm, maskm, pwm, sysc, bc, ec, ainv, nxm, nym, nzm, nxc, nyc, nzc,
                         omega, scale, n8, 0);
    if (twice_m) {
        visit_residual(bm, xm, maskm, bm2, nxm, nym, nzm);
        visit_above_coarsest(bm2, xm, tm, winvm, maskm, pwm, sysc, bc, ec, ainv, nxm, nym, nzm, nxc, nyc, nzc,
                             omega, scale, n8, 1);
    }
    visit_up(b, winv, mask, pw, xm, t, x, nx, ny, nz, nxm, nym, nzm, accumulate);
}

/* One work-item (global size 1): the visit above, and with twice != 0 (the W-cycle's
 * two visits from the level above) b2 = b - L x and a second, accumulating visit on b2. */
__kernel void coarse_visit2(__global const float* b, __global float* x, __global float* t,
                            __global const float* winv, __global const uchar* mask,
                            __global const float* pw, __global float* b2, __global const float* sysm,
                            __global float* bm, __global float* xm, __global float* tm,
                            __global const float* winvm, __global const uchar* maskm,
                            __global const float* pwm, __global float* bm2,
                            __global const float* sysc, __global float* bc, __global float* ec,
                            __global const float* ainv,
                            int nx, int ny, int nz, int nxm, int nym, int nzm, int nxc, int nyc, int nzc,
                            float omega, float scale, int n8, int accumulate, int twice, int twice_m)
{
    visit_two_above_coarsest(b, x, t, winv, mask, pw, sysm, bm, xm, tm, winvm, maskm, pwm, bm2, sysc, bc, ec,
                             ainv, nx, ny, nz, nxm, nym, nzm, nxc, nyc, nzc, omega, scale, n8, accumulate,
                             twice_m);
    if (twice) {
        visit_residual(b, x, mask, b2, nx, ny, nz);
        visit_two_above_coarsest(b2, x, t, winv, mask, pw, sysm, bm, xm, tm, winvm, maskm, pwm, bm2, sysc, bc,
                                 ec, ainv, nx, ny, nz, nxm, nym, nzm, nxc, nyc, nzc, omega, scale, n8, 1,
                                 twice_m);
    }
}
#undef FOR_ROWS
