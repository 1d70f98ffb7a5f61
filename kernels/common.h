/* common.h: shared definitions for every cltex kernel.
 *
 * real: the working precision. float unless the program is built with
 *       -DCLTEX_FP64 (then double; needs cl_khr_fp64), so one source gives
 *       both the fast kernel and its float64 variant for accuracy checks.
 * CLTEX_INLINE: PoCL's implicit work-group vectoriser only vectorises code
 *       that is inlined into the kernel, so every helper is forced inline.
 * Hot paths use scalars, not float3: LLVM's loop vectoriser (which PoCL runs over
 * the work-item loop) cannot widen instructions that already return vectors, and
 * no builtin calls (floor, fabs are out of line in PoCL): see cltex_floor.
 */
#ifndef CLTEX_COMMON_H
#define CLTEX_COMMON_H

#define CLTEX_INLINE inline __attribute__((always_inline))

#if defined(CLTEX_FP64) || defined(CLTEX_WOOD_FP64)
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
#endif
#ifdef CLTEX_FP64
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
typedef double real;
typedef double2 real2;
typedef double3 real3;
typedef double4 real4;
#define convert_real3 convert_double3
#define convert_real2 convert_double2
#define convert_real convert_double
#define REAL_C(x) x
#else
typedef float real;
typedef float2 real2;
typedef float3 real3;
typedef float4 real4;
#define convert_real3 convert_float3
#define convert_real2 convert_float2
#define convert_real convert_float
#define REAL_C(x) x##f
#endif

#define CLTEX_PI REAL_C(3.14159265358979323846)
#define CLTEX_PI_D 3.14159265358979323846

/* floor() without a call: PoCL keeps its builtin floor out of line, and one call
 * in the octave loop stops the work-group vectoriser. Values past 2^23 (2^52 in
 * double) are already whole numbers and are returned as they are. */
CLTEX_INLINE real cltex_floor(real x)
{
#ifdef CLTEX_FP64
    real t = (real)(long)x;
    real big = REAL_C(4503599627370496.0);
#else
    real t = (real)(int)x;
    real big = REAL_C(8388608.0);
#endif
    t = t > x ? t - REAL_C(1.0) : t;
    return (x < big && x > -big) ? t : x;
}

/* |x| without a call (PoCL's fabs is out of line too). */
CLTEX_INLINE real cltex_abs(real x)
{
    return x < REAL_C(0.0) ? -x : x;
}

/* Exact product a b = *hi + *lo (Dekker 1971: Veltkamp splitting, no fma; PoCL's fma
 * is an out-of-line call that would stop vectorisation). Contraction is off here, as
 * fused operations would change the split halves. */
CLTEX_INLINE void cltex_two_prod(real a, real b, real *hi, real *lo)
{
#pragma OPENCL FP_CONTRACT OFF
#ifdef CLTEX_FP64
    const real splitter = 134217729.0;   /* 2^27 + 1 */
#else
    const real splitter = 4097.0f;       /* 2^12 + 1 */
#endif
    real ca = splitter * a;
    real ah = ca - (ca - a);
    real cb = splitter * b + REAL_C(0.0) * ah;   /* chained: keeps SLP from pairing a, b */
    real bh = cb - (cb - b);
    real al = a - ah, bl = b - bh;
    real p = a * b;
    *hi = p;
    *lo = ((ah * bh - p) + ah * bl + al * bh) + al * bl;
}

/* sin and cos of 2 pi t, t in turns, by reduction to [-1/4, 1/4] turn and Taylor
 * series to x^13 (error < 1e-7 for float32); builtin sin in double precision. */
CLTEX_INLINE real cltex_sin_turns(real t)
{
#ifdef CLTEX_FP64
    return sin(2.0 * CLTEX_PI_D * t);
#else
    t -= cltex_floor(t + 0.5f);                  /* [-1/2, 1/2) */
    t = t > 0.25f ? 0.5f - t : (t < -0.25f ? -0.5f - t : t);   /* sin(pi - x) = sin x */
    real x = 6.28318530717958647692f * t, x2 = x * x;
    return x * (1.0f + x2 * (-1.0f / 6 + x2 * (1.0f / 120 + x2 * (-1.0f / 5040
             + x2 * (1.0f / 362880 + x2 * (-1.0f / 39916800 + x2 * (1.0f / 6227020800.0f)))))));
#endif
}

CLTEX_INLINE real cltex_cos_turns(real t)
{
    return cltex_sin_turns(t + REAL_C(0.25));
}

/* Split base + rest = c + f, c an integer (through *c), f in [0, 1) returned; base is
 * the large part (whole numbers past 2^23 stay exact), rest a small correction. Used to
 * carry a large coordinate as lattice cell plus fraction without losing the fraction. */
CLTEX_INLINE real cltex_split(real base, real rest, int *c)
{
    real bi = cltex_floor(base);
    real s = (base - bi) + rest;   /* base - floor(base) is exact */
    real k = cltex_floor(s);
    *c = (int)bi + (int)k;
    return s - k;
}

/* 1 / sqrt(x), x > 0 and normal: rsqrt, native_rsqrt and 1 / sqrt are all out-of-line
 * calls in PoCL (they stop the vectoriser), so: the bit-level guess 0x5f375a86 - (bits >> 1)
 * (error < 3.5%) and three Newton steps (relative error ~1e-7). */
CLTEX_INLINE real cltex_rsqrt(real x)
{
#ifdef CLTEX_FP64
    /* double: guess 0x5fe6eb50c7b537a9 - (bits >> 1), four Newton steps (3.4e-2, 1.7e-3,
     * 4.5e-6, 3e-11, then rounding): a few ulps, and no call (sqrt is one) */
    double y = as_double(0x5fe6eb50c7b537a9L - (as_long(x) >> 1));
    double hx = 0.5 * x;
    y = y * (1.5 - hx * y * y);
    y = y * (1.5 - hx * y * y);
    y = y * (1.5 - hx * y * y);
    return y * (1.5 - hx * y * y);
#else
    float y = as_float(0x5f375a86 - (as_int(x) >> 1));
    float hx = 0.5f * x;
    y = y * (1.5f - hx * y * y);
    y = y * (1.5f - hx * y * y);
    return y * (1.5f - hx * y * y);
#endif
}

#endif /* CLTEX_COMMON_H */
