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

/* Explicit vectors of VW samples per work-item (-DVW=1, 2, 4 or 8, chosen by the host
 * from the device: clfluid.cl.launch.device_vector_width), for the kernels whose
 * work-item loop PoCL's implicit vectorisation leaves scalar on some CPUs (gathers on
 * a target without fast gathers, see kernels/advect.cl). realv/intv are float/int
 * when VW is 1. GATHER reads VW arbitrary elements (VW scalar loads); LOADC and STORE
 * read and write the work-item's own consecutive samples (whole unaligned vectors when its lanes
 * are all inside the row, `full`; else clamped lanes are gathered and not stored: the
 * kernel defines `full` and `nlanes`). */
#ifndef VW
#define VW 1
#endif

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#if VW == 1
typedef float realv;
typedef int intv;
#define TO_INT(x) ((int)(x))
#define TO_REAL(x) ((float)(x))
#define LANES 0
#define LANE0(x) (x)
#define GATHER(q, ix) ((q)[ix])
#define GATHER_INT(q, ix) ((int)(q)[ix])
#else
typedef CAT(float, VW) realv;
typedef CAT(int, VW) intv;
#define TO_INT(x) CAT(convert_int, VW)(x)
#define TO_REAL(x) CAT(convert_float, VW)(x)
#if VW == 2
#define LANES ((intv)(0, 1))
#define GATHER_(T, q, ix) ((T)((q)[(ix).s0], (q)[(ix).s1]))
#elif VW == 4
#define LANES ((intv)(0, 1, 2, 3))
#define GATHER_(T, q, ix) ((T)((q)[(ix).s0], (q)[(ix).s1], (q)[(ix).s2], (q)[(ix).s3]))
#elif VW == 8
#define LANES ((intv)(0, 1, 2, 3, 4, 5, 6, 7))
#define GATHER_(T, q, ix) ((T)((q)[(ix).s0], (q)[(ix).s1], (q)[(ix).s2], (q)[(ix).s3], \
                               (q)[(ix).s4], (q)[(ix).s5], (q)[(ix).s6], (q)[(ix).s7]))
#else
#error "VW must be 1, 2, 4 or 8"
#endif
#define GATHER(q, ix) GATHER_(realv, q, ix)
#define LANE0(x) ((x).s0)
/* all lanes of a comparison result (-1 or 0 each) set, inline: PoCL calls the
 * library's all() out of line (see MINF), which took a sixth of the advection */
#define ALL2_(m) (((m).s0 & (m).s1) != 0)
#define ALL4_(m) ALL2_((m).lo & (m).hi)
#define ALL8_(m) ALL4_((m).lo & (m).hi)
#define ALL_LANES(m) CAT(CAT(ALL, VW), _)(m)
#define GATHER_INT(q, ix) GATHER_(intv, q, ix)
#endif

/* Reads and writes at the work-item's own samples: the indices ix are consecutive
 * (ix = ix.s0 + lane) when the work-item's vector lies inside its row (`full`), else
 * some lanes are clamped and the reads are gathered; a clamped lane is never stored. */
#if VW == 1
#define LOADC(q, ix) ((q)[ix])
#define STORE(out, ix, val) ((out)[ix] = (val))
#else
/* An unaligned vector type instead of vloadN/vstoreN: PoCL 3.0 calls those out of line
 * where its library and the kernels are built for different CPU features (see
 * kernels/forces.cl), one call per load; a dereference is an inline unaligned load. */
typedef float realv_u __attribute__((ext_vector_type(VW), aligned(4)));
#define VLOAD(p) (*(const __global realv_u *)(p))
#define VSTORE(p, v) (*(__global realv_u *)(p) = (v))
#define LOADC(q, ix) (full ? VLOAD((q) + (ix).s0) : GATHER(q, ix))
#define STORE(out, ix, val)                                                        \
    do {                                                                            \
        const realv v_ = (val);                                                     \
        if (full) {                                                                 \
            VSTORE((out) + (ix).s0, v_);                                            \
        } else {                                                                    \
            const intv ix_ = (ix);                                                  \
            for (int l_ = 0; l_ < nlanes; ++l_)                                     \
                (out)[((const int *)&ix_)[l_]] = ((const float *)&v_)[l_];          \
        }                                                                           \
    } while (0)
#endif

/* Row kernels: work-item (i0 / VW, j, k) of the NDRange (ceil(nx / VW), ny, nz) does the
 * VW cells i0 .. i0 + VW - 1 of row (j, k); lanes past the row's end are clamped onto
 * its last cell (i, c), computed and never stored (STORE). */
