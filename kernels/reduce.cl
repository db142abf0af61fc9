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
#ifndef RED_CHUNK
#error "RED_CHUNK is defined once in Python (clfluid/cl/constants.py) and passed as -D by clfluid.cl.load_kernels"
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

/* --- the chunk layout (CPU devices) ----------------------------------------------
 * Work-item g alone reduces the RED_CHUNK consecutive elements from g * RED_CHUNK, as
 * unaligned float8 loads into four float8 accumulators (four independent chains per
 * lane: an add's latency is four of its issue slots), then adds the 32 chain sums
 * pairwise; the last, partial chunk is added by its work-item element by element. One
 * kernel, one launch, no barrier and no local memory: on the 2-core CPU the group
 * kernels above spent most of their time in PoCL's barrier regions and the serial
 * group sum (a dot of 0.5 M elements in a step: 66 us against 49 us for this one,
 * 464 against 197 us in a loaded phase; docs/benchmarks.md). Accuracy: a chain adds RED_CHUNK / 32 = 32 values, then 5 pairwise
 * levels: ~37 float32 roundings relative to the chunk's sum of magnitudes, as the
 * group layout's ~27. The host adds the ceil(n / RED_CHUNK) partials in float64.
 * Elements are the float8 lanes; a chunk is 32 float8 per chain step, so RED_CHUNK
 * must be a multiple of 32. */
#if RED_CHUNK % 32 != 0
#error "the chunk kernels read RED_CHUNK elements as four chains of float8: RED_CHUNK must be a multiple of 32"
#endif

__kernel void chunk_dot(__global const float* a, int a_off, __global const float* b, int b_off,
                        __global float* partial, int n)
{
    const int g = get_global_id(0), e0 = g * RED_CHUNK;
    a += a_off + e0;
    b += b_off + e0;
    float out;
    if (e0 + RED_CHUNK <= n) {
        float8 s0 = 0.0f, s1 = 0.0f, s2 = 0.0f, s3 = 0.0f;
        for (int t = 0; t < RED_CHUNK; t += 32) {
            s0 += LD8(a + t) * LD8(b + t);
            s1 += LD8(a + t + 8) * LD8(b + t + 8);
            s2 += LD8(a + t + 16) * LD8(b + t + 16);
            s3 += LD8(a + t + 24) * LD8(b + t + 24);
        }
        const float8 s = (s0 + s1) + (s2 + s3);
        HSUM8(s, out);
    } else {
        out = 0.0f;
        for (int t = 0; t < n - e0; ++t)
            out += a[t] * b[t];
    }
    partial[g] = out;
}

__kernel void chunk_sum(__global const float* a, int a_off, __global float* partial, int n)
{
    const int g = get_global_id(0), e0 = g * RED_CHUNK;
    a += a_off + e0;
    float out;
    if (e0 + RED_CHUNK <= n) {
        float8 s0 = 0.0f, s1 = 0.0f, s2 = 0.0f, s3 = 0.0f;
        for (int t = 0; t < RED_CHUNK; t += 32) {
            s0 += LD8(a + t);
            s1 += LD8(a + t + 8);
            s2 += LD8(a + t + 16);
            s3 += LD8(a + t + 24);
        }
        const float8 s = (s0 + s1) + (s2 + s3);
        HSUM8(s, out);
    } else {
        out = 0.0f;
        for (int t = 0; t < n - e0; ++t)
            out += a[t];
    }
    partial[g] = out;
}

/* max |a|, NaNs skipped (a comparison with NaN is false), as partial_max_abs */
#define MAX_ABS_STEP(acc, v)                                              \
    do {                                                                  \
        const float8 v_ = (v);                                            \
        const float8 m_ = (v_ < 0.0f) ? -v_ : v_;                         \
        (acc) = (m_ > (acc)) ? m_ : (acc);                                \
    } while (0)
__kernel void chunk_max_abs(__global const float* a, int a_off, __global float* partial, int n)
{
    const int g = get_global_id(0), e0 = g * RED_CHUNK;
    a += a_off + e0;
    float out = 0.0f;
    if (e0 + RED_CHUNK <= n) {
        float8 s0 = 0.0f, s1 = 0.0f;
        for (int t = 0; t < RED_CHUNK; t += 16) {
            MAX_ABS_STEP(s0, LD8(a + t));
            MAX_ABS_STEP(s1, LD8(a + t + 8));
        }
        MAX_ABS_STEP(s0, s1);
        for (int l = 0; l < 8; ++l)
            out = (s0[l] > out) ? s0[l] : out;
    } else {
        for (int t = 0; t < n - e0; ++t) {
            const float m = (a[t] < 0.0f) ? -a[t] : a[t];
            out = (m > out) ? m : out;
        }
    }
    partial[g] = out;
}

/* the number of NaN and +-inf elements, on the bit pattern as partial_count_nonfinite */
__kernel void chunk_count_nonfinite(__global const float* a, int a_off, __global uint* partial, int n)
{
    const int g = get_global_id(0), e0 = g * RED_CHUNK;
    a += a_off + e0;
    uint out = 0u;
    if (e0 + RED_CHUNK <= n) {
        int8 s = 0; /* a true comparison is -1 in every lane */
        for (int t = 0; t < RED_CHUNK; t += 8)
            s -= (LD8U(a + t) & 0x7f800000u) == 0x7f800000u;
        int hs;
        HSUM8(s, hs);
        out = (uint)hs;
    } else {
        for (int t = 0; t < n - e0; ++t)
            out += ((as_uint(a[t]) & 0x7f800000u) == 0x7f800000u) ? 1u : 0u;
    }
    partial[g] = out;
}
