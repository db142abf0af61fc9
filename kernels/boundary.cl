/* Velocity boundary conditions on the fixed faces of the MAC grid.
 *
 * A face is "fixed" when it lies on a domain face of kind BC_WALL or when one of the
 * (at most two) cells it separates is solid. Fixed faces carry a prescribed normal
 * velocity: 0, or on the xlo wall the inflow speed. Tangential components are not
 * touched (free slip), and faces on BC_OPEN domain faces are left to the projection.
 *
 * fixed_face_masks runs the predicates below over (nx+1, ny+1, nz+1) work-items;
 * work-item (i, j, k) owns u-face (i, j, k), v-face (i, j, k) and w-face (i, j, k)
 * where those exist. The obstacles do not move, so clfluid/sim/boundary.py lists the
 * fixed faces once from these masks, and every step enforce_listed_faces writes just
 * those (the walls and the obstacles' surfaces: a few per cent of the faces; a sweep
 * over every face testing the flags took 19 ms a step at (200, 200, 100)).
 */

/* flags of cell (i, j, k); the caller guarantees the index is inside the grid */
#define SOLID(i, j, k) (flags[IDX3(i, j, k, nx, ny)] == CELL_SOLID)

/* u-face i lies between cells i-1 and i along x */
inline int u_face_fixed(__global const uchar *flags, int i, int j, int k, int nx, int ny)
{
#if BC_XLO == BC_WALL
    if (i == 0)
        return 1;
#endif
#if BC_XHI == BC_WALL
    if (i == nx)
        return 1;
#endif
    return (i > 0 && SOLID(i - 1, j, k)) || (i < nx && SOLID(i, j, k));
}

inline int v_face_fixed(__global const uchar *flags, int i, int j, int k, int nx, int ny)
{
#if BC_YLO == BC_WALL
    if (j == 0)
        return 1;
#endif
#if BC_YHI == BC_WALL
    if (j == ny)
        return 1;
#endif
    return (j > 0 && SOLID(i, j - 1, k)) || (j < ny && SOLID(i, j, k));
}

inline int w_face_fixed(__global const uchar *flags, int i, int j, int k, int nx, int ny,
                        int nz)
{
#if BC_ZLO == BC_WALL
    if (k == 0)
        return 1;
#endif
#if BC_ZHI == BC_WALL
    if (k == nz)
        return 1;
#endif
    return (k > 0 && SOLID(i, j, k - 1)) || (k < nz && SOLID(i, j, k));
}

/* Set the normal velocity of every listed fixed face: work-item n < nu writes u-face
 * faces[n], then nv v-faces, then the w-faces, up to n_all. A u-face gets inflow_u
 * where inflow[n] is set (the xlo face of a fluid cell: the inflow; a solid cell 0
 * blocks it), every other fixed face 0. */
__kernel void enforce_listed_faces(__global float *u, __global float *v, __global float *w,
                                   __global const int *faces, __global const uchar *inflow,
                                   const int nu, const int nv, const int n_all,
                                   const float inflow_u)
{
    const int n = get_global_id(0);
    if (n < nu)
        u[faces[n]] = inflow[n] ? inflow_u : 0.0f;
    else if (n < nu + nv)
        v[faces[n]] = 0.0f;
    else if (n < n_all)
        w[faces[n]] = 0.0f;
}

/* 1 on fixed faces, 0 elsewhere, for the u, v and w face arrays; the same predicates as
 * enforce_fixed_faces, so the masks describe exactly what it writes. */
__kernel void fixed_face_masks(__global uchar *mu, __global uchar *mv, __global uchar *mw,
                               __global const uchar *flags, const int nx, const int ny,
                               const int nz)
{
    const int i = get_global_id(0), j = get_global_id(1), k = get_global_id(2);
    if (j < ny && k < nz)
        mu[IDX3(i, j, k, nx + 1, ny)] = (uchar)u_face_fixed(flags, i, j, k, nx, ny);
    if (i < nx && k < nz)
        mv[IDX3(i, j, k, nx, ny + 1)] = (uchar)v_face_fixed(flags, i, j, k, nx, ny);
    if (i < nx && j < ny)
        mw[IDX3(i, j, k, nx, ny)] = (uchar)w_face_fixed(flags, i, j, k, nx, ny, nz);
}
