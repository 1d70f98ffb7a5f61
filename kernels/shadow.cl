/* shadow.cl: shadow maps (Williams 1978): depth from the light, looked up per pixel.
 *
 * The map's depth per texel comes from the host (cltex/shadow.py ``depth_texels``:
 * orthographic maps d = A dx + B dy + C per raster triangle, perspective ones, the six
 * faces of a point light's cube, 1 / d affine); a texel no triangle won holds
 * CLTEX_SHADOW_FAR (lit).
 *
 * shadow_lookup: the visibility in [0, 1] of n points ((n, 3) positions and unit normals,
 * interleaved, as the G-buffer's channels come) from the map (`closed`: the points lie
 * on a closed surface, whose side turned from the light is in its own shadow; else
 * surfaces are two-sided), per build options:
 *   CLTEX_SHADOW_CUBE    0: one orthographic map (a directional light), 1: a cube of six
 *                        90-degree perspective faces stacked one row apart (a point light)
 *   CLTEX_SHADOW_FILTER  0 hard (the nearest texel), 1 PCF (CLTEX_SHADOW_TAPS^2 bilinear
 *                        compares one texel apart), 2 PCSS (a blocker search, then PCF
 *                        over the penumbra the blockers' mean depth gives)
 * Params (__constant floats): see cltex/shadow.py ``_params`` (the one place that packs
 * them). Bias in light-space depth, with t the map texel's world size at the point and
 * c = n . L (L towards the light): t (bias + slope_bias min(tan(acos c), 10)); the point
 * is first moved by t normal_offset sin(acos c) along n (normal offset). Every fetch is
 * clamped into the map: no host input reads outside it; taps that fall off an
 * orthographic map count as lit (nothing is drawn there).
 * The hard and PCF paths call no builtin (cltex_floor, cltex_abs, cltex_rsqrt, ternaries
 * for clamp and fmin): PoCL keeps floor, clamp, mix and fmin out of line, and one call stops
 * its work-item loop vectoriser (POCL_VECTORIZER_REMARKS=1 prints "vectorized loop").
 */
#include "common.h"

#define CLTEX_SHADOW_FAR 3.0e38f

#ifndef CLTEX_SHADOW_CUBE
#define CLTEX_SHADOW_CUBE 0
#endif
#ifndef CLTEX_SHADOW_FILTER
#define CLTEX_SHADOW_FILTER 1
#endif
#ifndef CLTEX_SHADOW_TAPS
#define CLTEX_SHADOW_TAPS 3
#endif
#define CLTEX_PCSS_SEARCH 5       /* blocker search: 5 x 5 texel fetches */
#define CLTEX_PCSS_TAPS 6         /* penumbra filter: 6 x 6 bilinear compares */

/* 1 where the texel (x, y) (clamped) of the map at row offset `row0` is not nearer the
 * light than z (z already biased), else 0. Off an orthographic map: lit. */
CLTEX_INLINE float cltex_shadow_test(__global const float *depth, int w, int h, int row0,
                                     int x, int y, float z)
{
#if CLTEX_SHADOW_CUBE == 0
    if (x < 0 || y < 0 || x >= w || y >= h)
        return 1.0f;
#endif
    x = x < 0 ? 0 : (x > w - 1 ? w - 1 : x);
    y = y < 0 ? 0 : (y > h - 1 ? h - 1 : y);
    return depth[(row0 + y) * w + x] >= z ? 1.0f : 0.0f;
}

CLTEX_INLINE float cltex_shadow_depth_at(__global const float *depth, int w, int h, int row0,
                                         int x, int y)
{
#if CLTEX_SHADOW_CUBE == 0
    if (x < 0 || y < 0 || x >= w || y >= h)
        return CLTEX_SHADOW_FAR;
#endif
    x = x < 0 ? 0 : (x > w - 1 ? w - 1 : x);
    y = y < 0 ? 0 : (y > h - 1 ? h - 1 : y);
    return depth[(row0 + y) * w + x];
}

/* The bilinearly weighted compare of the four texels around (x, y) (texel units, centres
 * at i + 1/2): GL's LINEAR depth-compare filtering. */
CLTEX_INLINE float cltex_shadow_bilinear(__global const float *depth, int w, int h, int row0,
                                         float x, float y, float z)
{
    float fx0 = cltex_floor(x - 0.5f), fy0 = cltex_floor(y - 0.5f);
    float fx = x - 0.5f - fx0, fy = y - 0.5f - fy0;
    int x0 = (int)fx0, y0 = (int)fy0;
    float a = cltex_shadow_test(depth, w, h, row0, x0, y0, z);
    float b = cltex_shadow_test(depth, w, h, row0, x0 + 1, y0, z);
    float c = cltex_shadow_test(depth, w, h, row0, x0, y0 + 1, z);
    float d = cltex_shadow_test(depth, w, h, row0, x0 + 1, y0 + 1, z);
    float top = a + (b - a) * fx, bot = c + (d - c) * fx;
    return top + (bot - top) * fy;
}

