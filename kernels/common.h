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
 * realv, intv: CLTEX_LANES values of real and int, one per point that a work-item
 *       evaluates (OpenCL vector types, e.g. float16; scalars when CLTEX_LANES is 1, the
 *       default). Code written with them does not rely on a vectoriser: one build with
 *       CLTEX_LANES=16 processes 16 points per instruction on a 16-lane AVX-512 CPU, as
 *       hand-written SIMD does. In that form, conditions are always comparisons (a vector
 *       ?: selects on the sign bit), conversions go through CLTEX_TO_* and no OpenCL
 *       builtin is called (PoCL keeps select, vload and most math out of line).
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

#ifndef CLTEX_LANES
#define CLTEX_LANES 1
#endif
#define CLTEX_CAT_(a, b) a##b
#define CLTEX_CAT(a, b) CLTEX_CAT_(a, b)
#ifdef CLTEX_FP64
#define CLTEX_REAL_NAME double
#define CLTEX_REAL_BITS long
#else
#define CLTEX_REAL_NAME float
#define CLTEX_REAL_BITS int
#endif
#if CLTEX_LANES == 1
typedef real realv;
typedef int intv;
typedef CLTEX_REAL_BITS bitsv;
#define CLTEX_TO_INT(x) ((int)(x))
#define CLTEX_TO_UINT(x) ((uint)(x))
#define CLTEX_TO_LONG(x) ((long)(x))
#define CLTEX_TO_REAL(x) ((real)(x))
#define CLTEX_TO_DOUBLE(x) ((double)(x))
#define CLTEX_TO_BITS(x) ((CLTEX_REAL_BITS)(x))
#define CLTEX_AS_BITS(x) CLTEX_CAT(as_, CLTEX_REAL_BITS)(x)
#define CLTEX_AS_REAL(x) CLTEX_CAT(as_, CLTEX_REAL_NAME)(x)
#define CLTEX_AS_INT(x) as_int(x)
#define CLTEX_AS_UINT(x) as_uint(x)
#define CLTEX_AS_FLOAT(x) as_float(x)
#define CLTEX_AS_LONG(x) as_long(x)
#define CLTEX_AS_DOUBLE(x) as_double(x)
#else
#ifdef CLTEX_FP64
#error "CLTEX_LANES > 1 is for float32 (double programs run one point per work-item)"
#endif
typedef CLTEX_CAT(CLTEX_REAL_NAME, CLTEX_LANES) realv;
typedef CLTEX_CAT(int, CLTEX_LANES) intv;
typedef CLTEX_CAT(CLTEX_REAL_BITS, CLTEX_LANES) bitsv;
#define CLTEX_TO_INT(x) CLTEX_CAT(convert_int, CLTEX_LANES)(x)
#define CLTEX_TO_UINT(x) CLTEX_CAT(convert_uint, CLTEX_LANES)(x)
#define CLTEX_TO_LONG(x) CLTEX_CAT(convert_long, CLTEX_LANES)(x)
#define CLTEX_TO_REAL(x) CLTEX_CAT(CLTEX_CAT(convert_, CLTEX_REAL_NAME), CLTEX_LANES)(x)
#define CLTEX_TO_DOUBLE(x) CLTEX_CAT(convert_double, CLTEX_LANES)(x)
#define CLTEX_TO_BITS(x) CLTEX_CAT(CLTEX_CAT(convert_, CLTEX_REAL_BITS), CLTEX_LANES)(x)
#define CLTEX_AS_BITS(x) CLTEX_CAT(CLTEX_CAT(as_, CLTEX_REAL_BITS), CLTEX_LANES)(x)
#define CLTEX_AS_REAL(x) CLTEX_CAT(CLTEX_CAT(as_, CLTEX_REAL_NAME), CLTEX_LANES)(x)
#define CLTEX_AS_INT(x) CLTEX_CAT(as_int, CLTEX_LANES)(x)
#define CLTEX_AS_UINT(x) CLTEX_CAT(as_uint, CLTEX_LANES)(x)
#define CLTEX_AS_FLOAT(x) CLTEX_CAT(as_float, CLTEX_LANES)(x)
#define CLTEX_AS_LONG(x) CLTEX_CAT(as_long, CLTEX_LANES)(x)
#define CLTEX_AS_DOUBLE(x) CLTEX_CAT(as_double, CLTEX_LANES)(x)
#endif
/* an integer (intv) condition as a condition on the size of real's lanes, for ?: on realv
 * (a vector ?: needs a condition of the result's element size) */
#define CLTEX_RCOND(c) CLTEX_TO_BITS(c)
/* a realv constant (a vector ?: needs both results of one type) */
#define CLTEX_RV(c) ((realv)(c))
#define CLTEX_IV(c) ((intv)(c))

#define CLTEX_PI REAL_C(3.14159265358979323846)
#define CLTEX_PI_D 3.14159265358979323846

/* floor() without a call: PoCL keeps its builtin floor out of line, and one call
 * in the octave loop stops the work-group vectoriser. Values past 2^23 (2^52 in
 * double) are already whole numbers and are returned as they are. */
CLTEX_INLINE realv cltex_floor(realv x)
{
#ifdef CLTEX_FP64
    realv t = CLTEX_TO_REAL(CLTEX_TO_LONG(x));
    real big = REAL_C(4503599627370496.0);
#else
    realv t = CLTEX_TO_REAL(CLTEX_TO_INT(x));
    real big = REAL_C(8388608.0);
#endif
    t = t > x ? t - REAL_C(1.0) : t;
    return (x < big && x > -big) ? t : x;
}

