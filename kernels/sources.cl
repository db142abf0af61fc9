/* Smoke sources: density, temperature and velocity injected inside a sphere or a box.
 *
 * One launch per source and field family, with the source's parameters as scalar
 * arguments, over the source's bounding box only (origin ox, oy, oz in cells, passed
 * as arguments): a source covers a few hundred cells of a grid of 10^5..10^6, so the
 * launch touches only those.
 *
 * Coverage c in [0, 1] of a sample point p (metres) is an anti-aliased volume fraction
 * of the cell-sized box around p, so a moving source slides smoothly through the grid
 * instead of jumping from cell to cell:
 *   - box:    the exact overlap fraction of [p - h/2, p + h/2]^3 with the box, the
 *             product of the three 1D interval overlaps;
 *   - sphere: a linear ramp of the signed distance d = |p - centre| - radius across
 *             one cell width, c = clamp(1/2 - d/h, 0, 1) (exact for a plane surface;
 *             the total volume is (4/3) pi r^3 (1 + (h/r)^2 / 4)).
 */

#define SHAPE_SPHERE 0
#define SHAPE_BOX 1

/* overlap length of [p - h/2, p + h/2] with [-hsize, hsize], divided by h (p relative to
 * the box centre) */
inline float overlap_1d(float p, float hsize, float h)
{
    const float hh = 0.5f * h;
    return clamp((fmin(p + hh, hsize) - fmax(p - hh, -hsize)) / h, 0.0f, 1.0f);
}

inline float coverage(float3 p, int shape, float3 centre, float3 hsize, float h)
{
    const float3 d = p - centre;
    if (shape == SHAPE_SPHERE) {
        /* hsize.x is the radius; sqrt of the sum of squares, not length(), which PoCL
         * does not vectorise */
        const float dist = sqrt(d.x * d.x + d.y * d.y + d.z * d.z) - hsize.x;
        return clamp(0.5f - dist / h, 0.0f, 1.0f);
    }
    return overlap_1d(d.x, hsize.x, h) * overlap_1d(d.y, hsize.y, h) * overlap_1d(d.z, hsize.z, h);
}

/* density += amount * c (amount = rate * dt); if set_temperature, the temperature
 * relaxes towards the source's: T += c * (t_source - T) (c = 1: T = t_source). The
 * NDRange is the bounding box in cells, clipped to the grid by the caller. */
__kernel void inject_cells(__global float *density, __global float *temperature,
                           const int nx, const int ny, const int nz, const int ox,
                           const int oy, const int oz, const float h, const int shape,
                           const float cx, const float cy, const float cz, const float hx,
                           const float hy, const float hz, const float amount,
                           const int set_temperature, const float t_source)
{
    const int i = get_global_id(0) + ox, j = get_global_id(1) + oy, k = get_global_id(2) + oz;
    const float3 p = (float3)(i + 0.5f, j + 0.5f, k + 0.5f) * h; /* cell centre, metres */
    const float c = coverage(p, shape, (float3)(cx, cy, cz), (float3)(hx, hy, hz), h);
    if (c <= 0.0f)
        return;
    const int idx = IDX3(i, j, k, nx, ny);
    density[idx] += amount * c;
    if (set_temperature)
        temperature[idx] += c * (t_source - temperature[idx]);
}

/* Face velocities relax towards the source velocity: u += c * (vel_x - u) with c the
 * coverage of the face centre, likewise v and w. Work-item (i, j, k) of the
 * (ex + 1, ey + 1, ez + 1) range (ex.. = bounding-box extent in cells) owns u-, v- and
 * w-face (i, j, k) where they belong to the box's faces; one launch serves all three. */
__kernel void inject_faces(__global float *u, __global float *v, __global float *w,
                           const int nx, const int ny, const int nz, const int ox,
                           const int oy, const int oz, const int ex, const int ey,
                           const int ez, const float h, const int shape, const float cx,
                           const float cy, const float cz, const float hx, const float hy,
                           const float hz, const float vx, const float vy, const float vz)
{
    const int li = get_global_id(0), lj = get_global_id(1), lk = get_global_id(2);
    const int i = li + ox, j = lj + oy, k = lk + oz;
    const float3 centre = (float3)(cx, cy, cz), hsize = (float3)(hx, hy, hz);
    /* u-face i sits at x = i, in the middle of its cell's y and z extent */
    if (lj < ey && lk < ez) {
        const float c = coverage((float3)((float)i, j + 0.5f, k + 0.5f) * h, shape, centre, hsize, h);
        if (c > 0.0f) {
            const int idx = IDX3(i, j, k, nx + 1, ny);
            u[idx] += c * (vx - u[idx]);
        }
    }
    if (li < ex && lk < ez) {
        const float c = coverage((float3)(i + 0.5f, (float)j, k + 0.5f) * h, shape, centre, hsize, h);
        if (c > 0.0f) {
            const int idx = IDX3(i, j, k, nx, ny + 1);
            v[idx] += c * (vy - v[idx]);
        }
    }
    if (li < ex && lj < ey) {
        const float c = coverage((float3)(i + 0.5f, j + 0.5f, (float)k) * h, shape, centre, hsize, h);
        if (c > 0.0f) {
            const int idx = IDX3(i, j, k, nx, ny);
            w[idx] += c * (vz - w[idx]);
        }
    }
}
