/* A guided in-between (issue 21): a coarse simulation of the target parameter (the
 * guide) sets the large-scale smoke, the deformed and blended inputs (the in-between)
 * add fine structure (clfluid/deform/guide.py). With g the guide frame and I the
 * in-between, per cell of the inputs' grid:
 *
 *     out = max(0, R g + a (R g - R G_s g) + lam (I - G_d I) (R G_d g + eps) / (G_d I + eps))
 *
 * R: trilinear resampling from the guide's grid (resample_pair_x, resample_pair_y,
 * combine_guided); G_s, G_d: Gaussian blurs (blur_x, blur_y, blur_z, separable), those
 * of g on the guide's own grid (a few times fewer cells; sigma in its cells), both in
 * the same passes (blur_pair_*), that of I on the inputs' grid, its last pass (z) in
 * combine_guided. R g + a (R g -
 * R G_s g) is an unsharp mask that gives back some of the contrast the coarse grid
 * smoothed away; the last term is the in-between's structure finer than sigma d, scaled
 * by how much smoke the guide has there relative to the in-between (so the detail sits
 * where the guide puts the smoke, in proportion). Then out is scaled to the guide
 * frame's mass (mass_factor from the partial sums of out, scale_into), on the device:
 * the frame loop does not wait for it.
 *
 * Positions in cell units, cell i's centre at i + 0.5 on either grid; both grids cover
 * the same box, so fine cell i sits at coarse lattice coordinate (i + 0.5) nc / n - 0.5,
 * clamped to [0, nc - 1] (the coarse edge values continue: scipy.ndimage.map_coordinates
 * mode "nearest"). The blur reflects at the grid's faces (d c b a | a b c d | d c b a:
 * scipy.ndimage's "reflect"), its taps up to radius = int(4 sigma + 0.5) cells (SciPy's
 * truncate = 4), the weights normalised on the host.
 */

/* the lower lattice index and weight of fine cell i on a coarse axis of nc cells */
INLINE int coarse_corner(const int i, const int n, const int nc, float *t)
{
    float c = (i + 0.5f) * ((float)nc / (float)n) - 0.5f;
    c = c > 0.0f ? c : 0.0f;
    c = c < (float)(nc - 1) ? c : (float)(nc - 1);
    const int c0 = (int)c;
    *t = c - (float)c0;
    return c0;
}

/* Trilinear resampling R in three linear passes, x, then y, then z, the order of a
 * trilinear lookup's lerps (so the same values): resample_pair_x takes the guide's
 * (nzc, nyc, nxc) cells to (nzc, nyc, nx), resample_pair_y those to (nzc, ny, nx), and
 * combine_guided does the last, along z, as it reads them. Row kernels (common.h: VW
 * cells of a row a work-item, NDRange (ceil(nx / VW), rows, nzc)). */

/* along x: each lane has its own coarse columns (gathered), coarse_corner lane by lane;
 * the two fields of a guide frame (the unsharp mask and G_d g) in one pass */
__kernel void resample_pair_x(__global const float *restrict in1, __global const float *restrict in2,
                              const int nxc, __global float *restrict out1, __global float *restrict out2,
                              const int nx, const int ny, const int nz)
{
    ROW_PROLOGUE_AT(nx, ny, get_global_id(0), get_global_id(1), get_global_id(2));
    realv cx = (TO_REAL(i) + 0.5f) * ((float)nxc / (float)nx) - 0.5f;
    cx = cx > (realv)0.0f ? cx : (realv)0.0f;
    cx = cx < (realv)(float)(nxc - 1) ? cx : (realv)(float)(nxc - 1);
    const intv x0 = TO_INT(cx);
    const realv t = cx - TO_REAL(x0);
    const intv o = IDX3(x0, j, k, nxc, ny);
    const intv d = x0 < (intv)(nxc - 1) ? (intv)1 : (intv)0;
    FULL_SPLIT(const realv lo1 = GATHER(in1, o);
               const realv lo2 = GATHER(in2, o);
               STORE(out1, c, lo1 + t * (GATHER(in1, o + d) - lo1));
               STORE(out2, c, lo2 + t * (GATHER(in2, o + d) - lo2)););
}

/* along y: the two source rows are the same for every lane, whole vectors */
__kernel void resample_pair_y(__global const float *restrict in1, __global const float *restrict in2,
                              const int nc, __global float *restrict out1, __global float *restrict out2,
                              const int nx, const int ny, const int nz)
{
    ROW_PROLOGUE_AT(nx, ny, get_global_id(0), get_global_id(1), get_global_id(2));
    float t;
    const int c0 = coarse_corner(j, ny, nc, &t), d = c0 < nc - 1 ? nx : 0;
    const intv o = IDX3(i, c0, k, nx, nc);
    FULL_SPLIT(const realv lo1 = LOADC(in1, o);
               const realv lo2 = LOADC(in2, o);
               STORE(out1, c, lo1 + t * (LOADC(in1, o + d) - lo1));
               STORE(out2, c, lo2 + t * (LOADC(in2, o + d) - lo2)););
}

