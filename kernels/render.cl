/* Volume rendering of a density field: emission-absorption ray marching with single
 * scattering from a directional light, self-shadowing and an ambient term.
 *
 * Geometry. Positions are in voxel units: the volume is the box [0, nx] x [0, ny] x
 * [0, nz], voxel (i, j, k) has its centre at (i + 0.5, j + 0.5, k + 0.5). Samples are
 * trilinear with clamp-to-edge inside the box (the lattice coordinate p - 0.5 is clamped
 * to [0, n - 1]), and nothing outside the box is sampled: a uniform volume is uniform up
 * to its faces, so a uniform slab obeys Beer-Lambert with its full thickness.
 *
 * Per frame two passes share one interleaved volume `vol` of float2 (density, T_light):
 *   1. light: T_light(voxel) = exp(-sigma * sum of density along the ray from the voxel
 *      centre towards the light, to the volume boundary), by light_sweep (shadows on) or
 *      (D, 1) by pack_unlit (shadows off); then block_occupancy flags the blocks of
 *      B^3 voxels whose trilinear footprint holds any smoke;
 *   2. view: view_march, one work-item per pixel, front to back.
 * Interleaving puts the two values a sample needs in the same 8 bytes, so a trilinear
 * sample of both is 8 gathers of float2 rather than 16 of float.
 *
 * Light pass: a sweep, not a march per voxel. Let a be the axis along which the light
 * direction l (towards the light) has its largest component; one step towards the light
 * from a voxel centre, d = l / |l_a|, lands exactly on the centre plane of the previous
 * slice (a-coordinate -+1) at a lateral offset (d_b, d_c) that is the same for every
 * voxel. So, slice by slice from the light's side, with optical depths tau,
 *     tau(p) = tau(q) + k (D(p) + D(q)) / 2,   q = p + d,  k = sigma |d|,
 * with tau(q) and D(q) bilinear in the previous slice (trapezoidal rule along the light
 * ray), and where the ray leaves the box within the step (fraction f < 1 of it; f = 0.5
 * on the first slice, where it leaves through the a-face) tau(p) = k f D(p); then
 * T_light = exp(-tau). Interpolating tau rather than T, and letting tau(q) fall to 0 at
 * the face the light enters through when q lies within half a voxel of it, makes the
 * sweep exact for a uniform density wherever one face is the exit for the whole
 * interpolation cell: tau is then linear in q. (Clamping q to the outermost centres
 * instead let rays from voxels next to a side face creep along that face through the
 * whole volume.) Where neighbouring voxels exit through different faces, the bilinear
 * interpolation of the (concave) distance to the boundary falls short and the error is
 * carried along the ray: in a uniform 11 x 14 x 9 box under oblique lights, 32-51 % of
 * the voxels are exact, 88-97 % within one voxel of path and the worst is 4.2 voxels
 * (tests/test_render.py); lights along an axis or a 45-degree diagonal are exact. On a
 * smooth field (optical depths up to 3) against a 1/16-voxel march the optical depth
 * is off by 0.02-0.04 on average and at most 0.3-0.6 for lights 20-30 degrees off an
 * axis: shadows a little softer and lighter, the price of O(N).
 * That is O(N) work with N voxels, against O(N^(4/3)) for a march from every voxel to
 * the boundary; the price is one launch per slice (the previous slice must be complete:
 * a global barrier): 50-200 launches of 10^4-10^5 work-items, about 60 us of launch
 * overhead each on PoCL 3.0 (12 ms of the 22-29 ms the light pass takes at
 * (200, 200, 100), light from above). In a slice the lateral bilinear weights are the
 * same for every work-item
 * (d is uniform) and, when a is not x, dimension 0 of the NDRange is x, so loads and
 * stores are contiguous. The kernel is straight-line code with scalar loads and an
 * inlined exp, which LLVM vectorises 8 wide; with float2 loads or the library exp it
 * stayed scalar and took twice as long (44 vs 23 ms for 200 slices of 200 x 100).
 *
 * View pass: per pixel a ray o + t dir (from the camera parameters, see below) is
 * clipped to the box and marched in steps of `ds` voxels from its entry point; step k
 * covers [t_k, min(t_k + ds, t_far)] and samples at its midpoint (midpoint rule: exact
 * for a density linear along the step, so a slab whose faces lie on voxel centres is
 * integrated exactly when ds divides 0.5). With tau = sigma D len and dT = exp(-tau):
 *     L += T * albedo * (1 - dT) * (light * T_light * phase + ambient),  T *= dT
 * which is the exact integral of the scattering source over a step of constant D
 * (sigma_s / sigma_t (1 - e^-tau) rather than sigma_s D ds, so that an optically thick
 * step neither overshoots nor depends on ds). Only the two scalar sums multiplying
 * `light` and `ambient` are accumulated; colours are applied at the end. The ray stops
 * when T < t_min (early termination). The result is composited over the background:
 * rgb = L + T bg.rgb, alpha = (1 - T) + T bg.a (premultiplied RGBA).
 *
 * Empty-space skipping: a block is flagged empty when no density in it or its
 * one-voxel apron (the trilinear footprint of any point inside it, which also absorbs
 * rounding of the exit distance) exceeds `thr`; a step whose midpoint lies in an empty
 * block is skipped: the march jumps to the first step whose midpoint lies beyond the
 * block's exit. With thr = 0 a skipped step would have added exactly nothing (D = 0
 * gives dT = 1 and adds 0), so the image is the same as marching every step. Simulated
 * smoke leaves a faint haze (semi-Lagrangian advection spreads tiny positive values:
 * in a developed plume 77 % of the voxels are > 0 but 19 % > 1e-4), so the renderer
 * passes thr = tau_skip / sigma: skipped steps then have an optical depth below
 * tau_skip per voxel of path, and a ray's transmittance is changed by less than a
 * factor exp(-tau_skip * voxels skipped).
 *
 * Solids and the box (render config `scene`). A ray that meets one of the `n_solids`
 * axis-aligned boxes (an obstacle's solid cells, voxels) stops at the nearest one's
 * surface: the march covers [t0, min(t1, t_solid)] only, and the surface is lit as a
 * diffuse reflector, colour * (light * max(0, n.l) * T_light + ambient), with n the
 * normal of the face the ray enters through and T_light the light's transmittance
 * there (the smoke's shadow on the solid), composited behind the smoke in front of it
 * (alpha 1: a solid is opaque). The light pass does not know the solids: they cast no
 * shadow on the smoke. A ray that meets no solid is marched exactly as without them.
 * The box's 12 edges are lines of width `edge` voxels (per unit distance along the ray
 * for a perspective camera, so that they are the same number of pixels everywhere): a
 * pixel shows one where its ray passes within edge / 2 of it, which is the distance
 * across the image for an orthographic camera whatever the angle of the faces. An
 * edge point nearer than the middle of the ray's path through the volume (or on a ray
 * that misses it: the outline) is drawn over the smoke, a farther one behind the smoke,
 * hidden by a solid.
 *
 * Camera parameters (cam[], 13 floats): o (3), du (3), dv (3), f (3), perspective flag.
 * For the pixel (col, row) let a = col + 0.5 - W/2, b = H/2 - row - 0.5 (row 0 is the
 * TOP of the image, y up in the volume): orthographic rays start at o + a du + b dv
 * and go along f; perspective rays start at o and go along normalise(f + a du + b dv).
 *
 * The view march has a data-dependent trip count per work-item, so PoCL runs it one
 * work-item at a time (no vectorisation across pixels; a variant with a uniform trip
 * count and no skipping stayed scalar and was 3x slower). On a CPU, view_march_rows
 * (below) marches VW pixels of a row as the lanes of explicit vectors instead, each
 * lane its own ray with view_march's steps and arithmetic (the same image bit for bit,
 * 1.7-2.5x faster at 384^2 and 512^2: docs/benchmarks.md). Its cost is per step taken:
 * about 70 cycles (8 float2 gathers, 3 clamped axis set-ups, 7 float2 lerps, an exp),
 * so the work saved is in steps: the block test runs once per block crossed, not per
 * step (an inner loop over the steps inside an occupied block, -8 %), exp is inlined
 * (-10 %), and the default step is one voxel (half the steps of 0.5 voxel; on the
 * benchmark plume within 0.2 (orthographic) and 0.6 (perspective, oblique) of 255 sRGB
 * levels of a 1/8-voxel step).
 */


