/* Two-stage reductions of float32 arrays: dot, sum, max |a|, count of non-finite.
 *
 * Stage 1 (these kernels): the array is cut into blocks of RED_BLOCK = RED_WG * RED_ITEMS
 * consecutive elements, one block per work-group. Work-item l of group g reads the
 * elements  g*RED_BLOCK + l + RED_WG*t,  t = 0 .. RED_ITEMS-1 : at each t the RED_WG
 * work-items of a group touch RED_WG consecutive floats, so PoCL's vectorised
 * work-item loop turns every t into contiguous vector loads, and a group streams one
 * contiguous 4 KiB block (cache- and prefetch-friendly). The t loop has a constant
 * trip count and is unrolled. Each group writes one partial; the host (or a second
 * pass of the same kernel over the partials) finishes.
 *
 * Accuracy: no float32 sum is long. A work-item adds RED_ITEMS = 8 values; work-item
 * 0 adds the RED_WG = 128 work-item values of its group in 8 chains of 16 and adds
 * the 8 chain sums pairwise. So a partial carries at most ~27 float32 roundings
 * (8 + 16 + 3) relative to the sum of the magnitudes of its 1024 terms, whatever
 * the array size, and typically ~sqrt(27) ulps as roundings are random. The
 * partials (ceil(n / 1024), ~2000 for 2e6 elements) are summed in float64 on the
 * host, so the total keeps that relative accuracy.
 *
 * The group reduction is "one barrier, then work-item 0 loops": PoCL turns every
 * barrier-separated region into a loop over the work-items, so a log2 tree costs
 * log2(RED_WG) such regions, most of them nearly empty; one region of 128 serial adds
 * measured cheaper on the 2-core CPU.
 *
 * All kernels take an element offset `off` so that views (pyopencl arrays with a
 * nonzero offset) can be reduced without a copy. Each reduction comes twice: NAME for
 * the groups whose block lies inside the n elements, without a bounds test (a
 * conditional load per element kept PoCL's work-item loop on masked loads, 2-3x slower
 * per element), and NAME_tail for the last, partial group, launched as group g0 (the
 * number of full groups): indices >= n contribute the neutral element.
 */

#ifndef RED_WG
#error "RED_WG is defined once in Python (clfluid/cl/constants.py) and passed as -D by clfluid.cl.load_kernels"
#endif
#ifndef RED_ITEMS
#error "RED_ITEMS is defined once in Python (clfluid/cl/constants.py) and passed as -D by clfluid.cl.load_kernels"
#endif
#if RED_WG % 8 != 0
#error "GROUP_SUM adds RED_WG values in 8 chains: RED_WG must be a multiple of 8"
#endif
#define RED_BLOCK (RED_WG * RED_ITEMS)
#define IN_N(e) ((e) < n)
#define ALWAYS(e) 1

/* Sum of the RED_WG local values by work-item 0, in 8 interleaved partial sums: 8
 * independent dependency chains instead of one (a single serial chain, or a Kahan
 * sum, is latency-bound: ~4 cycles per add, which made the group sums a third of
 * the kernel's time). Each chain adds RED_WG / 8 values. */
#define GROUP_SUM(sh, result)                                             \
    do {                                                                  \
        float a_[8] = {0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f};  \
        for (int t_ = 0; t_ < RED_WG; t_ += 8) {                          \
            a_[0] += (sh)[t_];     a_[1] += (sh)[t_ + 1];                 \
            a_[2] += (sh)[t_ + 2]; a_[3] += (sh)[t_ + 3];                 \
            a_[4] += (sh)[t_ + 4]; a_[5] += (sh)[t_ + 5];                 \
            a_[6] += (sh)[t_ + 6]; a_[7] += (sh)[t_ + 7];                 \
        }                                                                 \
        (result) = ((a_[0] + a_[1]) + (a_[2] + a_[3]))                    \
                 + ((a_[4] + a_[5]) + (a_[6] + a_[7]));                   \
    } while (0)

#define PARTIAL_DOT(NAME, IN_RANGE)                                \
__kernel void NAME(__global const float* a, int a_off,             \
                          __global const float* b, int b_off,      \
                          __global float* partial, int n, int g0)  \
{                                                                  \
    __local float sh[RED_WG];                                      \
    const int l = get_local_id(0);                                 \
    const int base = (get_group_id(0) + g0) * RED_BLOCK + l;       \
    float acc = 0.0f;                                              \
_Pragma("unroll")                                                  \
    for (int t = 0; t < RED_ITEMS; ++t) {                          \
        const int e = base + RED_WG * t;                           \
        if (IN_RANGE(e))                                           \
            acc += a[a_off + e] * b[b_off + e];                    \
    }                                                              \
    sh[l] = acc;                                                   \
    barrier(CLK_LOCAL_MEM_FENCE);                                  \
    if (l == 0) {                                                  \
        float s;                                                   \
        GROUP_SUM(sh, s);                                          \
        partial[get_group_id(0) + g0] = s;                         \
    }                                                              \
}
PARTIAL_DOT(partial_dot, ALWAYS)
PARTIAL_DOT(partial_dot_tail, IN_N)

