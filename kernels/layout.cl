/* layout.cl: planar (C, n) storage -> interleaved (n, C) rows, so API results come back
 * as the C-contiguous (H, W, C) arrays NumPy works on at full speed (cltex.device_layout).
 *
 *   planes_to_pixels  dst[i * C + c] = src[c * n + i], C = CLTEX_CHANNELS (1..4)
 *
 * real is float, or double with -DCLTEX_FP64 (common.h). A pure copy: the values are the
 * planar ones, bit for bit.
 */
#include "common.h"

#ifndef CLTEX_CHANNELS
#define CLTEX_CHANNELS 3
#endif

__kernel void planes_to_pixels(__global const real *restrict src, __global real *restrict dst,
                               const int n)
{
    const int i = get_global_id(0);
    if (i >= n)
        return;
    for (int c = 0; c < CLTEX_CHANNELS; ++c)
        dst[(size_t)i * CLTEX_CHANNELS + c] = src[(size_t)c * n + i];
}
