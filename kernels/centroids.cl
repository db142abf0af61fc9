/* Per-frame profiles for the automatic centre line (METHOD.md section 4,
 * clfluid/deform/centre_line.py): the depth-integrated image of the smoke
 *     I[y, x] = sum_z max(field[z, y, x], 0)
 * and, along every line of that image (a row y for axis "y", a column x for axis "x"),
 * the smoke mass and the density-weighted position of its cells:
 *     mass[l]     = sum_e I(l, e)
 *     centroid[l] = sum_e I(l, e) (e + 0.5) / mass[l]      (0 where mass[l] == 0).
 * The blend of two frames (frame_lerp) is kernels/warp.cl's `blend`, not repeated here.
 *
 * Two passes:
 *   1. depth_integral: one work-item per image row j, NDRange (ny), walking the slices
 *      k = 0 .. nz-1 and, in each, the contiguous row field[k, j, :], adding it into
 *      image[j, :] (in the cache throughout). Every cell's sum is taken in the order
 *      k = 0, 1, ..., as one work-item per cell looping over the depth takes it, so the
 *      two are equal bit for bit; but where that layout walks the depth with a stride
 *      of nx*ny floats per step, this one reads the field in memory order. Measured on
 *      PoCL 3.0, 2 cores: 0.9-1.5 against 2.1-3.7 ms at (200, 200, 100), 0.6-0.7 ms
 *      either way at (100, 100, 50). The same pass marks which rows (k, j) hold a
 *      value whose bits are not all zero (`occupied`, for kernels/warp.cl's row-order
 *      warps, which write zeros for a row whose source rows are all empty).
 *   2. line_centroids: one work-item per line over the small (ny, nx) image, the axis
 *      given by strides (line l, element e at l*line_stride + e*elem_stride), so one
 *      kernel serves rows (strides nx, 1) and columns (strides 1, nx). For columns the
 *      work-items read neighbouring addresses; for rows each work-item walks its own
 *      contiguous row. The image is 160 kB at 200 x 200, so this pass is negligible
 *      either way and a work-group tree reduction would not pay for its barriers.
 *
 * Accuracy (float32 throughout, no doubles). The terms are all non-negative, so there
 * is no cancellation: a plain sequential sum of n terms has a relative error of at most
 * (n - 1) 2^-24, typically sqrt(n) 2^-24.
 *   - depth pass: a plain sum. At nz = 100 the bound is 5.9e-6, under the 1e-5 the
 *     tests ask against a float64 reference; measured at (200, 200, 100): mass 7e-8,
 *     centroid 1.1e-7 (6e-7 with plain sums in both passes).
 *     Kahan compensation here measured 5.5 ms instead of 2.7 ms at (200, 200, 100)
 *     (its 4-flop dependency chain per term, and this pass is the whole cost), for an
 *     accuracy the result does not need. Depths above ~160 slices lose the bound's
 *     guarantee, not its typical error.
 *   - line pass: Kahan-compensated (a few ulp whatever nx), nearly free on the image,
 *     so the total stays within the depth pass's bound plus ~2 ulp.
 * FP_CONTRACT OFF keeps LLVM from fusing the compensation's (t - s) - y into an fma,
 * which would change what the correction measures; PoCL does not enable fast-math
 * (which would delete the compensation as algebraically zero).
 *
 * max(v, 0) is a compare-and-select, not fmax (PoCL 3.0 / LLVM 14 may call fmax out of
 * line, stopping the vectorisation of the work-item loop); a NaN density counts as 0.
 */
#pragma OPENCL FP_CONTRACT OFF


/* Kahan step: add x to the running sum *s with compensation *c. */
INLINE void kahan_add(float *s, float *c, const float x)
{
    const float y = x - *c;
    const float t = *s + y;
    *c = (t - *s) - y;
    *s = t;
}

/* image[j, i] = sum_k max(field[k, j, i], 0) and occupied[k, j] = 1 where a cell of
 * the row field[k, j, :] is not +0 (bits: a negative zero, a denormal or a NaN counts
 * as occupied, so a warp that skips the empty rows can never drop a value), else 0.
 * field: (nz, ny, nx); image: (ny, nx); occupied: (nz, ny) uchar. Either output may be
 * NULL. One work-item per row j. */
__kernel void depth_integral(__global const float *restrict field, const int nx,
                             const int ny, const int nz, __global float *restrict image,
                             __global uchar *restrict occupied)
{
    const int j = get_global_id(0);
    if (j >= ny)
        return;
    __global float *restrict row = image ? image + nx * j : 0; /* no arithmetic on NULL */
    if (row)
        for (int i = 0; i < nx; ++i)
            row[i] = 0.0f;
    for (int k = 0; k < nz; ++k) {
        const __global float *restrict f = field + (size_t)nx * (j + (size_t)ny * k);
        uint any = 0;
        if (row) {
            for (int i = 0; i < nx; ++i) {   /* plain sum: see "Accuracy" above */
                const float v = f[i];
                row[i] += v > 0.0f ? v : 0.0f;
                any |= as_uint(v);
            }
        } else {
            for (int i = 0; i < nx; ++i)
                any |= as_uint(f[i]);
        }
        if (occupied)
            occupied[k * ny + j] = any != 0u;
    }
}

/* For each of n_lines lines of the image, mass[l] and centroid[l] over its n_elem
 * elements image[l*line_stride + e*elem_stride], position of element e = e + 0.5
 * (exact in float32 below 2^23 elements). Rows: (n_lines, n_elem, strides) =
 * (ny, nx, nx, 1); columns: (nx, ny, 1, nx). The image is non-negative. */
__kernel void line_centroids(__global const float *restrict image, const int n_lines,
                             const int n_elem, const int line_stride,
                             const int elem_stride, __global float *restrict mass,
                             __global float *restrict centroid)
{
    const int l = get_global_id(0);
    if (l >= n_lines)
        return;
    const int base = l * line_stride;
    float m = 0.0f, mc = 0.0f, w = 0.0f, wc = 0.0f;
    for (int e = 0; e < n_elem; ++e) {
        const float v = image[base + e * elem_stride];
        kahan_add(&m, &mc, v);
        kahan_add(&w, &wc, v * ((float)e + 0.5f));
    }
    mass[l] = m;
    centroid[l] = m > 0.0f ? w / m : 0.0f;
}