/* PCF: taps x taps bilinear compares spread `spacing` texels apart around (x, y). */
CLTEX_INLINE float cltex_shadow_pcf(__global const float *depth, int w, int h, int row0,
                                    float x, float y, float z, int taps, float spacing)
{
    float sum = 0.0f, mid = 0.5f * (float)(taps - 1);
    for (int j = 0; j < taps; ++j)
        for (int i = 0; i < taps; ++i)
            sum += cltex_shadow_bilinear(depth, w, h, row0, x + ((float)i - mid) * spacing,
                                         y + ((float)j - mid) * spacing, z);
    return sum / (float)(taps * taps);
}

/* The same for spacing 1, read once per texel: taps bilinear compares one texel apart
 * cover taps + 1 texels a side, with weights (1 - f, 1, ..., 1, f) along each axis (f the
 * fraction of the first tap), so (taps + 1)^2 fetches, not 4 taps^2. */
CLTEX_INLINE float cltex_shadow_pcf1(__global const float *depth, int w, int h, int row0,
                                     float x, float y, float z)
{
    float mid = 0.5f * (float)(CLTEX_SHADOW_TAPS - 1);
    float fx0 = cltex_floor(x - mid - 0.5f), fy0 = cltex_floor(y - mid - 0.5f);
    float fx = x - mid - 0.5f - fx0, fy = y - mid - 0.5f - fy0;
    int x0 = (int)fx0, y0 = (int)fy0;
    float sum = 0.0f;
#pragma unroll                /* no loop inside the work-item loop: it can be vectorised */
    for (int j = 0; j <= CLTEX_SHADOW_TAPS; ++j) {
        float wy = j == 0 ? 1.0f - fy : (j == CLTEX_SHADOW_TAPS ? fy : 1.0f);
        float row = 0.0f;
#pragma unroll
        for (int i = 0; i <= CLTEX_SHADOW_TAPS; ++i) {
            float wx = i == 0 ? 1.0f - fx : (i == CLTEX_SHADOW_TAPS ? fx : 1.0f);
            row += wx * cltex_shadow_test(depth, w, h, row0, x0 + i, y0 + j, z);
        }
        sum += wy * row;
    }
    return sum / (float)(CLTEX_SHADOW_TAPS * CLTEX_SHADOW_TAPS);
}

/* P: 0-2 eye (ortho: the map's origin; cube: the light), 3 light kind unused,
 *    4-57 six faces' (right, up, forward) (ortho: face 0 only), 58 half width, 59 half
 *    height (ortho, world units), 60 bias, 61 slope_bias, 62 normal_offset, 63 light size
 *    (ortho: tan of half the angular diameter; cube: the light's radius), 64 nearest
 *    caster depth (PCSS's search bound), 65 max filter radius in texels. */
