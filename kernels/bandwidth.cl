/* Memory-bandwidth yardstick for the benchmarks: a plain streaming copy.
 *
 * float4 loads/stores, one per work-item, contiguous across work-items: the best case
 * a stencil kernel can hope for. `n4` counts float4 elements; the benchmark sizes the
 * buffers well beyond the last-level cache so that it measures DRAM, not cache. */
__kernel void copy_float4(__global const float4 *src, __global float4 *dst, const int n4)
{
    const int i = get_global_id(0);
    if (i < n4)
        dst[i] = src[i];
}
