/* Per-pixel depth moments of a smoke field for lifting a view-plane centre curve to 3D
 * (clfluid/deform/depth_curve.py): for every view-plane cell (i, j)
 *     mass[j, i]   = sum_k max(field[k, j, i], 0)
 *     moment[j, i] = sum_k max(field[k, j, i], 0) (k + 0.5)
 * so moment / mass is the density-weighted mean depth (cell units, centres at k + 0.5)
 * of the smoke seen through that pixel.
 *
 * One work-item per view-plane cell, NDRange (nx, ny), dimension 0 = x, looping over the
 * depth: each step of the loop reads one contiguous row segment across the work-group
 * and the trip count nz is uniform, so PoCL vectorises the body across x (the layout of
 * kernels/centroids.cl's depth_integral, which this extends by the first moment). The
 * field is read once; the cost is that read.
 *
 * Accuracy: plain float32 sums of non-negative terms (no cancellation): relative error
 * at most (nz - 1) 2^-24 (3e-6 at nz = 50), typically sqrt(nz) 2^-24. (k + 0.5) is
 * exact. max(v, 0) is a compare-and-select (a NaN density counts as 0).
 */
#pragma OPENCL FP_CONTRACT OFF

__kernel void depth_moments(__global const float *restrict field, const int nx,
                            const int ny, const int nz, __global float *restrict mass,
                            __global float *restrict moment)
{
    const int i = get_global_id(0), j = get_global_id(1);
    if (i >= nx || j >= ny)
        return;
    const int c = i + nx * j;
    const int slice = nx * ny;
    float m0 = 0.0f, m1 = 0.0f;
    for (int k = 0; k < nz; ++k) {
        const float v = field[c + k * slice];
        const float w = v > 0.0f ? v : 0.0f;
        m0 += w;
        m1 += w * ((float)k + 0.5f);
    }
    mass[c] = m0;
    moment[c] = m1;
}
