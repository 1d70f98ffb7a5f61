/* color.h: texture fetches (wrap modes, bilinear, bicubic) and colour transforms shared
 * by bump.cl and shade.cl. Call-free arithmetic only, so PoCL's vectoriser keeps going.
 *
 * Texture layout: a planar (H, W) float image, row 0 on top; uv in [0, 1]^2 with v up,
 * so texel (r, c) has its centre at u = (c + 1/2) / W, v = 1 - (r + 1/2) / H.
 * Wrap (build option CLTEX_WRAP): 0 repeat, 1 clamp to edge, 2 mirrored repeat.
 */
#ifndef CLTEX_COLOR_H
#define CLTEX_COLOR_H
#include "common.h"

#ifndef CLTEX_WRAP
#define CLTEX_WRAP 0
#endif

/* i mod n in [0, n) without integer division (which does not vectorise); |i| < 2^24 */
CLTEX_INLINE int cltex_imod(int i, int n)
{
    int q = (int)cltex_floor((real)i / (real)n);
    int r = i - q * n;
    r += r < 0 ? n : 0;
    return r >= n ? r - n : r;
}

/* A texel index wrapped into [0, n) by the build's wrap mode. */
CLTEX_INLINE int cltex_wrap(int i, int n)
{
#if CLTEX_WRAP == 0
    return cltex_imod(i, n);
#elif CLTEX_WRAP == 1
    i = i < 0 ? 0 : i;
    return i > n - 1 ? n - 1 : i;
#else
    int t = cltex_imod(i, 2 * n);          /* GL_MIRRORED_REPEAT: period 2n, reflected */
    return t >= n ? 2 * n - 1 - t : t;
#endif
}

/* Bilinear fetch at uv (texel centres at half-integers, see the header). */
CLTEX_INLINE real cltex_bilinear(__global const float *tex, int w, int h, real u, real v)
{
    real x = u * (real)w - REAL_C(0.5);
    real y = (REAL_C(1.0) - v) * (real)h - REAL_C(0.5);
    real x0 = cltex_floor(x), y0 = cltex_floor(y);
    real fx = x - x0, fy = y - y0;
    int c0 = cltex_wrap((int)x0, w), c1 = cltex_wrap((int)x0 + 1, w);
    int r0 = cltex_wrap((int)y0, h) * w, r1 = cltex_wrap((int)y0 + 1, h) * w;
    real a = (real)tex[r0 + c0], b = (real)tex[r0 + c1];
    real c = (real)tex[r1 + c0], d = (real)tex[r1 + c1];
    real top = a + fx * (b - a), bot = c + fx * (d - c);
    return top + fy * (bot - top);
}

/* Catmull-Rom weights (Keys a = -1/2): interpolating, reproduces quadratics. */
#define CLTEX_CR_WEIGHTS(t, w0, w1, w2, w3)                                   \
    real w0 = (t) * ((t) * (REAL_C(-0.5) * (t) + REAL_C(1.0)) - REAL_C(0.5)); \
    real w1 = (t) * (t) * (REAL_C(1.5) * (t) - REAL_C(2.5)) + REAL_C(1.0);    \
    real w2 = (t) * ((t) * (REAL_C(-1.5) * (t) + REAL_C(2.0)) + REAL_C(0.5)); \
    real w3 = (t) * (t) * (REAL_C(0.5) * (t) - REAL_C(0.5));

CLTEX_INLINE real cltex_cr_row(__global const float *row, int c0, int c1, int c2, int c3,
                               real w0, real w1, real w2, real w3, real ref)
{
    return w0 * ((real)row[c0] - ref) + w1 * ((real)row[c1] - ref)
         + w2 * ((real)row[c2] - ref) + w3 * ((real)row[c3] - ref);
}

/* Bicubic (Catmull-Rom) fetch at uv: 4 x 4 texels, summed as offsets from the nearest
 * lower-left texel so that a constant texture comes back exactly (the rounded weights
 * do not sum to 1 exactly). */
