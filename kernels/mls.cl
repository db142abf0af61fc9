/* 2D moving-least-squares deformation (Schaefer, McPhail, Warren 2006; METHOD.md 3).
 *
 * For a point v and handles p_i -> q_i (i < n), with weights w_i = 1/|p_i - v|^(2 alpha):
 *   p* = sum w p / sum w,  q* = sum w q / sum w,  p^ = p - p*,  q^ = q - q*,  d = v - p*.
 * Everything the three variants need is in two 2x2 moment matrices
 *   C[a][b] = sum_i w_i p^_a q^_b        P[a][b] = sum_i w_i p^_a p^_b
 * With c_i = p^.d and s_i = p^_x d_y - p^_y d_x the paper's A_i is w_i [[c, s], [-s, c]],
 * so F = sum q^_i A_i = (a d_x + b d_y, -b d_x + a d_y) with a = Cxx + Cyy,
 * b = Cyx - Cxy: a rotation-and-scale of d. Hence
 *   rigid       f = R d + q*,  R = [[a, b], [-b, a]] / sqrt(a^2 + b^2)  (= |d| F/|F| + q*)
 *   similarity  f = F / mu_s + q*,  mu_s = Pxx + Pyy
 *   affine      f = d P^-1 C + q*  (d a row vector)
 * The variant is chosen at build time: -DMLS_VARIANT=MLS_RIGID (the default, so the file
 * builds with no defines), MLS_SIMILARITY or MLS_AFFINE.
 *
 * Vectorisation. The body of a work-item is a loop over the n handles; PoCL's work-item
 * loop then is not the innermost loop and LLVM 14 does not vectorise it (it only
 * vectorises innermost loops). So each work-item evaluates MLS_LANES = 8 points itself,
 * in explicit float8 arithmetic (one AVX register per quantity); the handle loop reads
 * p_i, q_i once per 8 points as uniform scalars (the same address for every work-item:
 * the n handles stay in L1) and broadcasts them.
 *
 * Three passes over the handles: (1) nearest handle, (2) weights and the weighted
 * centroids p*, q*, (3) the moments of the centred handles. Centring before forming the
 * products (two-pass) avoids the cancellation of sum w p q - W p* q* in float32 when v
 * is ~100 cells from the handles. The weights are normalised by the nearest one,
 * w_i = (d2_min / d2_i)^alpha in (0, 1]: every formula is invariant to a common factor
 * of the weights, and this way nothing overflows however close v is to a handle or
 * however large alpha is. A point closer than sqrt(MLS_EPS2) cells to a handle returns
 * that handle's q (the limit of the map there), never 0/0.
 *
 * PoCL pitfalls: fmin/fmax/floor/length may compile to library calls; min-tracking is
 * written as compare-and-select on vectors. exp2/log2 (only for alpha != 1) are the
 * vector builtins; the alpha == 1 case is a separate specialisation of the inlined
 * helper (the branch is on a kernel argument, uniform, taken once outside the loops).
 */

#define MLS_RIGID 0
#define MLS_SIMILARITY 1
#define MLS_AFFINE 2
#ifndef MLS_VARIANT
#define MLS_VARIANT MLS_RIGID
#endif

#ifndef MLS_LANES
#error "MLS_LANES is defined once in Python (clfluid/cl/constants.py) and passed as -D by clfluid.cl.load_kernels"
#endif
#if MLS_LANES != 8
#error "mls8 evaluates MLS_LANES points in float8 arithmetic: MLS_LANES must be 8"
#endif
/* squared distance (cells^2) below which a point counts as sitting on a handle */
#define MLS_EPS2 1e-10f
/* affine: det P below this fraction of (tr P)^2 (collinear handles, always for n = 2)
 * means the fit is undetermined across the line; use the similarity fit instead */
#define MLS_AFFINE_DET_REL 1e-5f
/* rigid: a^2 + b^2 below this fraction of its bound (Pxx + Pyy)(Qxx + Qyy) means F has
 * no direction; so does a spread of the q^ at float32 rounding level (all q_i equal:
 * sum w |q^|^2 / sum w <= (1e-6 (|q*| + 1))^2, roughly). Either way: translate, d + q* */
#define MLS_RIGID_REL 1e-10f
#define MLS_QSPREAD_REL 1e-12f