/* exp(x) inlined. PoCL 3.0 calls exp out of line, which stops the vectorisation of
 * the light sweep ("instruction return type cannot be vectorized") and cost the view
 * march a quarter of its time. x log2(e) = n + f with n an integer and |f| <= 1/2;
 * 2^f by its Taylor polynomial of degree 6 (relative error < 1.3e-7, about one float
 * ulp), 2^n by building the exponent bits. exp(0) is exactly 1 (an empty volume leaves
 * the background untouched); arguments below -87 give 2^-126, not 0, harmless for a
 * transmittance. */
/* (R, I: the float and int types, scalar or vector; TO_I, TO_R: conversions between
 * them; AS_R: reinterpretation of I's bits as R. One body for the scalar function and
 * the vector one of view_march_rows, so the two do the same arithmetic.) */
#define DEFINE_EXP_INLINE(NAME, R, I, TO_I, TO_R, AS_R)                           \
    INLINE R NAME(const R x)                                                      \
    {                                                                             \
        R y = x * 1.44269504089f;                                                 \
        y = MINF(MAXF(y, (R)-126.0f), (R)126.0f); /* also NaN -> -126 */          \
        const R r = y + (y < 0.0f ? (R)-0.5f : (R)0.5f);                          \
        const I n = TO_I(r);                 /* round half away from zero */      \
        const R f = (y - TO_R(n)) * 0.69314718056f;                               \
        R p = (R)(1.0f / 720.0f);                                                 \
        p = p * f + 1.0f / 120.0f;                                                \
        p = p * f + 1.0f / 24.0f;                                                 \
        p = p * f + 1.0f / 6.0f;                                                  \
        p = p * f + 0.5f;                                                         \
        p = p * f + 1.0f;                                                         \
        p = p * f + 1.0f;                                                         \
        return p * AS_R((n + 127) << 23);                                         \
    }
