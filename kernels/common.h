/* Shared header, prepended as text to every kernels/<name>.cl by clfluid.cl.loader.
 *
 * Conventions (see README "Conventions"):
 *   - grids are (nx, ny, nz): x horizontal, y up, z depth (the camera's view axis);
 *   - arrays are [z][y][x] with x fastest and contiguous;
 *   - dimension 0 of every NDRange is x, so PoCL vectorises work-items along the
 *     contiguous axis and neighbouring work-items touch neighbouring addresses.
 *   - MAC (staggered) grid: scalars at cell centres (nz, ny, nx); u on x-faces
 *     (nz, ny, nx+1); v on y-faces (nz, ny+1, nx); w on z-faces (nz+1, ny, nx).
 *     Face index i of u sits between cells i-1 and i.
 */
#ifndef CLFLUID_COMMON_H
#define CLFLUID_COMMON_H

/* linear index of (x, y, z) in an array of row length sx and sy rows per slice */
#define IDX3(x, y, z, sx, sy) ((x) + (sx) * ((y) + (sy) * (z)))

/* cell flags */
#define CELL_FLUID 0
#define CELL_SOLID 1

/* boundary kinds of the six domain faces, given as -DBC_XLO=... etc. */
#define BC_WALL 0
#define BC_OPEN 1
#ifndef BC_XLO
#define BC_XLO BC_WALL
#endif
#ifndef BC_XHI
#define BC_XHI BC_WALL
#endif
#ifndef BC_YLO
#define BC_YLO BC_WALL
#endif
#ifndef BC_YHI
#define BC_YHI BC_WALL
#endif
#ifndef BC_ZLO
#define BC_ZLO BC_WALL
#endif
#ifndef BC_ZHI
#define BC_ZHI BC_WALL
#endif

/* Helpers are always inlined: PoCL vectorises a kernel's work-item loop only across
 * code it can see, so a helper left as a call keeps the kernel scalar. */
#define INLINE static inline __attribute__((always_inline))
/* compare-and-select min/max (PoCL calls fmin/fmax out of line, which stops the
 * vectorisation of the work-item loop) */
#define MINF(a, b) ((a) < (b) ? (a) : (b))
#define MAXF(a, b) ((a) > (b) ? (a) : (b))
/* a + t*(b - a): a exactly when t == 0 and when a == b (a constant region stays
 * constant, which (1-t)*a + t*b does not guarantee) */
#define LERP(a, b, t) ((a) + (t) * ((b) - (a)))

#endif
