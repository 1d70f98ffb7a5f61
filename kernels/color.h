/* color.h: texture fetches (wrap modes, bilinear taps) and colour transforms shared by
 * bump.cl and shade.cl. Call-free arithmetic only, so PoCL's vectoriser keeps going.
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

/* i mod n in [0, n) without integer division (which does not vectorise); |i| < 2^24.
 * The quotient uses the reciprocal of n (loop-invariant: hoisted out of the work-item
 * loop, where a division per call costs ~10% of bump_derivs); it may be one off, which the
 * two corrections below repair. */
CLTEX_INLINE int cltex_imod(int i, int n)
{
    real rn = REAL_C(1.0) / (real)n;
    int q = (int)cltex_floor((real)i * rn);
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

/* CLTEX_AFTER: common.h. */

/* Wrapped texel indices stepped from one another: cltex_wrap_first gives wrap(i) and a
 * state *t; cltex_wrap_next / cltex_wrap_prev give wrap(i + 1) / wrap(i - 1) from a =
 * wrap(i) and move t along. One division for a whole row of taps, and each index depends
 * on the previous one (SLP cannot pair them). */
CLTEX_INLINE int cltex_wrap_first(int i, int n, int *t)
{
#if CLTEX_WRAP == 0
    *t = cltex_imod(i, n);
    return *t;
#elif CLTEX_WRAP == 1
    *t = i;
    i = i < 0 ? 0 : i;
    return i > n - 1 ? n - 1 : i;
#else
    int m = cltex_imod(i, 2 * n);
    *t = m;
    return m >= n ? 2 * n - 1 - m : m;
#endif
}

CLTEX_INLINE int cltex_wrap_next(int a, int n, int *t)
{
#if CLTEX_WRAP == 0
    int b = a + 1 == n ? 0 : a + 1;
    *t = b;
    return b;
#elif CLTEX_WRAP == 1
    int i = *t;
    *t = i + 1;
    return ((i >= 0) & (i < n - 1)) ? a + 1 : a;
#else
    int m = *t;                              /* m in [0, 2n): a = m or 2n - 1 - m */
    *t = m + 1 == 2 * n ? 0 : m + 1;
    return m < n - 1 ? a + 1 : (((m == n - 1) | (m == 2 * n - 1)) ? a : a - 1);
#endif
}

CLTEX_INLINE int cltex_wrap_prev(int a, int n, int *t)
{
#if CLTEX_WRAP == 0
    int b = a == 0 ? n - 1 : a - 1;
    *t = b;
    return b;
#elif CLTEX_WRAP == 1
    int i = *t;
    *t = i - 1;
    return ((i > 0) & (i <= n - 1)) ? a - 1 : a;
#else
    int m = *t;
    *t = m == 0 ? 2 * n - 1 : m - 1;
    return ((m > 0) & (m < n)) ? a - 1 : (((m == 0) | (m == n)) ? a : a + 1);
#endif
}

/* Bilinear taps at uv (texel centres at half-integers, see the header): the four texel
 * offsets into a (h, w) plane and the fractions. The y chain starts after the x chain. */
CLTEX_INLINE void cltex_bilinear_taps(int w, int h, real u, real v, int *o00, int *o01,
                                      int *o10, int *o11, real *fx, real *fy)
{
    int t;
    real x = u * (real)w - REAL_C(0.5);
    real x0 = cltex_floor(x);
    *fx = x - x0;
    int c0 = cltex_wrap_first((int)x0, w, &t);
    int c1 = cltex_wrap_next(c0, w, &t);
    real y = (REAL_C(1.0) - v) * (real)h - REAL_C(0.5) + CLTEX_AFTER(*fx + (real)c1);
    real y0 = cltex_floor(y);
    *fy = y - y0;
    int r0 = cltex_wrap_first((int)y0, h, &t);
    int r1 = cltex_wrap_next(r0, h, &t);
    r0 *= w;
    r1 *= w;
    *o00 = r0 + c0; *o01 = r0 + c1; *o10 = r1 + c0; *o11 = r1 + c1;
}

/* The bilinear blend of one plane at the taps; link: a value the fetch must come after. */
CLTEX_INLINE real cltex_bilinear_fetch(__global const float *tex, int o00, int o01, int o10,
                                       int o11, real fx, real fy, real link)
{
    real a = (real)tex[o00] + CLTEX_AFTER(link), b = (real)tex[o01];
    real top = a + fx * (b - a);
    real c = (real)tex[o10] + CLTEX_AFTER(top), d = (real)tex[o11];
    real bot = c + fx * (d - c);
    return top + fy * (bot - top);
}

/* Bilinear fetch at uv. */
CLTEX_INLINE real cltex_bilinear(__global const float *tex, int w, int h, real u, real v)
{
    int o00, o01, o10, o11;
    real fx, fy;
    cltex_bilinear_taps(w, h, u, v, &o00, &o01, &o10, &o11, &fx, &fy);
    return cltex_bilinear_fetch(tex, o00, o01, o10, o11, fx, fy, fy);
}

/* Catmull-Rom weights (Keys a = -1/2): interpolating, reproduces quadratics. Bicubic
 * sampling is in bump.cl (bump_derivs), over a footprint shared by all its samples. */
#define CLTEX_CR_WEIGHTS(t, w0, w1, w2, w3)                                   \
    real w0 = (t) * ((t) * (REAL_C(-0.5) * (t) + REAL_C(1.0)) - REAL_C(0.5)); \
    real w1 = (t) * (t) * (REAL_C(1.5) * (t) - REAL_C(2.5)) + REAL_C(1.0);    \
    real w2 = (t) * ((t) * (REAL_C(-1.5) * (t) + REAL_C(2.0)) + REAL_C(0.5)); \
    real w3 = (t) * (t) * (REAL_C(0.5) * (t) - REAL_C(0.5));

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

/* IEC 61966-2-1 sRGB transfer functions on [0, 1] (input clipped). The encode is the
 * costliest part of shading (~30% of render()), but the cheaper forms tried (a m^(5/12)
 * 2^(5e/12) polynomial; this one without exp2f's clamps) tip LLVM's SLP pass into pairing
 * the three channels' copies, which stops the vectoriser, and linking them with
 * CLTEX_AFTER serialises them to no gain. */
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

/* An 8-bit level of c in [0, 1] as cltex.imageio.to_unorm(c, 8) rounds the float32 c:
 * clipped (NaN -> 0), then the exact product P = 255 c to the nearest integer, ties to
 * even. With k the integer part of the rounded product and m = k + 1/2, P - m has the
 * sign of (256 c - m) - c, where 256 c is exact and so is its difference with m wherever
 * that decides (Sterbenz): one comparison, no fma or floor (out-of-line calls in PoCL). */
CLTEX_INLINE uchar cltex_unorm8(float c)
{
    c = c >= 0.0f ? (c < 1.0f ? c : 1.0f) : 0.0f;
    int k = (int)(c * 255.0f);
    float m = (float)k + 0.5f;
    float t = c * 256.0f - m;
    k += t > c ? 1 : (t < c ? 0 : (k & 1));
    return (uchar)(k < 255 ? k : 255);
}

#endif /* CLTEX_COLOR_H */