INLINE float8 mls_weight(const float8 d2min, const float8 d2, const float alpha,
                      const int unit_alpha)
{
    /* d2 >= MLS_EPS2 by the clamp of the caller, so the ratio is in (0, 1] */
    const float8 r = d2min / d2;
    return unit_alpha ? r : exp2(alpha * log2(r));
}

/* Map 8 points (vx, vy) through handles p_i -> q[t]_i for nt = 1 or 2 targets t that
 * share the positions p: the weights, p*, P and the nearest handle depend on p only, so
 * the interpolation's two backward maps r -> p and r -> q (METHOD.md 4) cost one pass
 * over the handles instead of two (measured in clfluid/deform/mls.py). nt is a constant
 * at every call site and the helper is always_inline, so the target loops unroll and the
 * per-target accumulators stay in registers. On return fx[t], fy[t] hold f for target t
 * and d2min/kmin the nearest handle. */
#define MLS_MAX_TARGETS 2
INLINE void mls8(const float8 vx, const float8 vy, __global const float2 *p,
              __global const float2 *const *q, const int nt, const int n,
              const float alpha, const int unit_alpha, float8 *fx, float8 *fy,
              float8 *d2min_out, int8 *kmin_out)
{
    /* pass 1: nearest handle (compare-and-select, no fmin) */
    float8 d2min = (float8)(INFINITY);
    int8 kmin = (int8)(0);
    for (int i = 0; i < n; ++i) {
        const float8 dx = (float8)(p[i].x) - vx, dy = (float8)(p[i].y) - vy;
        const float8 d2 = dx * dx + dy * dy;
        const int8 closer = isless(d2, d2min);
        d2min = select(d2min, d2, closer);
        kmin = select(kmin, (int8)(i), closer);
    }
    const float8 d2c = select(d2min, (float8)(MLS_EPS2), isless(d2min, (float8)(MLS_EPS2)));

    /* pass 2: weighted centroids */
    float8 sw = 0.0f, spx = 0.0f, spy = 0.0f;
    float8 sqx[MLS_MAX_TARGETS], sqy[MLS_MAX_TARGETS];
    for (int t = 0; t < nt; ++t)
        sqx[t] = sqy[t] = 0.0f;
    for (int i = 0; i < n; ++i) {
        const float2 pi = p[i];
        const float8 dx = (float8)(pi.x) - vx, dy = (float8)(pi.y) - vy;
        float8 d2 = dx * dx + dy * dy;
        d2 = select(d2, (float8)(MLS_EPS2), isless(d2, (float8)(MLS_EPS2)));
        const float8 w = mls_weight(d2c, d2, alpha, unit_alpha);
        sw += w;
        spx += w * pi.x;
        spy += w * pi.y;
        for (int t = 0; t < nt; ++t) {
            const float2 qi = q[t][i];
            sqx[t] += w * qi.x;
            sqy[t] += w * qi.y;
        }
    }
    const float8 inv_w = 1.0f / sw; /* sw >= 1: the nearest handle has weight 1 */
    const float8 psx = spx * inv_w, psy = spy * inv_w;
    float8 qsx[MLS_MAX_TARGETS], qsy[MLS_MAX_TARGETS];
    for (int t = 0; t < nt; ++t) {
        qsx[t] = sqx[t] * inv_w;
        qsy[t] = sqy[t] * inv_w;
    }

    /* pass 3: moments of the centred handles */
    float8 pxx = 0.0f, pxy = 0.0f, pyy = 0.0f;
    float8 cxx[MLS_MAX_TARGETS], cxy[MLS_MAX_TARGETS], cyx[MLS_MAX_TARGETS],
        cyy[MLS_MAX_TARGETS], qqq[MLS_MAX_TARGETS];
    for (int t = 0; t < nt; ++t)
        cxx[t] = cxy[t] = cyx[t] = cyy[t] = qqq[t] = 0.0f;
    for (int i = 0; i < n; ++i) {
        const float2 pi = p[i];
        const float8 dx = (float8)(pi.x) - vx, dy = (float8)(pi.y) - vy;
        float8 d2 = dx * dx + dy * dy;
        d2 = select(d2, (float8)(MLS_EPS2), isless(d2, (float8)(MLS_EPS2)));
        const float8 w = mls_weight(d2c, d2, alpha, unit_alpha);
        const float8 hx = (float8)(pi.x) - psx, hy = (float8)(pi.y) - psy;
        const float8 whx = w * hx, why = w * hy;
#if MLS_VARIANT == MLS_RIGID
        pxx += whx * hx + why * hy;            /* tr P only */
#else
        pxx += whx * hx;
        pxy += whx * hy;
        pyy += why * hy;
#endif
        for (int t = 0; t < nt; ++t) {
            const float2 qi = q[t][i];
            const float8 gx = (float8)(qi.x) - qsx[t], gy = (float8)(qi.y) - qsy[t];
            cxx[t] += whx * gx;
            cxy[t] += whx * gy;
            cyx[t] += why * gx;
            cyy[t] += why * gy;
#if MLS_VARIANT == MLS_RIGID
            qqq[t] += w * (gx * gx + gy * gy); /* tr Q only */
#endif
        }
    }

    const float8 ddx = vx - psx, ddy = vy - psy;
    for (int t = 0; t < nt; ++t) {
        const float8 a = cxx[t] + cyy[t], b = cyx[t] - cxy[t];
        /* F = (a d_x + b d_y, -b d_x + a d_y) */
        const float8 Fx = a * ddx + b * ddy, Fy = a * ddy - b * ddx;
#if MLS_VARIANT == MLS_RIGID
        const float8 r2 = a * a + b * b;
        const int8 ok = isgreater(r2, MLS_RIGID_REL * pxx * qqq[t])
            & isgreater(qqq[t], MLS_QSPREAD_REL * sw * (qsx[t] * qsx[t] + qsy[t] * qsy[t] + 1.0f));
        const float8 s = rsqrt(select((float8)(1.0f), r2, ok));
        fx[t] = select(ddx, Fx * s, ok) + qsx[t];
        fy[t] = select(ddy, Fy * s, ok) + qsy[t];
#else
        const float8 mu = pxx + pyy;
#if MLS_VARIANT == MLS_AFFINE
        const float8 det = pxx * pyy - pxy * pxy;
        const int8 regular = isgreater(det, MLS_AFFINE_DET_REL * mu * mu);
        const float8 inv_det = 1.0f / select((float8)(1.0f), det, regular);
        /* e = d P^-1 (P symmetric), then f - q* = e C */
        const float8 ex = (ddx * pyy - ddy * pxy) * inv_det;
        const float8 ey = (ddy * pxx - ddx * pxy) * inv_det;
        const float8 Ax = ex * cxx[t] + ey * cyx[t], Ay = ex * cxy[t] + ey * cyy[t];
#endif
        const int8 ok = isgreater(mu, (float8)(0.0f));
        const float8 inv_mu = 1.0f / select((float8)(1.0f), mu, ok);
        float8 gx = select(ddx, Fx * inv_mu, ok), gy = select(ddy, Fy * inv_mu, ok);
#if MLS_VARIANT == MLS_AFFINE
        gx = select(gx, Ax, regular);
        gy = select(gy, Ay, regular);
#endif
        fx[t] = gx + qsx[t];
        fy[t] = gy + qsy[t];
#endif
    }
    *d2min_out = d2min;
    *kmin_out = kmin;
}