#define SCALAR_INT(x) ((int)(x))
#define SCALAR_FLOAT(x) ((float)(x))
DEFINE_EXP_INLINE(exp_inline, float, int, SCALAR_INT, SCALAR_FLOAT, as_float)

/* Clamp-to-edge set-up of one axis for position p (voxel units) on n >= 1 voxels:
 * the two lattice indices and the weight of the upper one. */
#define DEFINE_AXIS_CLAMPED(NAME, R, I, TO_I, TO_R)                               \
    INLINE R NAME(const R p, const int n, I *i0, I *i1)                           \
    {                                                                             \
        R c = p - 0.5f;                                                           \
        c = c > 0.0f ? c : (R)0.0f; /* also NaN -> 0 */                           \
        c = MINF(c, (R)(float)(n - 1));                                           \
        const I i = TO_I(c);        /* c >= 0: truncation is floor */             \
        *i0 = i;                                                                  \
        *i1 = MINF(i + 1, (I)(n - 1));                                            \
        return c - TO_R(i);                                                       \
    }
DEFINE_AXIS_CLAMPED(axis_clamped, float, int, SCALAR_INT, SCALAR_FLOAT)

/* ---------------------------------------------------------------- light pass */

/* One slice s (index along axis a) of the light sweep. Axes a, b, c have sizes na, nb,
 * nc and strides sa, sb, sc (in voxels) in the [z][y][x] arrays; work-item (ib, ic) =
 * (get_global_id(0), get_global_id(1)); `prev` = s -+ 1, the slice one step towards the
 * light (ignored when first != 0). db, dc: lateral offset of that step, voxels;
 * k = sigma * |d| (extinction per unit density per voxel length, times the step
 * length in voxels). Reads density and the optical depths `tau` of slice prev; writes
 * tau[idx] and vol[idx] = (D, exp(-tau)). */
__kernel void light_sweep(__global const float *restrict density,
                          const int na, const int nb, const int nc,
                          const int sa, const int sb, const int sc,
                          const int s, const int prev, const int first,
                          const float db, const float dc, const float k,
                          __global float *restrict tau, __global float *restrict vol)
{
    const int ib = get_global_id(0), ic = get_global_id(1);
    if (ib >= nb || ic >= nc)
        return;
    const int idx = s * sa + ib * sb + ic * sc;
    const float d = density[idx];
    const float pb = (float)ib + 0.5f, pc = (float)ic + 0.5f;
    /* fraction of the step inside the box, per lateral axis (the a-face only matters
     * on the first slice) */
    const float fb = db > 0.0f ? ((float)nb - pb) / db : (db < 0.0f ? pb / -db : 2.0f);
    const float fc = dc > 0.0f ? ((float)nc - pc) / dc : (dc < 0.0f ? pc / -dc : 2.0f);
    float f = MINF(fb, fc);
    f = first ? MINF(f, 0.5f) : f;
    /* q = p + d in slice prev. Straight-line code, one exp, so that the slice
     * vectorises along dimension 0: the gathers are in bounds by construction (clamped,
     * and `prev` is a valid slice even on the first one, whose values are not used) */
    const float qb = pb + db, qc = pc + dc;
    int b0, b1, c0, c1;
    const float tb = axis_clamped(qb, nb, &b0, &b1);
    const float tc = axis_clamped(qc, nc, &c0, &c1);
    const int o = (first ? s : prev) * sa;
    const int i00 = o + b0 * sb + c0 * sc, i10 = o + b1 * sb + c0 * sc;
    const int i01 = o + b0 * sb + c1 * sc, i11 = o + b1 * sb + c1 * sc;
    /* scalar loads of the pairs: LLVM 14 does not vectorise a loop holding float2
     * values ("instruction return type cannot be vectorized") */
    const float dn = LERP(LERP(vol[2 * i00], vol[2 * i10], tb), LERP(vol[2 * i01], vol[2 * i11], tb), tc);
    float tn = LERP(LERP(tau[i00], tau[i10], tb), LERP(tau[i01], tau[i11], tb), tc);
    /* q within half a voxel of the face the light comes through: the optical depth
     * falls linearly to 0 at the face itself, not flat to the outermost centre (which
     * would let the ray creep along the face instead of leaving it) */
    const float wb = db < 0.0f ? qb : (db > 0.0f ? (float)nb - qb : 1.0f);
    const float wc = dc < 0.0f ? qc : (dc > 0.0f ? (float)nc - qc : 1.0f);
    tn *= MINF(2.0f * wb, 1.0f) * MINF(2.0f * wc, 1.0f);
    /* leaves the box within the step: k f D; else the trapezoid from q */
    const float t = f < 1.0f ? k * f * d : tn + k * 0.5f * (d + dn);
    tau[idx] = t;
    vol[2 * idx] = d;
    vol[2 * idx + 1] = exp_inline(-t);
}

/* Shadows off: vol = (D, 1) over n voxels. */
__kernel void pack_unlit(__global const float *restrict density, const int n,
                         __global float *restrict vol)
{
    const int g = get_global_id(0);
    if (g >= n)
        return;
    vol[2 * g] = density[g];
    vol[2 * g + 1] = 1.0f;
}

