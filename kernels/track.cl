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
 * [4, 6) the start direction, then count stations (x, y) at [6, 6 + 2 cap), the widths
 * at [6 + 2 cap, 6 + 3 cap) and the line densities at [6 + 3 cap, 6 + 4 cap), cap =
 * the trail's capacity. */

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

/* The unit vector from (sx, sy) towards the density-weighted centre of the smoke at
 * cell centres between radius and 2 radius from it; straight up without smoke there
 * (host twin: curves._start_direction). */
INLINE double2 start_direction(__global const double *img, const int nx, const int ny, const double sx,
                               const double sy, const double radius)
{
    const int r2 = (int)ceil(2.0 * radius) + 1;
    const int j0 = max((int)sy - r2, 0), j1 = min((int)sy + r2 + 1, ny);
    const int i0 = max((int)sx - r2, 0), i1 = min((int)sx + r2 + 1, nx);
    double total = 0.0, mx = 0.0, my = 0.0;
    for (int j = j0; j < j1; ++j)
        for (int i = i0; i < i1; ++i) {
            const double x = (double)i + 0.5, y = (double)j + 0.5;
            const double d = hypot(x - sx, y - sy);
            const double w = (d >= radius && d <= 2.0 * radius) ? img[i + nx * j] : 0.0;
            total += w;
            mx += w * x;
            my += w * y;
        }
    if (!(total > 0.0))
        return (double2)(0.0, 1.0);
    const double vx = mx / total - sx, vy = my / total - sy;
    const double n = hypot(vx, vy);
    return n > 0.0 ? (double2)(vx / n, vy / n) : (double2)(0.0, 1.0);
}

INLINE int inside(const double x, const double y, const int nx, const int ny)
{
    return 0.0 <= x && x <= (double)nx && 0.0 <= y && y <= (double)ny;
}

/* Curves side by side, one work-item (and work-group) each; NDRange (n). Curve g reads
 * image g of `img` (n, ny, nx) and jobs[5 g ..): its source (sx, sy), its unit start
 * direction (dx0, dy0), or with start_radius > 0 the direction towards the smoke around
 * the source; it writes row g of `out` (n, 6 + 4 cap). */
__kernel void track_curve(const int nx, const int ny, __global const double *images, __global const double *jobs,
                          const double half_width,
                          const int n_off, const int pad, const double threshold, const double step,
                          const double cos_max, const double sin_max, const double max_length, const int cap,
                          const int back_gap, const double near, __global double *outs)
{
    const int g = get_global_id(0);
    __global const double *img = images + (size_t)g * nx * ny, *job = jobs + 5 * g;
    __global double *out = outs + (size_t)g * (6 + 4 * cap);
    const double sx = job[0], sy = job[1], start_radius = job[4];
    __global double *trail = out + 6, *widths = out + 6 + 2 * cap, *masses = out + 6 + 3 * cap;
    const double2 d0 = start_radius > 0.0 ? start_direction(img, nx, ny, sx, sy, start_radius)
                                          : (double2)(job[2], job[3]);
    double px = sx, py = sy, dx = d0.x, dy = d0.y;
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
    out[4] = d0.x;
    out[5] = d0.y;
}