/* Store lane results to out[2*idx], out[2*idx+1] for lanes with idx < count; a point on
 * a handle takes that handle's q. Per-lane scalar stores: 16 per 8 points, negligible
 * against the 3n-iteration handle loops. */
INLINE void store8(__global float *out, const int first, const int count, const float8 fx,
                const float8 fy, const float8 d2min, const int8 kmin,
                __global const float2 *q)
{
    float ax[MLS_LANES], ay[MLS_LANES], ad[MLS_LANES];
    int ak[MLS_LANES];
    vstore8(fx, 0, ax);
    vstore8(fy, 0, ay);
    vstore8(d2min, 0, ad);
    vstore8(kmin, 0, ak);
    for (int l = 0; l < MLS_LANES; ++l) {
        const int idx = first + l;
        if (idx < count) {
            float2 f = (float2)(ax[l], ay[l]);
            if (ad[l] < MLS_EPS2)
                f = q[ak[l]];
            out[2 * idx] = f.x;
            out[2 * idx + 1] = f.y;
        }
    }
}

/* mls8 with the alpha = 1 case (w = 1/d^2, no pow) specialised: the branch is uniform
 * across the launch and each arm is inlined with unit_alpha a constant. */
INLINE void mls8_alpha(const float8 vx, const float8 vy, __global const float2 *p,
                       __global const float2 *const *q, const int nt, const int n,
                       const float alpha, float8 *fx, float8 *fy, float8 *d2min, int8 *kmin)
{
    if (alpha == 1.0f)
        mls8(vx, vy, p, q, nt, n, alpha, 1, fx, fy, d2min, kmin);
    else
        mls8(vx, vy, p, q, nt, n, alpha, 0, fx, fy, d2min, kmin);
}

