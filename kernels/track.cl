/* Curve tracking in a depth-integrated image (host twin: clfluid/deform/curves.py
 * _follow, which is also this kernel's reference in tests/test_track.py).
 *
 * From the source, step by step: predict a point `step` along the current direction,
 * take the smoke's cross-section there (bilinear samples at offsets -hw, -hw + 0.5,
 * ..., hw along the normal; 0 outside the image), move towards its density-weighted
 * centre, turning by at most max_turn; stop where the line density falls to
 * `threshold` of its peak, where the curve leaves the plane (`leaving`) or where it
 * comes back within hw / 2 of its own part more than 2 hw behind.
 *
 * Why a kernel with ONE work-item: the steps are sequential (each needs the last), and
 * on the host each step's ~60 samples cost a dozen NumPy calls whose overhead, not the
 * arithmetic, is the time (about 25 us a step, ~40 steps a curve). Here a step is a
 * plain loop. The arithmetic is in double precision and in the host's order (no FMA
 * contraction), so the curve agrees with the host's to rounding; only the sums of a
 * cross-section run in another order.
 *
 * Output `out` (doubles): [0] count, [1] 1 if leaving, [2, 4) the last direction,
 * then count stations (x, y) at [4, 4 + 2 cap), the widths at [4 + 2 cap, 4 + 3 cap)
 * and the line densities at [4 + 3 cap, 4 + 4 cap), cap = the trail's capacity. */

#pragma OPENCL EXTENSION cl_khr_fp64 : enable
#pragma OPENCL FP_CONTRACT OFF

typedef struct {
    double m, mu, w;
} section_t;

/* image value at cell (i, j), 0 outside */
INLINE double texel(__global const double *img, const int nx, const int ny, const int i, const int j)
{
    return (i >= 0 && i < nx && j >= 0 && j < ny) ? img[i + nx * j] : 0.0;
}

/* The cross-section at (x, y) across direction (dx, dy): as the host, positions in the
 * image padded by `pad` cells, (x + pad - 0.5) - offset * dy, always >= 0. */
INLINE section_t cross_section(__global const double *img, const int nx, const int ny, const int pad,
                               const double half_width, const int n_off, const double x, const double y,
                               const double dx, const double dy)
{
    const double shift = (double)pad - 0.5;
    const double xs = x + shift, ys = y + shift;
    double m = 0.0, m1 = 0.0, m2 = 0.0;
    for (int k = 0; k < n_off; ++k) {
        const double off = -half_width + (double)k * 0.5;
        const double cx = xs - off * dy, cy = ys + off * dx;
        const int i = (int)cx, j = (int)cy;
        const double fx = cx - (double)i, fy = cy - (double)j;
        const int ii = i - pad, jj = j - pad;
        const double f00 = texel(img, nx, ny, ii, jj), f10 = texel(img, nx, ny, ii + 1, jj);
        const double f01 = texel(img, nx, ny, ii, jj + 1), f11 = texel(img, nx, ny, ii + 1, jj + 1);
        const double lo = f00 + (f10 - f00) * fx;
        const double v = lo + (f01 + (f11 - f01) * fx - lo) * fy;
        m += v;
        m1 += v * off;
        m2 += v * (off * off);
    }
    section_t s = {0.0, 0.0, 0.0};
    if (!(m > 0.0))
        return s;
    s.m = 0.5 * m;
    s.mu = m1 / m;
    s.w = sqrt(fmax(m2 / m - s.mu * s.mu, 0.0));
    return s;
}

INLINE int inside(const double x, const double y, const int nx, const int ny)
{
    return 0.0 <= x && x <= (double)nx && 0.0 <= y && y <= (double)ny;
}

/* One curve; NDRange (1). (sx, sy) the source, (dx0, dy0) the unit start direction. */
__kernel void track_curve(const int nx, const int ny, __global const double *img, const double sx,
                          const double sy, const double dx0, const double dy0, const double half_width,
                          const int n_off, const int pad, const double threshold, const double step,
                          const double cos_max, const double sin_max, const double max_length, const int cap,
                          const int back_gap, const double near, __global double *out)
{
    if (get_global_id(0) != 0)
        return;
    __global double *trail = out + 4, *widths = out + 4 + 2 * cap, *masses = out + 4 + 3 * cap;
    double px = sx, py = sy, dx = dx0, dy = dy0;
    trail[0] = px;
    trail[1] = py;
    const section_t s0 = cross_section(img, nx, ny, pad, half_width, n_off, px, py, dx, dy);
    widths[0] = s0.w;
    masses[0] = s0.m;
    double peak = s0.m;
    int count = 1, leaving = 0;
    while ((double)(count - 1) * step < max_length && count < cap) {
        const double gx = px + step * dx, gy = py + step * dy;
        if (!inside(gx, gy, nx, ny)) {
            leaving = 1;
            break;
        }
        const section_t s = cross_section(img, nx, ny, pad, half_width, n_off, gx, gy, dx, dy);
        peak = fmax(peak, s.m);
        if (s.m <= threshold * peak || s.m <= 0.0)
            break;
        double vx = gx - s.mu * dy - px, vy = gy + s.mu * dx - py;
        double norm = hypot(vx, vy);
        norm = norm != 0.0 ? norm : 1e-12;
        vx /= norm;
        vy /= norm;
        if (vx * dx + vy * dy < cos_max) {
            const double sgn = dx * vy - dy * vx >= 0.0 ? 1.0 : -1.0;
            const double tx = cos_max * dx - sgn * sin_max * dy, ty = sgn * sin_max * dx + cos_max * dy;
            vx = tx;
            vy = ty;
        }
        const double qx = px + step * vx, qy = py + step * vy;
        if (!inside(qx, qy, nx, ny)) {
            leaving = 1;
            break;
        }
        int back_on_itself = 0;
        for (int k = 0; k < count - back_gap; ++k)
            back_on_itself |= hypot(trail[2 * k] - qx, trail[2 * k + 1] - qy) < near;
        if (back_on_itself)
            break;
        trail[2 * count] = qx;
        trail[2 * count + 1] = qy;
        widths[count] = s.w;
        masses[count] = s.m;
        ++count;
        px = qx;
        py = qy;
        dx = vx;
        dy = vy;
    }
    out[0] = (double)count;
    out[1] = (double)leaving;
    out[2] = dx;
    out[3] = dy;
}