/* occ[block] = 1 when any density in the block of bs^3 voxels or its one-voxel apron
 * (clamped to the grid) exceeds thr, else 0. NDRange (nbx, nby, nbz), one work-item
 * per block; the apron makes this read about (bs + 2)^3 / bs^3 times the volume
 * (2x at bs = 8), a small fraction of the view pass. */
__kernel void block_occupancy(__global const float2 *restrict vol,
                              const int nx, const int ny, const int nz, const int bs,
                              const int nbx, const int nby, const int nbz, const float thr,
                              __global uchar *restrict occ)
{
    const int bx = get_global_id(0), by = get_global_id(1), bz = get_global_id(2);
    if (bx >= nbx || by >= nby || bz >= nbz)
        return;
    const int x0 = MAXF(bx * bs - 1, 0), x1 = MINF(bx * bs + bs, nx - 1);
    const int y0 = MAXF(by * bs - 1, 0), y1 = MINF(by * bs + bs, ny - 1);
    const int z0 = MAXF(bz * bs - 1, 0), z1 = MINF(bz * bs + bs, nz - 1);
    int any = 0;
    for (int z = z0; z <= z1 && !any; ++z)
        for (int y = y0; y <= y1 && !any; ++y)
            for (int x = x0; x <= x1; ++x)
                any |= vol[IDX3(x, y, z, nx, ny)].x > thr;
    occ[bx + nbx * (by + nby * bz)] = (uchar)any;
}

/* ----------------------------------------------------------------- view pass */

/* Entry and exit of the ray o + t dir through [0, n] on one axis, intersected into
 * [*t0, *t1]; an axis-parallel ray outside the slab empties the interval. */
INLINE void slab(const float o, const float dir, const float n, float *t0, float *t1)
{
    if (dir != 0.0f) {
        const float inv = 1.0f / dir;
        const float ta = (0.0f - o) * inv, tb = (n - o) * inv;
        *t0 = MAXF(*t0, MINF(ta, tb));
        *t1 = MINF(*t1, MAXF(ta, tb));
    } else if (o < 0.0f || o > n) {
        *t1 = -1.0f;
        *t0 = 0.0f;
    }
}

/* Parameter t at which the ray leaves block [lo, lo + bs] along one axis (inf-like
 * when parallel). */
INLINE float block_exit(const float o, const float dir, const int lo, const int bs)
{
    if (dir > 0.0f)
        return ((float)(lo + bs) - o) / dir;
    if (dir < 0.0f)
        return ((float)lo - o) / dir;
    return 3.0e38f;
}

/* Entry parameter of the ray o + t dir into the box lo..hi (box[0..2] lo, box[3..5]
 * hi, voxels), t >= 0, or 3e38 when the ray misses it; *axis = the axis of the face it
 * enters through, -1 when o is inside. */
INLINE float solid_entry(const float3 o, const float3 dir, __global const float *box, int *axis)
{
    const float oa[3] = {o.x, o.y, o.z}, da[3] = {dir.x, dir.y, dir.z};
    float t0 = 0.0f, t1 = 3.0e38f;
    int a = -1;
    for (int k = 0; k < 3; ++k) {
        const float lo = box[k], hi = box[3 + k];
        if (da[k] != 0.0f) {
            const float inv = 1.0f / da[k];
            const float ta = (lo - oa[k]) * inv, tb = (hi - oa[k]) * inv;
            const float tn = MINF(ta, tb);
            if (tn > t0) {
                t0 = tn;
                a = k;
            }
            t1 = MINF(t1, MAXF(ta, tb));
        } else if (oa[k] < lo || oa[k] > hi) {
            return 3.0e38f;
        }
    }
    *axis = a;
    return t0 <= t1 ? t0 : 3.0e38f;
}

/* Which edges of the volume [0, nx] x [0, ny] x [0, nz] the ray o + s dir (|dir| = 1)
 * passes within w / 2 of (w times s in perspective): bit 0 an edge point at s <= mid
 * (in front), bit 1 one beyond. Per edge (axis a, the other two coordinates 0 or n)
 * the edge point nearest the ray's line, clamped to the edge, then the ray's point
 * nearest it. */
INLINE int box_edges(const float3 o, const float3 dir, const int nx, const int ny, const int nz,
                     const float w, const int perspective, const float mid)
{
    const float n[3] = {(float)nx, (float)ny, (float)nz};
    const float oa[3] = {o.x, o.y, o.z}, da[3] = {dir.x, dir.y, dir.z};
    int found = 0;
    for (int a = 0; a < 3; ++a) {
        const int b = a == 0 ? 1 : 0, c = a == 2 ? 1 : 2;
        const float den = 1.0f - da[a] * da[a];
        for (int k = 0; k < 4; ++k) {
            float q[3];
            q[a] = 0.0f;
            q[b] = (k & 1) ? n[b] : 0.0f;
            q[c] = (k & 2) ? n[c] : 0.0f;
            const float w0 = oa[0] - q[0], w1 = oa[1] - q[1], w2 = oa[2] - q[2];
            const float dw = da[0] * w0 + da[1] * w1 + da[2] * w2;
            const float wa = a == 0 ? w0 : (a == 1 ? w1 : w2);
            const float u = den > 1.0e-6f ? (wa - da[a] * dw) / den : 0.0f;   /* parallel: any point */
            q[a] = MINF(MAXF(u, 0.0f), n[a]);
            const float s = da[0] * (q[0] - oa[0]) + da[1] * (q[1] - oa[1]) + da[2] * (q[2] - oa[2]);
            const float ex = oa[0] + s * da[0] - q[0], ey = oa[1] + s * da[1] - q[1], ez = oa[2] + s * da[2] - q[2];
            const float reach = 0.5f * w * (perspective ? s : 1.0f);
            if (s > 0.0f && ex * ex + ey * ey + ez * ez < reach * reach)
                found |= s <= mid ? 1 : 2;
        }
    }
    return found;
}

