/* envmap_glossy.cl: one prefiltered glossy level of a cube map (cltex/envmap_mip.py
 * ``phong_level``): out(d) = sum_w L(w) max(d . w, 0)^e dw / sum_w max(d . w, 0)^e dw over
 * every source texel w (dw its solid angle), the float64 formula of
 * envmap_reference.phong_prefilter in float32, one output texel per work-item.
 * src: CLTEX_CHANNELS planes of nsrc texels; sdir: 4 floats per source texel (unit
 * direction, solid angle); ddir: 3 floats per output texel; out: CLTEX_CHANNELS planes
 * of ndst texels. Every index is below nsrc or ndst: no input reads outside a buffer.
 */
#include "common.h"

#ifndef CLTEX_CHANNELS
#define CLTEX_CHANNELS 3
#endif

__kernel void phong_level(__global const float *src, __global const float *sdir, int nsrc,
                          __global const float *ddir, int ndst, float e, __global float *out)
{
    int i = get_global_id(0);
    if (i >= ndst)
        return;
    float dx = ddir[3 * i], dy = ddir[3 * i + 1], dz = ddir[3 * i + 2];
    float acc[CLTEX_CHANNELS];
    for (int c = 0; c < CLTEX_CHANNELS; ++c)
        acc[c] = 0.0f;
    float wsum = 0.0f;
    for (int k = 0; k < nsrc; ++k) {
        float cosine = dx * sdir[4 * k] + dy * sdir[4 * k + 1] + dz * sdir[4 * k + 2];
        if (cosine > 0.0f) {
            float w = exp(e * log(cosine)) * sdir[4 * k + 3];
            wsum += w;
            for (int c = 0; c < CLTEX_CHANNELS; ++c)
                acc[c] += w * src[c * nsrc + k];
        }
    }
    float inv = wsum > 0.0f ? 1.0f / wsum : 0.0f;
    for (int c = 0; c < CLTEX_CHANNELS; ++c)
        out[c * ndst + i] = acc[c] * inv;
}