/* MLS map of m arbitrary points: points and out are (m, 2) float (x, y) interleaved.
 * Work-item g handles points 8g .. 8g+7 (the last one fewer); global size >= ceil(m/8).
 * The 16 gathered loads are clamped to the last point so no lane reads out of bounds. */
__kernel void mls_points(__global const float *points, const int m,
                         __global const float2 *p, __global const float2 *q, const int n,
                         const float alpha, __global float *out)
{
    const int first = get_global_id(0) * MLS_LANES;
    if (first >= m)
        return;
    float lx[MLS_LANES], ly[MLS_LANES];
    for (int l = 0; l < MLS_LANES; ++l) {
        const int idx = min(first + l, m - 1);
        lx[l] = points[2 * idx];
        ly[l] = points[2 * idx + 1];
    }
    const float8 vx = vload8(0, lx), vy = vload8(0, ly);
    __global const float2 *targets[1] = {q};
    float8 fx[1], fy[1], d2min;
    int8 kmin;
    mls8_alpha(vx, vy, p, targets, 1, n, alpha, fx, fy, &d2min, &kmin);
    store8(out, first, m, fx[0], fy[0], d2min, kmin, q);
}

/* MLS map at the cell centres (i + 0.5, j + 0.5) of an nx x ny view plane: out is
 * (ny, nx, 2), x fastest. NDRange (ceil(nx/8), ny): work-item (g, j) handles cells
 * x = 8g .. 8g+7 of row j, so its stores are 16 consecutive floats. */
__kernel void mls_grid(const int nx, const int ny, __global const float2 *p,
                       __global const float2 *q, const int n, const float alpha,
                       __global float *out)
{
    const int i0 = get_global_id(0) * MLS_LANES, j = get_global_id(1);
    if (i0 >= nx || j >= ny)
        return;
    const float8 vx = (float8)(0.5f, 1.5f, 2.5f, 3.5f, 4.5f, 5.5f, 6.5f, 7.5f) + (float)i0;
    const float8 vy = (float8)((float)j + 0.5f);
    __global const float2 *targets[1] = {q};
    float8 fx[1], fy[1], d2min;
    int8 kmin;
    mls8_alpha(vx, vy, p, targets, 1, n, alpha, fx, fy, &d2min, &kmin);
    /* row j of out starts at point index j*nx; lanes past the row end are dropped */
    store8(out + 2 * j * nx, i0, nx, fx[0], fy[0], d2min, kmin, q);
}

/* The interpolation's two backward maps in one pass: handles r -> a (out1) and r -> b
 * (out2) at the cell centres, as two mls_grid calls would give (the same formulas; the
 * sums over the shared r are formed once). The handles of one frame are consecutive in
 * `handles` from float2 index `first`: r[0..n), a[0..n), b[0..n); the runner uploads
 * every frame's handles as one buffer and passes each frame's offset. Same NDRange as
 * mls_grid. */
__kernel void mls_grid_pair(const int nx, const int ny, __global const float2 *handles,
                            const int first, const int n, const float alpha,
                            __global float *out1, __global float *out2)
{
    const int i0 = get_global_id(0) * MLS_LANES, j = get_global_id(1);
    if (i0 >= nx || j >= ny)
        return;
    const float8 vx = (float8)(0.5f, 1.5f, 2.5f, 3.5f, 4.5f, 5.5f, 6.5f, 7.5f) + (float)i0;
    const float8 vy = (float8)((float)j + 0.5f);
    __global const float2 *r = handles + first;
    __global const float2 *targets[2] = {r + n, r + 2 * n};
    float8 fx[2], fy[2], d2min;
    int8 kmin;
    mls8_alpha(vx, vy, r, targets, 2, n, alpha, fx, fy, &d2min, &kmin);
    store8(out1 + 2 * j * nx, i0, nx, fx[0], fy[0], d2min, kmin, targets[0]);
    store8(out2 + 2 * j * nx, i0, nx, fx[1], fy[1], d2min, kmin, targets[1]);
}