CLTEX_INLINE real cltex_bicubic(__global const float *tex, int w, int h, real u, real v)
{
    real x = u * (real)w - REAL_C(0.5);
    real y = (REAL_C(1.0) - v) * (real)h - REAL_C(0.5);
    real x0 = cltex_floor(x), y0 = cltex_floor(y);
    real fx = x - x0, fy = y - y0;
    int ix = (int)x0, iy = (int)y0;
    int c0 = cltex_wrap(ix - 1, w), c1 = cltex_wrap(ix, w);
    int c2 = cltex_wrap(ix + 1, w), c3 = cltex_wrap(ix + 2, w);
    CLTEX_CR_WEIGHTS(fx, a0, a1, a2, a3)
    CLTEX_CR_WEIGHTS(fy, b0, b1, b2, b3)
    int r1 = cltex_wrap(iy, h) * w;
    real ref = (real)tex[r1 + c1];
    real s = b0 * cltex_cr_row(tex + cltex_wrap(iy - 1, h) * w, c0, c1, c2, c3, a0, a1, a2, a3, ref);
    s += b1 * cltex_cr_row(tex + r1, c0, c1, c2, c3, a0, a1, a2, a3, ref);
    s += b2 * cltex_cr_row(tex + cltex_wrap(iy + 1, h) * w, c0, c1, c2, c3, a0, a1, a2, a3, ref);
    s += b3 * cltex_cr_row(tex + cltex_wrap(iy + 2, h) * w, c0, c1, c2, c3, a0, a1, a2, a3, ref);
    return ref + s;
}

/* 1 / sqrt(x), x > 0 and normal: rsqrt, native_rsqrt and 1 / sqrt are all out-of-line
 * calls in PoCL (they stop the vectoriser), so: the bit-level guess 0x5f375a86 - (bits >> 1)
 * (error < 3.5%) and three Newton steps (relative error ~1e-7), as envmap.cl does. */
CLTEX_INLINE real cltex_rsqrt(real x)
{
#ifdef CLTEX_FP64
    return 1.0 / sqrt(x);
#else
    float y = as_float(0x5f375a86 - (as_int(x) >> 1));
    float hx = 0.5f * x;
    y = y * (1.5f - hx * y * y);
    y = y * (1.5f - hx * y * y);
    return y * (1.5f - hx * y * y);
#endif
}

/* log2 and exp2 without calls (PoCL's are out of line): exponent from the bits, and
 * minimax-style polynomials; relative error about 1e-7 over the ranges used here
 * (x > 0 for log2, |x| < 126 for exp2). Enough for shading exponents and sRGB. */
CLTEX_INLINE float cltex_log2f(float x)
{
    int bits = as_int(x);
    int e = ((bits >> 23) & 255) - 127;
    float m = as_float((bits & 0x007fffff) | 0x3f800000);     /* [1, 2) */
    int big = m > 1.41421356f;                                 /* centre on 1: m in [0.71, 1.41) */
    m = big ? m * 0.5f : m;
    e += big ? 1 : 0;
    float t = (m - 1.0f) / (m + 1.0f), t2 = t * t;             /* log(m) = 2 atanh(t) */
    float s = t * (2.0f + t2 * (0.666666667f + t2 * (0.4f + t2 * (0.285714286f + t2 * 0.222222222f))));
    return (float)e + s * 1.44269504f;
}

CLTEX_INLINE float cltex_exp2f(float x)
{
    x = x < -126.0f ? -126.0f : (x > 126.0f ? 126.0f : x);
    float fi = cltex_floor(x + 0.5f);
    float f = x - fi;                                          /* [-1/2, 1/2): Taylor error < 2e-7 */
    float p = 1.0f + f * (0.693147181f + f * (0.240226507f + f * (0.0555041087f
              + f * (0.00961812911f + f * (0.00133335581f + f * 0.000154035304f)))));
    return p * as_float(((int)fi + 127) << 23);
}

/* x^y for x >= 0 (0 for x = 0). */
CLTEX_INLINE float cltex_powf(float x, float y)
{
    float r = cltex_exp2f(y * cltex_log2f(x > 1e-30f ? x : 1e-30f));
    return x > 0.0f ? r : 0.0f;
}

/* IEC 61966-2-1 sRGB transfer functions on [0, 1] (input clipped). */
CLTEX_INLINE float cltex_linear_to_srgb(float c)
{
    c = c < 0.0f ? 0.0f : (c > 1.0f ? 1.0f : c);
    return c <= 0.0031308f ? 12.92f * c : 1.055f * cltex_powf(c, 1.0f / 2.4f) - 0.055f;
}

CLTEX_INLINE float cltex_srgb_to_linear(float c)
{
    c = c < 0.0f ? 0.0f : (c > 1.0f ? 1.0f : c);
    return c <= 0.04045f ? c / 12.92f : cltex_powf((c + 0.055f) / 1.055f, 2.4f);
}

#endif /* CLTEX_COLOR_H */