/* The visibility of the point p with surface normal n (see the file's header). */
CLTEX_INLINE float cltex_shadow_visibility(float px, float py, float pz, float nx, float ny,
                                           float nz, int closed, __global const float *depth,
                                           int w, int h, __constant const float *P)
{
    float ex = P[0], ey = P[1], ez = P[2];
    int face = 0, row0 = 0;
    float lx, ly, lz;                                   /* towards the light, unit */
#if CLTEX_SHADOW_CUBE
    {
        float vx = px - ex, vy = py - ey, vz = pz - ez;
        float ax = cltex_abs(vx), ay = cltex_abs(vy), az = cltex_abs(vz);
        face = (ax >= ay && ax >= az) ? (vx >= 0.0f ? 0 : 1)
             : (ay >= az ? (vy >= 0.0f ? 2 : 3) : (vz >= 0.0f ? 4 : 5));
        float d2 = vx * vx + vy * vy + vz * vz;
        float inv = d2 > 1e-30f ? cltex_rsqrt(d2) : 0.0f;
        lx = -vx * inv; ly = -vy * inv; lz = -vz * inv;
        row0 = face * (h + 1);
    }
#else
    lx = -P[10]; ly = -P[11]; lz = -P[12];
#endif
    __constant const float *B = P + 4 + 9 * face;
    float c = nx * lx + ny * ly + nz * lz;
    if (c < 0.0f) {
        if (closed) {               /* a closed surface's far side: its own body is between */
            return 0.0f;
        }
        c = -c; nx = -nx; ny = -ny; nz = -nz;   /* an open one is two-sided */
    }
    c = c > 0.05f ? c : 0.05f;                  /* as clamp(c, 0.05, 1), NaN -> 0.05 */
    c = c < 1.0f ? c : 1.0f;                    /* float32 n . L can exceed 1 */
    float s2 = 1.0f - c * c > 1e-30f ? 1.0f - c * c : 1e-30f;
    float s = s2 * cltex_rsqrt(s2);             /* sin: sqrt is a call in PoCL */
    float tan_t = s / c < 10.0f ? s / c : 10.0f;
    /* the texel's world size at the point, before the offset */
    float dx0 = px - ex, dy0 = py - ey, dz0 = pz - ez;
    float z0 = dx0 * B[6] + dy0 * B[7] + dz0 * B[8];
#if CLTEX_SHADOW_CUBE
    float texel = 2.0f * z0 / (float)w;
#else
    float texel = 2.0f * P[58] / (float)w;
#endif
    float off = texel * P[62] * s;
    px += nx * off; py += ny * off; pz += nz * off;
    float qx = px - ex, qy = py - ey, qz = pz - ez;
    float xc = qx * B[0] + qy * B[1] + qz * B[2];
    float yc = qx * B[3] + qy * B[4] + qz * B[5];
    float zc = qx * B[6] + qy * B[7] + qz * B[8];
#if CLTEX_SHADOW_CUBE
    float zz = zc > 1e-30f ? zc : 1e-30f;
    float x = 0.5f * (float)w * (1.0f + xc / zz);
    float y = 0.5f * (float)h * (1.0f - yc / zz);
#else
    float x = 0.5f * (float)w * (1.0f + xc / P[58]);
    float y = 0.5f * (float)h * (1.0f - yc / P[59]);
#endif
    float z = zc - texel * (P[60] + P[61] * tan_t);
    float v;
#if CLTEX_SHADOW_CUBE == 0
    if (x < -P[65] - 2.0f || y < -P[65] - 2.0f || x > (float)w + P[65] + 2.0f
        || y > (float)h + P[65] + 2.0f) {          /* off the map with every tap: lit */
        return 1.0f;
    }
#endif
#if CLTEX_SHADOW_FILTER == 0
    v = cltex_shadow_test(depth, w, h, row0, (int)cltex_floor(x), (int)cltex_floor(y), z);
#elif CLTEX_SHADOW_FILTER == 1
    v = cltex_shadow_pcf1(depth, w, h, row0, x, y, z);
#else
    {
        /* blocker search over the region the light's extent can reach from the point */
        float zmin = P[64], rmax = P[65];
#if CLTEX_SHADOW_CUBE
        float search = P[63] * (zc - zmin) / fmax(zmin, 1e-6f) / texel;
#else
        float search = P[63] * (zc - zmin) / texel;
#endif
        search = clamp(search, 1.0f, rmax);
        float sum = 0.0f, count = 0.0f;
        float mid = 0.5f * (float)(CLTEX_PCSS_SEARCH - 1);
        for (int j = 0; j < CLTEX_PCSS_SEARCH; ++j)
            for (int k = 0; k < CLTEX_PCSS_SEARCH; ++k) {
                float d = cltex_shadow_depth_at(depth, w, h, row0,
                    (int)floor(x + ((float)k - mid) / mid * search),
                    (int)floor(y + ((float)j - mid) / mid * search));
                if (d < z) { sum += d; count += 1.0f; }
            }
        if (count == 0.0f) {
            v = 1.0f;
        } else {
            float zb = sum / count;
#if CLTEX_SHADOW_CUBE
            float pen = P[63] * (zc - zb) / fmax(zb, 1e-6f) / texel;
#else
            float pen = P[63] * (zc - zb) / texel;
#endif
            pen = clamp(pen, 0.5f, rmax);
            v = cltex_shadow_pcf(depth, w, h, row0, x, y, z, CLTEX_PCSS_TAPS,
                                 2.0f * pen / (float)CLTEX_PCSS_TAPS);
        }
    }
#endif
    return v;
}

#ifndef CLTEX_SHADOW_GBUFFER   /* the G-buffer lookup's program holds it alone */
__kernel void shadow_lookup(__global const float *pos, __global const float *nrm, int n,
                            int closed, __global const float *depth, int w, int h,
                            __constant const float *P, __global float *vis)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    vis[i] = cltex_shadow_visibility(pos[3 * i], pos[3 * i + 1], pos[3 * i + 2], nrm[3 * i],
                                     nrm[3 * i + 1], nrm[3 * i + 2], closed, depth, w, h, P);
}
#endif

#ifdef CLTEX_SHADOW_GBUFFER
/* The same for the n pixels of a device G-buffer g (planar, cltex/gbuffer_device.py:
 * position planes 0-2, normal 3-5 after `pad` values), into plane `plane` of vis (the
 * shade kernel's visibility planes, n values each). */
__kernel void shadow_lookup_gbuffer(__global const float *g, int pad, int n, int closed,
                                    __global const float *depth, int w, int h,
                                    __constant const float *P, int plane, __global float *vis)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    __global const float *b = g + pad;
    vis[plane * n + i] = cltex_shadow_visibility(b[i], b[n + i], b[2 * n + i], b[3 * n + i],
                                                 b[4 * n + i], b[5 * n + i], closed, depth,
                                                 w, h, P);
}
#endif