#ifndef RADIUS
#define RADIUS 1 /* the blur's taps on either side: clfluid.deform.guide builds one program per sigma */
#endif

/* reflect a (within RADIUS of [0, n - 1]) back into it */
#define REFLECT(a, n) ((a) < 0 ? -(a) - 1 : ((a) >= (n) ? 2 * (n) - 1 - (a) : (a)))

/* y and z: VW cells of a row a work-item (common.h's row kernels, NDRange (ceil(nx /
 * VW), ny, nz)); a tap is the same row vector of another row or slice, reflected at the
 * faces (the same for every lane). */
/* s = the taps of the row vector c along the axis of its index AT (N cells, STRIDE
 * apart), reflected at the faces; the caller has c, full and nlanes (ROW_PROLOGUE_AT) */
#define BLUR_TAPS(s, in, AT, N, STRIDE) BLUR_TAPS_OF(s, in, AT, N, STRIDE, RADIUS, w)
/* the same with the radius R and the weights W given (the pair kernels' second blur) */
#define BLUR_TAPS_OF(s, in, AT, N, STRIDE, R, W)                                        \
    realv s = (realv)0.0f;                                                              \
    {                                                                                   \
        const int n_ = (N), at_ = (AT), stride_ = (STRIDE);                             \
        const intv base_ = c - at_ * stride_;                                           \
        _Pragma("unroll")                                                               \
        for (int t_ = -(R); t_ <= (R); ++t_)                                            \
            s += (W)[t_ + (R)] * LOADC(in, base_ + REFLECT(at_ + t_, n_) * stride_);    \
    }
#define BLUR_AXIS(NAME, AT, N, STRIDE)                                                  \
__kernel void NAME(__global const float *restrict in, __global float *restrict out,      \
                   __constant float *w, const int nx, const int ny, const int nz)        \
{                                                                                       \
    ROW_PROLOGUE_AT(nx, ny, get_global_id(0), get_global_id(1), get_global_id(2));      \
    FULL_SPLIT(BLUR_TAPS(s, in, AT, N, STRIDE)                                          \
               STORE(out, c, s););                                                      \
}
BLUR_AXIS(blur_y, j, ny, nx)
BLUR_AXIS(blur_z, k, nz, nx * ny)

/* The last pass (z) of G_s g, with the unsharp mask applied as it is stored:
 * out = g + a (g - G_s g). It is linear, so R of it is R g + a (R g - R G_s g), the
 * formula's first two terms, with one field resampled instead of two. */
__kernel void blur_z_unsharp(__global const float *restrict in, __global const float *restrict g,
                             __global float *restrict out, __constant float *w, const float a,
                             const int nx, const int ny, const int nz)
{
    ROW_PROLOGUE_AT(nx, ny, get_global_id(0), get_global_id(1), get_global_id(2));
    FULL_SPLIT(BLUR_TAPS(s, in, k, nz, nx * ny)
               const realv gc = LOADC(g, c);
               STORE(out, c, gc + a * (gc - s)););
}

/* x: VW cells of a row a work-item (common.h's row kernels, NDRange (ceil(nx / VW), ny,
 * nz)): away from the row's ends each tap is one unaligned vector; the first and last
 * work-items of a row reflect lane by lane. The same sums in the same order either way.
 * s = the taps of radius R, weights W, of the row vector c; the caller has row (the
 * row's first cell), i0, i, full. */
#if VW > 1
#define BLUR_X_WHOLE(s, in, R, W)                                                       \
    if (full && i0 >= (R) && i0 + VW - 1 + (R) < nx) {                                  \
        const __global float *p_ = (in) + row + i0 - (R);                               \
        _Pragma("unroll")                                                               \
        for (int t_ = 0; t_ <= 2 * (R); ++t_)                                           \
            s += (W)[t_] * VLOAD(p_ + t_);                                              \
    } else
#else
#define BLUR_X_WHOLE(s, in, R, W)
#endif
#define BLUR_X_TAPS(s, in, R, W)                                                        \
    realv s = (realv)0.0f;                                                              \
    BLUR_X_WHOLE(s, in, R, W) {                                                         \
        _Pragma("unroll")                                                               \
        for (int t_ = -(R); t_ <= (R); ++t_)                                            \
            s += (W)[t_ + (R)] * GATHER(in, row + REFLECT(i + t_, nx));                 \
    }
__kernel void blur_x(__global const float *restrict in, __global float *restrict out,
                     __constant float *w, const int nx, const int ny, const int nz)
{
    ROW_PROLOGUE_AT(nx, ny, get_global_id(0), get_global_id(1), get_global_id(2));
    const int row = IDX3(0, j, k, nx, ny);
    BLUR_X_TAPS(s, in, RADIUS, w)
    STORE(out, c, s);
}

/* The two blurs of a guide frame g in the same passes (a program built with RADIUS and
 * RADIUS2, the radii of G_s and G_d): out1 = g + a (g - G_s g) (as blur_z_unsharp),
 * out2 = G_d g, each tap sum as the single blurs do it, in their order (the same bits).
 * One read of g along x, and 3 launches instead of 6 on the guide's grid. */