#define PARTIAL_SUM(NAME, IN_RANGE)                                \
__kernel void NAME(__global const float* a, int a_off,             \
                          __global float* partial, int n, int g0)  \
{                                                                  \
    __local float sh[RED_WG];                                      \
    const int l = get_local_id(0);                                 \
    const int base = (get_group_id(0) + g0) * RED_BLOCK + l;       \
    float acc = 0.0f;                                              \
_Pragma("unroll")                                                  \
    for (int t = 0; t < RED_ITEMS; ++t) {                          \
        const int e = base + RED_WG * t;                           \
        if (IN_RANGE(e))                                           \
            acc += a[a_off + e];                                   \
    }                                                              \
    sh[l] = acc;                                                   \
    barrier(CLK_LOCAL_MEM_FENCE);                                  \
    if (l == 0) {                                                  \
        float s;                                                   \
        GROUP_SUM(sh, s);                                          \
        partial[get_group_id(0) + g0] = s;                         \
    }                                                              \
}
PARTIAL_SUM(partial_sum, ALWAYS)
PARTIAL_SUM(partial_sum_tail, IN_N)

/* max |a| over the finite and infinite elements. Written with comparisons, not
 * fmax/fabs, which PoCL implements as calls that stop the work-item loop from
 * vectorising. A comparison with NaN is false, so NaNs are skipped (count them with
 * partial_count_nonfinite). */
#define PARTIAL_MAX_ABS(NAME, IN_RANGE)                                \
__kernel void NAME(__global const float* a, int a_off,                 \
                              __global float* partial, int n, int g0)  \
{                                                                      \
    __local float sh[RED_WG];                                          \
    const int l = get_local_id(0);                                     \
    const int base = (get_group_id(0) + g0) * RED_BLOCK + l;           \
    float acc = 0.0f;                                                  \
_Pragma("unroll")                                                      \
    for (int t = 0; t < RED_ITEMS; ++t) {                              \
        const int e = base + RED_WG * t;                               \
        if (IN_RANGE(e)) {                                             \
            const float v = a[a_off + e];                              \
            const float m = (v < 0.0f) ? -v : v;                       \
            acc = (m > acc) ? m : acc;                                 \
        }                                                              \
    }                                                                  \
    sh[l] = acc;                                                       \
    barrier(CLK_LOCAL_MEM_FENCE);                                      \
    if (l == 0) {                                                      \
        float s = 0.0f;                                                \
        for (int t = 0; t < RED_WG; ++t)                               \
            s = (sh[t] > s) ? sh[t] : s;                               \
        partial[get_group_id(0) + g0] = s;                             \
    }                                                                  \
}
PARTIAL_MAX_ABS(partial_max_abs, ALWAYS)
PARTIAL_MAX_ABS(partial_max_abs_tail, IN_N)

/* Non-finite test on the bit pattern (exponent all ones = inf or NaN), so it holds
 * whatever floating-point assumptions the compiler makes about isnan/isinf. */
#define PARTIAL_COUNT_NONFINITE(NAME, IN_RANGE)                                       \
__kernel void NAME(__global const float* a, int a_off,                                \
                                      __global uint* partial, int n, int g0)          \
{                                                                                     \
    __local uint sh[RED_WG];                                                          \
    const int l = get_local_id(0);                                                    \
    const int base = (get_group_id(0) + g0) * RED_BLOCK + l;                          \
    uint acc = 0u;                                                                    \
_Pragma("unroll")                                                                     \
    for (int t = 0; t < RED_ITEMS; ++t) {                                             \
        const int e = base + RED_WG * t;                                              \
        if (IN_RANGE(e))                                                              \
            acc += ((as_uint(a[a_off + e]) & 0x7f800000u) == 0x7f800000u) ? 1u : 0u;  \
    }                                                                                 \
    sh[l] = acc;                                                                      \
    barrier(CLK_LOCAL_MEM_FENCE);                                                     \
    if (l == 0) {                                                                     \
        uint s = 0u;                                                                  \
        for (int t = 0; t < RED_WG; ++t)                                              \
            s += sh[t];                                                               \
        partial[get_group_id(0) + g0] = s;                                            \
    }                                                                                 \
}
PARTIAL_COUNT_NONFINITE(partial_count_nonfinite, ALWAYS)
PARTIAL_COUNT_NONFINITE(partial_count_nonfinite_tail, IN_N)