/* One pixel per work-item, NDRange (width, height), dimension 0 = image column.
 *   vol: (nz, ny, nx) float2 (D, T_light); occ: (nbz, nby, nbx) uchar block flags;
 *   cam: 13 floats (see the header comment); ds: step, voxels; sig: extinction per
 *   unit density per voxel length (sigma_t * scale * h); albedo; g: Henyey-Greenstein
 *   anisotropy; (lx, ly, lz): unit vector towards the light; t_min: early termination;
 *   light / ambient / background colours; solids: n_solids boxes of 6 floats (x0, y0,
 *   z0, x1, y1, z1; voxels), (sr, sg, sb) their diffuse colour; edge: the box edges'
 *   width (voxels, per unit distance in perspective; 0: no edges), (er, eg, eb) their
 *   colour; out: (height, width, 4) RGBA float32. */
/* A pixel's ray (see the header comment): origin o, unit direction d, the parameters
 * [*t0, *t1) it is marched over (to the nearest solid's surface), where it leaves the
 * volume (*t_exit), and the solid it meets (*t_solid, *solid_axis; t_solid 3e38 when none). */
INLINE void pixel_ray(__global const float *restrict cam, const int col, const int row, const int width,
                      const int height, const int nx, const int ny, const int nz,
                      __global const float *restrict solids, const int n_solids,
                      float3 *o3, float3 *d3, float *t0_, float *t1_, float *t_exit, float *t_solid_,
                      int *solid_axis_)
{
    const float a = (float)col + 0.5f - 0.5f * (float)width;
    const float b = 0.5f * (float)height - (float)row - 0.5f;
    float ox = cam[0], oy = cam[1], oz = cam[2];
    float dx = cam[9], dy = cam[10], dz = cam[11];
    if (cam[12] != 0.0f) { /* perspective */
        dx += a * cam[3] + b * cam[6];
        dy += a * cam[4] + b * cam[7];
        dz += a * cam[5] + b * cam[8];
        const float inv = 1.0f / sqrt(dx * dx + dy * dy + dz * dz);
        dx *= inv; dy *= inv; dz *= inv;
    } else {
        ox += a * cam[3] + b * cam[6];
        oy += a * cam[4] + b * cam[7];
        oz += a * cam[5] + b * cam[8];
    }
    float t0 = 0.0f, t1 = 3.0e38f;
    slab(ox, dx, (float)nx, &t0, &t1);
    slab(oy, dy, (float)ny, &t0, &t1);
    slab(oz, dz, (float)nz, &t0, &t1);
    *t_exit = t1;                          /* where the ray leaves the volume */
    *o3 = (float3)(ox, oy, oz);
    *d3 = (float3)(dx, dy, dz);
    float t_solid = 3.0e38f;
    int solid_axis = -1;
    for (int i = 0; i < n_solids; ++i) {
        int axis;
        const float t = solid_entry(*o3, *d3, solids + 6 * i, &axis);
        if (t < t_solid) {
            t_solid = t;
            solid_axis = axis;
        }
    }
    *t0_ = t0;
    *t1_ = t_solid < t1 ? t_solid : t1;
    *t_solid_ = t_solid;
    *solid_axis_ = solid_axis;
}

/* The colour of a pixel whose ray (o3, d3, marched over [t0, t1), leaving the volume at
 * t_exit, meeting a solid at t_solid) ended with transmittance T and the sums
 * sum_light, sum_amb: the phase, what lies behind the smoke, the box's edges. */