#define ROW_PROLOGUE(NX, NY) ROW_PROLOGUE_AT(NX, NY, get_global_id(0), get_global_id(1), get_global_id(2))
/* the same for the row vector (gx, gy, gz) given as arguments (a row function called
 * from a loop, kernels/pressure.cl coarse_visit) */
#define ROW_PROLOGUE_AT(NX, NY, GX, GY, GZ)                                       \
    const int i0 = (GX) * VW, j = (GY), k = (GZ);                                 \
    if (i0 >= (NX)) return; /* padding work-items */                              \
    const int nlanes = (NX) - i0 < VW ? (NX) - i0 : VW;                           \
    const bool full = nlanes == VW;                                               \
    const intv i = MINF((intv)i0 + LANES, (intv)((NX) - 1));                      \
    const intv c = IDX3(i, j, k, NX, NY);                                         \
    (void)full; (void)nlanes

/* The statements given, compiled twice after a ROW_PROLOGUE: once for full vectors and
 * once for the last of a row, with `full` a literal in each, so that LOADC's and STORE's
 * test folds away instead of branching at every load (the blurs of kernels/guide.cl:
 * 20-30 % faster; the advection's kernels, dominated by their gathers, were not). */
#define FULL_SPLIT(...)                                                                  \
    do {                                                                                \
        if (full) { const bool full = true; __VA_ARGS__ }                               \
        else { const bool full = false; __VA_ARGS__ }                                   \
    } while (0)

/* The loads of a row function (x_row), which takes `vec`: true where every whole
 * vector it reads lies inside the arrays (a fit test of the kernel's program), so that the x neighbours
 * (c - 1, c + 1), the rows above and below and the partial vector at a row's end are
 * all unaligned vector loads (the lanes past the row read cells of the next row, and
 * are never stored); false for the few work-items at the ends of the array, which
 * gather at clamped indices. Each kernel calls its row function with a literal true or
 * false (ROW_DISPATCH_IF), so each copy is compiled without a test per load: per-load
 * tests cost about 2x. A lane whose neighbour lies beyond the grid edge reads
 * something in bounds, and the caller selects 0. */
#if VW == 1
#define RL(q, ix) ((q)[ix])
#define RLS(q, ix, s, n) ((q)[(ix) + (s)])
#define RLU8(q, ix) ((int)(q)[ix])
#define RLU8S(q, ix, s, n) ((int)(q)[(ix) + (s)])
#else
#define RL(q, ix) (vec ? VLOAD((q) + LANE0(ix)) : GATHER(q, ix))
#define RLS(q, ix, s, n) (vec ? VLOAD((q) + LANE0(ix) + (s)) \
                              : GATHER(q, MAXF(MINF((ix) + (s), (intv)((n) - 1)), (intv)0)))
typedef uchar ucharv_u __attribute__((ext_vector_type(VW), aligned(1)));
#define RLU8(q, ix) (vec ? TO_INT(*(const __global ucharv_u *)((q) + LANE0(ix))) : GATHER_INT(q, ix))
#define RLU8S(q, ix, s, n) (vec ? TO_INT(*(const __global ucharv_u *)((q) + LANE0(ix) + (s))) \
                                : GATHER_INT(q, MAXF(MINF((ix) + (s), (intv)((n) - 1)), (intv)0)))
#endif

#define ROW_DISPATCH_IF(fits, fn, ...) \
    do { if (fits) fn(__VA_ARGS__, true); else fn(__VA_ARGS__, false); } while (0)

/* Whole float8 reads and writes at any float address (the chunk layout of
 * kernels/reduce.cl and update_solution_chunk, the dense coarsest solve): an unaligned
 * vector type, which PoCL turns into inline unaligned loads (vload8 can be a call, see
 * realv_u above) */
typedef float float8_u __attribute__((ext_vector_type(8), aligned(4)));
typedef uint uint8_u __attribute__((ext_vector_type(8), aligned(4)));
#define LD8(p) (*(const __global float8_u *)(p))
#define LD8U(p) (*(const __global uint8_u *)(p))
#define ST8(p, v) (*(__global float8_u *)(p) = (v))
/* the pairwise sum of the lanes of s (a float8 or int8) into the scalar out */
#define HSUM8(s, out)                                                     \
    do {                                                                  \
        const __typeof__((s).lo) h4_ = (s).lo + (s).hi;                   \
        const __typeof__((s).s01) h2_ = h4_.lo + h4_.hi;                  \
        (out) = h2_.x + h2_.y;                                            \
    } while (0)

#endif