/* |x| without a call (PoCL's fabs is out of line too). */
CLTEX_INLINE realv cltex_abs(realv x)
{
    return x < REAL_C(0.0) ? -x : x;
}

/* Exact product a b = *hi + *lo (Dekker 1971: Veltkamp splitting, no fma; PoCL's fma
 * is an out-of-line call that would stop vectorisation). Contraction is off here, as
 * fused operations would change the split halves. */
CLTEX_INLINE void cltex_two_prod(realv a, realv b, realv *hi, realv *lo)
{
#pragma OPENCL FP_CONTRACT OFF
#ifdef CLTEX_FP64
    const real splitter = 134217729.0;   /* 2^27 + 1 */
#else
    const real splitter = 4097.0f;       /* 2^12 + 1 */
#endif
    realv ca = splitter * a;
    realv ah = ca - (ca - a);
#if CLTEX_LANES == 1
    realv cb = splitter * b + REAL_C(0.0) * ah;   /* chained: keeps SLP from pairing a, b */
#else
    realv cb = splitter * b;
#endif
    realv bh = cb - (cb - b);
    realv al = a - ah, bl = b - bh;
    realv p = a * b;
    *hi = p;
    *lo = ((ah * bh - p) + ah * bl + al * bh) + al * bl;
}

/* sin and cos of 2 pi t, t in turns, by reduction to [-1/4, 1/4] turn and Taylor
 * series to x^13 (error < 1e-7 for float32); builtin sin in double precision. */
CLTEX_INLINE realv cltex_sin_turns(realv t)
{
#ifdef CLTEX_FP64
    return sin(2.0 * CLTEX_PI_D * t);
#else
    t -= cltex_floor(t + 0.5f);                  /* [-1/2, 1/2) */
    t = t > 0.25f ? 0.5f - t : (t < -0.25f ? -0.5f - t : t);   /* sin(pi - x) = sin x */
    realv x = 6.28318530717958647692f * t, x2 = x * x;
    return x * (1.0f + x2 * (-1.0f / 6 + x2 * (1.0f / 120 + x2 * (-1.0f / 5040
             + x2 * (1.0f / 362880 + x2 * (-1.0f / 39916800 + x2 * (1.0f / 6227020800.0f)))))));
#endif
}

CLTEX_INLINE realv cltex_cos_turns(realv t)
{
    return cltex_sin_turns(t + REAL_C(0.25));
}

/* Split base + rest = c + f, c an integer (through *c), f in [0, 1) returned; base is
 * the large part (whole numbers past 2^23 stay exact), rest a small correction. Used to
 * carry a large coordinate as lattice cell plus fraction without losing the fraction. */
CLTEX_INLINE realv cltex_split(realv base, realv rest, intv *c)
{
    realv bi = cltex_floor(base);
    realv s = (base - bi) + rest;   /* base - floor(base) is exact */
    realv k = cltex_floor(s);
    *c = CLTEX_TO_INT(bi) + CLTEX_TO_INT(k);
    return s - k;
}

/* 1 / sqrt(x), x > 0 and normal: rsqrt, native_rsqrt and 1 / sqrt are all out-of-line
 * calls in PoCL (they stop the vectoriser), so: the bit-level guess 0x5f375a86 - (bits >> 1)
 * (error < 3.5%) and three Newton steps (relative error ~1e-7). */
CLTEX_INLINE realv cltex_rsqrt(realv x)
{
#ifdef CLTEX_FP64
    /* double: guess 0x5fe6eb50c7b537a9 - (bits >> 1), four Newton steps (3.4e-2, 1.7e-3,
     * 4.5e-6, 3e-11, then rounding): a few ulps, and no call (sqrt is one) */
    realv y = CLTEX_AS_DOUBLE(0x5fe6eb50c7b537a9L - (CLTEX_AS_LONG(x) >> 1));
    realv hx = 0.5 * x;
    y = y * (1.5 - hx * y * y);
    y = y * (1.5 - hx * y * y);
    y = y * (1.5 - hx * y * y);
    return y * (1.5 - hx * y * y);
#else
    realv y = CLTEX_AS_FLOAT(0x5f375a86 - (CLTEX_AS_INT(x) >> 1));
    realv hx = 0.5f * x;
    y = y * (1.5f - hx * y * y);
    y = y * (1.5f - hx * y * y);
    return y * (1.5f - hx * y * y);
#endif
}

/* CLTEX_AFTER(a) is 0 * a (not foldable without fast-math): added to an input, it makes a
 * computation depend on a, so that LLVM's SLP pass cannot pair two isomorphic chains
 * (the x and y index chains of a fetch, one colour plane's fetch and the next) into
 * <2 x float> / <2 x i32> code, which PoCL's work-item loop vectoriser then refuses to
 * widen ("instruction return type cannot be vectorized"). As CLTEX_CHAIN in noise.cl.
 * Use few: each link serialises two chains that the core would otherwise overlap
 * (linking every x/y/z and r/g/b chain of shade made it 40% slower, measured). */
#define CLTEX_AFTER(a) (REAL_C(0.0) * (a))

#endif /* CLTEX_COMMON_H */