INLINE void pixel_colour(__global const float2 *restrict vol, const int nx, const int ny, const int nz,
                         const float3 o3, const float3 d3, const float t0, const float t1, const float t_exit,
                         const float t_solid, const int solid_axis,
                         const float T, const float sum_light, const float sum_amb,
                         const float albedo, const float g, const float lx, const float ly, const float lz,
                         const float lr, const float lg, const float lb,
                         const float ar, const float ag, const float ab,
                         const float bgr, const float bgg, const float bgb, const float bga,
                         const float sr, const float sg, const float sb,
                         const float edge, const float er, const float eg, const float eb,
                         const float perspective, __global float *restrict px)
{
    const float dx = d3.x, dy = d3.y, dz = d3.z;
    const int solid = t_solid < t_exit;
    /* Henyey-Greenstein, scaled so that the isotropic phase is 1; the scattering angle
     * is between the light's travel (-l) and the way to the camera (-dir) */
    const float mu = lx * dx + ly * dy + lz * dz;
    const float den = 1.0f + g * g - 2.0f * g * mu;
    const float phase = (1.0f - g * g) / (den * sqrt(den));
    const float kl = albedo * phase * sum_light, ka = albedo * sum_amb;
    /* what lies behind the smoke: a solid's lit surface, a back edge of the box, or the
     * background */
    float br = bgr, bg = bgg, bb = bgb, ba = bga;
    const int edges = edge > 0.0f ? box_edges(o3, d3, nx, ny, nz, edge, perspective != 0.0f,
                                              t0 < t_exit ? 0.5f * (t0 + t_exit) : 3.0e38f) : 0;
    if (solid) {
        const float3 p = o3 + t_solid * d3;
        const float dn = solid_axis == 0 ? dx : (solid_axis == 1 ? dy : dz);
        const float ln = solid_axis == 0 ? lx : (solid_axis == 1 ? ly : lz);
        const float diffuse = solid_axis < 0 ? 0.0f : MAXF(dn < 0.0f ? ln : -ln, 0.0f);
        int x0, x1, y0, y1, z0, z1;
        const float tx = axis_clamped(p.x, nx, &x0, &x1);
        const float ty = axis_clamped(p.y, ny, &y0, &y1);
        const float tz = axis_clamped(p.z, nz, &z0, &z1);
        const float t_l = LERP(LERP(LERP(vol[IDX3(x0, y0, z0, nx, ny)].y, vol[IDX3(x1, y0, z0, nx, ny)].y, tx),
                                    LERP(vol[IDX3(x0, y1, z0, nx, ny)].y, vol[IDX3(x1, y1, z0, nx, ny)].y, tx), ty),
                               LERP(LERP(vol[IDX3(x0, y0, z1, nx, ny)].y, vol[IDX3(x1, y0, z1, nx, ny)].y, tx),
                                    LERP(vol[IDX3(x0, y1, z1, nx, ny)].y, vol[IDX3(x1, y1, z1, nx, ny)].y, tx), ty),
                               tz);
        const float lit = diffuse * t_l;
        br = sr * (lr * lit + ar);
        bg = sg * (lg * lit + ag);
        bb = sb * (lb * lit + ab);
        ba = 1.0f;
    } else if (edges & 2) {                /* a back edge */
        br = er; bg = eg; bb = eb; ba = 1.0f;
    }
    float r = kl * lr + ka * ar + T * br, gr = kl * lg + ka * ag + T * bg, bl = kl * lb + ka * ab + T * bb;
    float al = (1.0f - T) + T * ba;
    if (edges & 1) {                       /* a front edge: over the smoke */
        r = er; gr = eg; bl = eb; al = 1.0f;
    }
    px[0] = r;
    px[1] = gr;
    px[2] = bl;
    px[3] = al;
}

#define VIEW_ARGS __global const float2 *restrict vol,                                          \
                  __global const uchar *restrict occ,                                           \
                  const int nx, const int ny, const int nz, const int bs,                       \
                  const int nbx, const int nby, const int nbz,                                  \
                  __global const float *restrict cam,                                           \
                  const int width, const int height,                                            \
                  const float ds, const float sig, const float albedo, const float g,           \
                  const float lx, const float ly, const float lz, const float t_min,            \
                  const float lr, const float lg, const float lb,                               \
                  const float ar, const float ag, const float ab,                               \
                  const float bgr, const float bgg, const float bgb, const float bga,           \
                  __global const float *restrict solids, const int n_solids,                    \
                  const float sr, const float sg, const float sb,                               \
                  const float edge, const float er, const float eg, const float eb,             \
                  __global float *restrict out
#define COLOUR_ARGS albedo, g, lx, ly, lz, lr, lg, lb, ar, ag, ab, bgr, bgg, bgb, bga, sr, sg, sb, \
                    edge, er, eg, eb, cam[12]

