/* Diagnostics read off the MAC velocity: the speed probe and cell-centred velocity.
 *
 * Both average the two faces that bound a cell along each axis, which is the
 * cell-centre value of the staggered velocity. */

/* One work-item: record |u| at cell (i, j, k) into record[slot]. Launching a single
 * work-item per step keeps the probe on the device (no host sync per step); the whole
 * record is read back once at the end of the run. */
__kernel void probe_speed(__global const float *u, __global const float *v,
                          __global const float *w, const int nx, const int ny,
                          const int nz, const int i, const int j, const int k,
                          __global float *record, const int slot)
{
    const float cu = 0.5f * (u[IDX3(i, j, k, nx + 1, ny)] + u[IDX3(i + 1, j, k, nx + 1, ny)]);
    const float cv = 0.5f * (v[IDX3(i, j, k, nx, ny + 1)] + v[IDX3(i, j + 1, k, nx, ny + 1)]);
    const float cw = 0.5f * (w[IDX3(i, j, k, nx, ny)] + w[IDX3(i, j, k + 1, nx, ny)]);
    record[slot] = sqrt(cu * cu + cv * cv + cw * cw);
}

/* Cell-centred velocity (vx, vy, vz) for output. Dimension 0 is x: the two u reads of
 * a work-item are adjacent, and neighbouring work-items read neighbouring addresses of
 * u, v and w alike. */
__kernel void cell_centred_velocity(__global const float *u, __global const float *v,
                                    __global const float *w, const int nx, const int ny,
                                    const int nz, __global float *vx, __global float *vy,
                                    __global float *vz)
{
    const int i = get_global_id(0), j = get_global_id(1), k = get_global_id(2);
    if (i >= nx || j >= ny || k >= nz)
        return;
    const int c = IDX3(i, j, k, nx, ny);
    vx[c] = 0.5f * (u[IDX3(i, j, k, nx + 1, ny)] + u[IDX3(i + 1, j, k, nx + 1, ny)]);
    vy[c] = 0.5f * (v[IDX3(i, j, k, nx, ny + 1)] + v[IDX3(i, j + 1, k, nx, ny + 1)]);
    vz[c] = 0.5f * (w[IDX3(i, j, k, nx, ny)] + w[IDX3(i, j, k + 1, nx, ny)]);
}