#ifdef RADIUS2
__kernel void blur_pair_x(__global const float *restrict in, __global float *restrict out1,
                          __global float *restrict out2, __constant float *w, __constant float *w2,
                          const int nx, const int ny, const int nz)
{
    ROW_PROLOGUE_AT(nx, ny, get_global_id(0), get_global_id(1), get_global_id(2));
    const int row = IDX3(0, j, k, nx, ny);
    BLUR_X_TAPS(s1, in, RADIUS, w)
    BLUR_X_TAPS(s2, in, RADIUS2, w2)
    STORE(out1, c, s1);
    STORE(out2, c, s2);
}
__kernel void blur_pair_y(__global const float *restrict in1, __global const float *restrict in2,
                          __global float *restrict out1, __global float *restrict out2,
                          __constant float *w, __constant float *w2, const int nx, const int ny, const int nz)
{
    ROW_PROLOGUE_AT(nx, ny, get_global_id(0), get_global_id(1), get_global_id(2));
    FULL_SPLIT(BLUR_TAPS(s1, in1, j, ny, nx)
               BLUR_TAPS_OF(s2, in2, j, ny, nx, RADIUS2, w2)
               STORE(out1, c, s1);
               STORE(out2, c, s2););
}
__kernel void blur_pair_z_unsharp(__global const float *restrict in1, __global const float *restrict in2,
                                  __global const float *restrict g, __global float *restrict out1,
                                  __global float *restrict out2, __constant float *w, __constant float *w2,
                                  const float a, const int nx, const int ny, const int nz)
{
    ROW_PROLOGUE_AT(nx, ny, get_global_id(0), get_global_id(1), get_global_id(2));
    FULL_SPLIT(BLUR_TAPS(s1, in1, k, nz, nx * ny)
               BLUR_TAPS_OF(s2, in2, k, nz, nx * ny, RADIUS2, w2)
               const realv gc = LOADC(g, c);
               STORE(out1, c, gc + a * (gc - s1));
               STORE(out2, c, s2););
}
#endif

/* The combination above: h = g + a (g - G_s g) (blur_pair_z_unsharp) and gd = G_d g
 * resampled along x and y, (nzc, ny, nx) each (the lerp along z here, its two slices the
 * same for every lane); I and ixy = I blurred along x and y by G_d (blur_x, blur_y) on
 * the fine grid, whose last pass, along z, is done here (id = G_d I, as blur_z would
 * store it: the same bits, without its pass over the fine grid). A row kernel (NDRange
 * (ceil(nx / VW), ny, nz)), in the program of G_d's RADIUS. */
__kernel void combine_guided(__global const float *restrict h, __global const float *restrict gd,
                             const int nzc, __global const float *restrict in, __global const float *restrict ixy,
                             __constant float *w, __global float *restrict out, const float lam, const float eps,
                             const int nx, const int ny, const int nz)
{
    ROW_PROLOGUE_AT(nx, ny, get_global_id(0), get_global_id(1), get_global_id(2));
    float t;
    const int z0 = coarse_corner(k, nz, nzc, &t), dz = z0 < nzc - 1 ? nx * ny : 0;
    const intv o = IDX3(i, j, z0, nx, ny);
#define LERPZ(q) (LOADC(q, o) + t * (LOADC(q, o + dz) - LOADC(q, o)))
    FULL_SPLIT(const realv rh = LERPZ(h), rgd = LERPZ(gd);
               const realv ic = LOADC(in, c);
               BLUR_TAPS(idc, ixy, k, nz, nx * ny)
               const realv v = rh + lam * (ic - idc) * (rgd + eps) / (idc + eps);
               STORE(out, c, v > (realv)0.0f ? v : (realv)0.0f););
#undef LERPZ
}

/* NDRange (1): factor[0] = target / (the sum of the n partials), 1 where that sum is not
 * positive (nothing to scale). The partials (kernels/reduce.cl's, a few thousand) are
 * added with Kahan's compensation, so the float sum is good to about one rounding. */
__kernel void mass_factor(__global const float *restrict part, const int n, const float target,
                          __global float *restrict factor)
{
    float s = 0.0f, comp = 0.0f;
    for (int i = 0; i < n; ++i) {
        const float y = part[i] - comp;
        const float t = s + y;
        comp = (t - s) - y;
        s = t;
    }
    factor[0] = s > 0.0f ? target / s : 1.0f;
}

/* out = factor[0] a, a row kernel (NDRange (ceil(nx / VW), ny, nz)) */
__kernel void scale_into(__global const float *restrict a, __global float *restrict out,
                         __global const float *restrict factor, const int nx, const int ny, const int nz)
{
    ROW_PROLOGUE_AT(nx, ny, get_global_id(0), get_global_id(1), get_global_id(2));
    const float f = factor[0];
    FULL_SPLIT(STORE(out, c, f * LOADC(a, c)););
}