__kernel void view_march(VIEW_ARGS)
{
    const int col = get_global_id(0), row = get_global_id(1);
    if (col >= width || row >= height)
        return;
    float3 o3, d3;
    float t0, t1, t_exit, t_solid;
    int solid_axis;
    pixel_ray(cam, col, row, width, height, nx, ny, nz, solids, n_solids, &o3, &d3, &t0, &t1, &t_exit,
              &t_solid, &solid_axis);
    const float ox = o3.x, oy = o3.y, oz = o3.z, dx = d3.x, dy = d3.y, dz = d3.z;
    float T = 1.0f, sum_light = 0.0f, sum_amb = 0.0f;
    if (t0 < t1) {
        const int nsteps = (int)ceil((t1 - t0) / ds);
        const int slice = nx * ny;
        const float inv_bs = 1.0f / (float)bs;
        int step = 0, done = 0;
        while (step < nsteps && !done) {
            /* the block holding this step's midpoint, and the first step whose midpoint
             * t0 + (k + 0.5) ds lies at or beyond the block's exit: the steps in between
             * all sample inside the block (or its apron, under rounding) */
            const float tm0 = t0 + ((float)step + 0.5f) * ds;
            const float qx = MAXF(ox + tm0 * dx, 0.0f);
            const float qy = MAXF(oy + tm0 * dy, 0.0f);
            const float qz = MAXF(oz + tm0 * dz, 0.0f);
            const int bx = MINF((int)(qx * inv_bs), nbx - 1);   /* a multiply, not a division */
            const int by = MINF((int)(qy * inv_bs), nby - 1);
            const int bz = MINF((int)(qz * inv_bs), nbz - 1);
            float te = block_exit(ox, dx, bx * bs, bs);
            te = MINF(te, block_exit(oy, dy, by * bs, bs));
            te = MINF(te, block_exit(oz, dz, bz * bs, bs));
            const float kf = ceil((te - t0) / ds - 0.5f);
            int kend = kf > (float)nsteps ? nsteps : (int)kf;
            kend = kend > step ? kend : step + 1;
            if (!occ[bx + nbx * (by + nby * bz)]) {
                step = kend;       /* empty block: these steps would add (almost) nothing */
                continue;
            }
            for (; step < kend; ++step) {
                const float ta = t0 + (float)step * ds;
                const float tb = MINF(ta + ds, t1);
                const float tm = 0.5f * (ta + tb);
                const float px = ox + tm * dx, py = oy + tm * dy, pz = oz + tm * dz;
                int x0, x1, y0, y1, z0, z1;
                const float tx = axis_clamped(px, nx, &x0, &x1);
                const float ty = axis_clamped(py, ny, &y0, &y1);
                const float tz = axis_clamped(pz, nz, &z0, &z1);
                const int r00 = nx * y0 + slice * z0, r10 = nx * y1 + slice * z0;
                const int r01 = nx * y0 + slice * z1, r11 = nx * y1 + slice * z1;
                const float2 c000 = vol[r00 + x0], c100 = vol[r00 + x1];
                const float2 c010 = vol[r10 + x0], c110 = vol[r10 + x1];
                const float2 c001 = vol[r01 + x0], c101 = vol[r01 + x1];
                const float2 c011 = vol[r11 + x0], c111 = vol[r11 + x1];
                const float2 s0 = LERP(LERP(c000, c100, tx), LERP(c010, c110, tx), ty);
                const float2 s1 = LERP(LERP(c001, c101, tx), LERP(c011, c111, tx), ty);
                const float2 s = LERP(s0, s1, tz);
                const float dens = MAXF(s.x, 0.0f);
                if (dens > 0.0f) {
                    const float dT = exp_inline(-sig * dens * (tb - ta));
                    const float w = T * (1.0f - dT);
                    sum_light += w * s.y;
                    sum_amb += w;
                    T *= dT;
                    if (T < t_min) {
                        done = 1;
                        break;
                    }
                }
            }
        }
    }
    pixel_colour(vol, nx, ny, nz, o3, d3, t0, t1, t_exit, t_solid, solid_axis, T, sum_light, sum_amb,
                 COLOUR_ARGS, out + 4 * (col + width * row));
}

#if VW > 1
/* The view march of VW neighbouring pixels of a row at once (-DVW, the device's vector
 * width: clfluid.cl.launch.device_vector_width), work-item (gx, row) doing columns
 * gx VW .. gx VW + VW - 1 (lanes past the image's edge clamped onto its last column:
 * computed, not stored). PoCL runs view_march one work-item at a time (its trip count
 * depends on the data), so its arithmetic is scalar; here every lane is one pixel's
 * ray as a vector lane, in lockstep. Each lane takes exactly view_march's steps, in
 * its order and with its arithmetic (a lane whose block is empty skips it, a lane
 * whose ray is done or in another block waits, masked): the image is view_march's bit
 * for bit (tests/test_render.py). The rays' set-up and their colours are per pixel
 * (pixel_ray, pixel_colour). */
#define ANY_LANES(m) (!ALL_LANES((m) == 0))
#define GATHER_X(ix) GATHER(volf, 2 * (ix))
#define GATHER_Y(ix) GATHER(volf, 2 * (ix) + 1)

DEFINE_EXP_INLINE(exp_inline_v, realv, intv, TO_INT, TO_REAL, CAT(as_float, VW))
DEFINE_AXIS_CLAMPED(axis_clamped_v, realv, intv, TO_INT, TO_REAL)

INLINE realv block_exit_v(const realv o, const realv dir, const intv lo, const int bs)
{
    return dir > 0.0f ? (TO_REAL(lo + bs) - o) / dir : (dir < 0.0f ? (TO_REAL(lo) - o) / dir : (realv)3.0e38f);
}

__kernel void view_march_rows(VIEW_ARGS)
{
    const int col0 = get_global_id(0) * VW, row = get_global_id(1);
    if (col0 >= width || row >= height)
        return;
    __global const float *volf = (__global const float *)vol;
    float3 o3[VW], d3[VW];
    float t0_[VW], t1_[VW], t_exit[VW], t_solid[VW];
    int solid_axis[VW];
    realv ox, oy, oz, dx, dy, dz, t0, t1;
    for (int l = 0; l < VW; ++l) {
        pixel_ray(cam, MINF(col0 + l, width - 1), row, width, height, nx, ny, nz, solids, n_solids,
                  &o3[l], &d3[l], &t0_[l], &t1_[l], &t_exit[l], &t_solid[l], &solid_axis[l]);
        ((float *)&ox)[l] = o3[l].x; ((float *)&oy)[l] = o3[l].y; ((float *)&oz)[l] = o3[l].z;
        ((float *)&dx)[l] = d3[l].x; ((float *)&dy)[l] = d3[l].y; ((float *)&dz)[l] = d3[l].z;
        ((float *)&t0)[l] = t0_[l]; ((float *)&t1)[l] = t1_[l];
    }
    realv T = (realv)1.0f, sum_light = (realv)0.0f, sum_amb = (realv)0.0f;
    const intv nsteps = t0 < t1 ? TO_INT(ceil((t1 - t0) / ds)) : (intv)0;
    const int slice = nx * ny;
    const float inv_bs = 1.0f / (float)bs;
    intv step = (intv)0, kend = (intv)0, occupied = (intv)0, done = (intv)0;
    while (1) {
        const intv active = (done == 0) & (step < nsteps);
        if (!ANY_LANES(active))
            break;
        const intv need = active & (step >= kend);
        if (ANY_LANES(need)) {       /* a new block for these lanes (view_march's outer loop) */
            const realv tm0 = t0 + (TO_REAL(step) + 0.5f) * ds;
            const realv qx = MAXF(ox + tm0 * dx, (realv)0.0f);
            const realv qy = MAXF(oy + tm0 * dy, (realv)0.0f);
            const realv qz = MAXF(oz + tm0 * dz, (realv)0.0f);
            const intv bx = MINF(TO_INT(qx * inv_bs), (intv)(nbx - 1));
            const intv by = MINF(TO_INT(qy * inv_bs), (intv)(nby - 1));
            const intv bz = MINF(TO_INT(qz * inv_bs), (intv)(nbz - 1));
            realv te = block_exit_v(ox, dx, bx * bs, bs);
            te = MINF(te, block_exit_v(oy, dy, by * bs, bs));
            te = MINF(te, block_exit_v(oz, dz, bz * bs, bs));
            const realv kf = ceil((te - t0) / ds - 0.5f);
            intv ke = kf > TO_REAL(nsteps) ? nsteps : TO_INT(kf);
            ke = ke > step ? ke : step + 1;
            const intv ob = GATHER_INT(occ, bx + nbx * (by + nby * bz)) != 0;
            kend = need ? ke : kend;
            occupied = need ? ob : occupied;
            step = (need & (ob == 0)) ? ke : step;     /* empty block: skipped */
            continue;
        }
        const intv go = active & occupied;            /* (step < kend for every active lane here) */
        const realv ta = t0 + TO_REAL(step) * ds;
        const realv tb = MINF(ta + ds, t1);
        const realv tm = 0.5f * (ta + tb);
        const realv px = ox + tm * dx, py = oy + tm * dy, pz = oz + tm * dz;
        intv x0, x1, y0, y1, z0, z1;
        const realv tx = axis_clamped_v(px, nx, &x0, &x1);
        const realv ty = axis_clamped_v(py, ny, &y0, &y1);
        const realv tz = axis_clamped_v(pz, nz, &z0, &z1);
        const intv r00 = nx * y0 + slice * z0, r10 = nx * y1 + slice * z0;
        const intv r01 = nx * y0 + slice * z1, r11 = nx * y1 + slice * z1;
        const realv s0x = LERP(LERP(GATHER_X(r00 + x0), GATHER_X(r00 + x1), tx),
                               LERP(GATHER_X(r10 + x0), GATHER_X(r10 + x1), tx), ty);
        const realv s1x = LERP(LERP(GATHER_X(r01 + x0), GATHER_X(r01 + x1), tx),
                               LERP(GATHER_X(r11 + x0), GATHER_X(r11 + x1), tx), ty);
        const realv s0y = LERP(LERP(GATHER_Y(r00 + x0), GATHER_Y(r00 + x1), tx),
                               LERP(GATHER_Y(r10 + x0), GATHER_Y(r10 + x1), tx), ty);
        const realv s1y = LERP(LERP(GATHER_Y(r01 + x0), GATHER_Y(r01 + x1), tx),
                               LERP(GATHER_Y(r11 + x0), GATHER_Y(r11 + x1), tx), ty);
        const realv sx = LERP(s0x, s1x, tz), sy = LERP(s0y, s1y, tz);
        const realv dens = MAXF(sx, (realv)0.0f);
        const intv upd = go & (dens > 0.0f);
        const realv dT = exp_inline_v(-sig * dens * (tb - ta));
        const realv w = T * (1.0f - dT);
        sum_light = upd ? sum_light + w * sy : sum_light;
        sum_amb = upd ? sum_amb + w : sum_amb;
        T = upd ? T * dT : T;
        done = done | (upd & (T < t_min));
        step = go ? step + 1 : step;
    }
    for (int l = 0; l < VW && col0 + l < width; ++l)
        pixel_colour(vol, nx, ny, nz, o3[l], d3[l], t0_[l], t1_[l], t_exit[l], t_solid[l], solid_axis[l],
                     ((float *)&T)[l], ((float *)&sum_light)[l], ((float *)&sum_amb)[l],
                     COLOUR_ARGS, out + 4 * (col0 + l + width * row));
}
#endif
