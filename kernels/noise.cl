/* noise.cl: fractal sums of Improved Perlin noise, and the marble and wood patterns.
 *
 * A point q in noise space (q = frequency * x + offset) is carried as an integer
 * lattice cell c plus a fraction r in [0, 1), so that float32 keeps full precision
 * in the fraction however large |q| is. Octave i evaluates noise(L^i q):
 *   fbm         sum_i  w_i g^i noise(L^i q)
 *   turbulence  sum_i  w_i g^i |noise(L^i q)|                     (Perlin 1985)
 *   ridged      sum_i  w_i g^i (ridge_offset - |noise(L^i q)|)^2
 *   marble      (1 + sin(2 pi s q.x + a T(q))) / 2,  T the turbulence sum
 *   wood        fract(s |q.xy| + a T(q))
 * g the gain, L the lacunarity, w_i = 1 except for the last octave of a fractional
 * octave count, whose weight is the fraction (as Blender's Detail does); the amplitudes
 * come from the host's octave table, multiplied by 1 / sum of amplitudes when normalising.
 *
 * Build-time options (one cached program per combination):
 *   CLTEX_DIM=2|3, CLTEX_FRACTAL=0 fbm|1 turbulence|2 ridged, CLTEX_PATTERN=0|1 marble|2 wood,
 *   CLTEX_PERIODIC (wrap lattice cells per octave), CLTEX_FRACTIONAL_LACUNARITY,
 *   CLTEX_GRADIENT (also write d value / d x), CLTEX_FP64 (double precision),
 *   CLTEX_BAND_LIMIT (per-point octave limit from band[], see noise_at's footprint),
 *   CLTEX_HASH (the hash lattice of perlin.h instead of Perlin's table),
 *   CLTEX_LANES=1|4|8|16 (points per work-item, see common.h; float32 only),
 *   CLTEX_ENTRY with CLTEX_ENTRY_POINTS, _SPLIT, _GRID or _HEIGHT: that kernel only
 *   (runtime.py's entry_options: a first run compiles no kernel it does not launch).
 * With CLTEX_LANES > 1 the octave count is a kernel argument (one program for every count);
 * with one lane PoCL's work-item loop vectoriser needs it built in (CLTEX_OCTAVE_COUNT).
 *
 * Integer lacunarity: c_{i+1} = (L c_i + floor(L r_i)) mod M_{i+1}, r_{i+1} = fract(L r_i),
 * exact for any |q| (the lattice repeats every 256 cells, and every period P L^i).
 * Fractional lacunarity: c_i + r_i = split(L^i q) with L^i given as hi + lo and the
 * product formed exactly by fma; exact while |c_0| < 2^24.
 * The hash lattice carries cells mod 2^32 (wrapping unsigned arithmetic), so it repeats
 * every 2^32 cells; periodic noise keeps each octave's cell in [0, P L^i) instead.
 */
/* CLTEX_GRAD_CHAIN (see perlin.h) where SLP reaches cltex_perlin3_grad's corners: marble's
 * gradient (the compares of its sin, cltex_sin_turns, lead through the turbulence sum into
 * several octaves' noise), wood's with a float32 ring phase (the floor of its fract; not
 * with CLTEX_WOOD_FP64, measured), and the low octave counts where the host sets
 * CLTEX_SERIAL_CORNERS (1-3 octaves in 2D, 1 in 3D: measured, as for the value noise).
 * Elsewhere it is left off: it makes fBm's 3D gradient kernel about 35% slower. */
#if CLTEX_LANES > 1
/* explicit lanes: no vectoriser to steer */
#elif defined(CLTEX_PATTERN) && (CLTEX_PATTERN == 1 || (CLTEX_PATTERN == 2 && !defined(CLTEX_WOOD_FP64)))
#define CLTEX_GRAD_CHAIN
#elif defined(CLTEX_SERIAL_CORNERS)
#define CLTEX_GRAD_CHAIN
#endif
#include "perlin.h"

/* CLTEX_CHAIN(a) adds 0 * a (not foldable without fast-math) to make one axis depend on
 * the previous one. PoCL's SLP pass otherwise pairs the x and y computations into
 * <2 x float> code, which its work-item loop vectoriser cannot widen: measured 2.5x
 * slower (see POCL_VECTORIZER_REMARKS=1). */
#if CLTEX_LANES == 1
#define CLTEX_CHAIN(a) (REAL_C(0.0) * (a))
#else
#define CLTEX_CHAIN(a) REAL_C(0.0)
#endif

/* the lattice cell's reduction: Perlin's table repeats every 256 cells, the hash lattice
 * every 2^32 (the wrap of 32-bit arithmetic: no mask). Periodic cells are already in
 * [0, period): the table still needs them mod 256, the hash not. */
#ifdef CLTEX_HASH
#define CLTEX_CELL_MASK (-1)
#define CLTEX_CELL_WRAP REAL_C(4294967296.0)
#define CLTEX_PERIODIC_MASK (-1)
#else
#define CLTEX_CELL_MASK 255
#define CLTEX_CELL_WRAP REAL_C(256.0)
#define CLTEX_PERIODIC_MASK 255
#endif
/* c * m + k in wrapping (unsigned) 32-bit arithmetic */
#define CLTEX_MAD_WRAP(c, m, k) CLTEX_AS_INT(CLTEX_AS_UINT(c) * (uint)(m) + CLTEX_AS_UINT(k))
/* the same for the octave advance: lacunarity 2 (the usual one) as a shift, which the
 * compiler hoists out of the octave loop (a vector multiply is two micro-ops) */
#define CLTEX_LAC_WRAP(c, k) (ilac == 2 ? CLTEX_AS_INT((CLTEX_AS_UINT(c) << 1) + CLTEX_AS_UINT(k)) \
                                        : CLTEX_MAD_WRAP(c, ilac, k))


#ifndef CLTEX_DIM
#define CLTEX_DIM 3
#endif
#ifndef CLTEX_FRACTAL
#define CLTEX_FRACTAL 0
#endif
#ifndef CLTEX_PATTERN
#define CLTEX_PATTERN 0
#endif
#if CLTEX_PATTERN != 0
#undef CLTEX_FRACTAL
#define CLTEX_FRACTAL 1
#endif

/* +1 or -1 with the sign bit of x (so -1 for x = -0, where n < 0 ? -1 : 1 gives +1; the
 * derivative of |n| is undefined there and the value (sgn n = |n|) is the same). Bit
 * operations, not a compare: LLVM's SLP pass seeds on compares, and from `n < 0` it bundled
 * the 8 octaves' noise evaluations into <8 x float> code (turbulence, ridged, marble, wood),
 * or, from the compare, walked into the noise and paired two of its operands; the work-item
 * loop vectoriser then refuses the loop ("instruction return type cannot be vectorized"). */
CLTEX_INLINE realv cltex_sign_bit_one(realv x)
{
#ifdef CLTEX_FP64
    return as_double((as_long(x) & (long)0x8000000000000000UL) | 0x3ff0000000000000L);
#else
    return CLTEX_AS_FLOAT((CLTEX_AS_INT(x) & (int)0x80000000u) | 0x3f800000);
#endif
}

/* sqrt(x), x >= 0, without a call (sqrt is out of line in PoCL and stops the vectoriser:
 * "call instruction cannot be vectorized"): r = x rsqrt(x), then one Newton step
 * r + (x - r^2) / (2 r), which leaves about an ulp. sqrt(0) = 0 (r = 0 x y). */
CLTEX_INLINE realv cltex_sqrt(realv x)
{
    realv y = cltex_rsqrt(x);
    realv r = x * y;
    return r + (x - r * r) * (REAL_C(0.5) * y);
}

#ifdef CLTEX_WOOD_FP64
#if CLTEX_LANES == 1
typedef double doublev;
#else
typedef CLTEX_CAT(double, CLTEX_LANES) doublev;
#endif
/* The same in double for the float kernels' double-precision wood radius (cltex_rsqrt
 * is float there). */
CLTEX_INLINE doublev cltex_sqrt_d(doublev x)
{
    doublev y = CLTEX_AS_DOUBLE(0x5fe6eb50c7b537a9L - (CLTEX_AS_LONG(x) >> 1));
    doublev hx = 0.5 * x;
    y = y * (1.5 - hx * y * y);
    y = y * (1.5 - hx * y * y);
    y = y * (1.5 - hx * y * y);
    y = y * (1.5 - hx * y * y);
    doublev r = x * y;
    return r + (x - r * r) * (0.5 * y);
}
#endif

/* lattice cell of m (c0 + r0) mod CLTEX_CELL_WRAP and its fraction, m = hi + lo, exactly
 * (Ai is whole and the wrap a power of two, so Ai - wrap floor(Ai / wrap) is exact) */
CLTEX_INLINE intv cltex_scaled_cell(intv c0, realv r0, real hi, real lo, realv *frac)
{
    realv cf = CLTEX_TO_REAL(c0), A, B;
    cltex_two_prod(cf, CLTEX_RV(hi), &A, &B);
    realv Ai = cltex_floor(A);
    realv s = (A - Ai) + (B + cf * lo + r0 * hi);
    realv k = cltex_floor(s);
    *frac = s - k;
#ifdef CLTEX_HASH
    /* Ai mod 2^32 as an int, m in [-2^31, 2^31): exact, as Ai is whole and, past 2^31,
     * a multiple of 2^8 */
    realv m = Ai - CLTEX_CELL_WRAP * cltex_floor(Ai * (REAL_C(1.0) / CLTEX_CELL_WRAP) + REAL_C(0.5));
    return CLTEX_AS_INT(CLTEX_AS_UINT(CLTEX_TO_INT(m)) + CLTEX_AS_UINT(CLTEX_TO_INT(k)));
#else
    realv m = Ai - CLTEX_CELL_WRAP * cltex_floor(Ai * (REAL_C(1.0) / CLTEX_CELL_WRAP));
    return (CLTEX_TO_INT(m) + CLTEX_TO_INT(k)) & 255;
#endif
}

/* The two lattice indices of one axis. Periodic noise carries c in [0, period). */
#ifdef CLTEX_PERIODIC
#define CLTEX_AXIS(c, per, i0, i1)                                   \
    intv i0 = (c) & CLTEX_PERIODIC_MASK;                             \
    intv i1 = (c) + 1 == (per) ? CLTEX_IV(0) : ((c) + 1) & CLTEX_PERIODIC_MASK;
#else
#define CLTEX_AXIS(c, per, i0, i1) intv i0 = (c) & CLTEX_CELL_MASK; \
    intv i1 = CLTEX_AS_INT(CLTEX_AS_UINT(i0) + 1u) & CLTEX_CELL_MASK;
#endif

/* c mod m for m > 0 without integer division (which does not vectorise); exact for
 * |c| < 2^24, which the host checks for periodic noise. link: a CLTEX_CHAIN (zero) that
 * makes this axis wait for the previous one (see cltex_fractal). */
CLTEX_INLINE intv cltex_mod(intv c, int m, real link)
{
    intv q = CLTEX_TO_INT(cltex_floor(CLTEX_TO_REAL(c) / (real)m + link));
    intv r = c - q * m;
    r += r < 0 ? CLTEX_IV(m) : CLTEX_IV(0);
    return r >= m ? r - m : r;
}

/* One octave's noise at lattice cell c (already reduced), fraction r; gradient through d*. */
CLTEX_INLINE realv cltex_octave_noise(CLTEX_LATTICE_PARAMS, intv cx, intv cy, intv cz,
                                      realv rx, realv ry, realv rz, int px, int py, int pz,
                                      realv *dx, realv *dy, realv *dz)
{
    CLTEX_AXIS(cx, px, X0, X1)
    CLTEX_AXIS(cy, py, Y0, Y1)
#if CLTEX_DIM == 2
    intv Z0 = 0, Z1 = 0;
    rz = CLTEX_RV(REAL_C(0.0));
#else
    CLTEX_AXIS(cz, pz, Z0, Z1)
#endif
#ifdef CLTEX_GRADIENT
    return cltex_perlin3_grad(CLTEX_LATTICE_ARGS, X0, X1, Y0, Y1, Z0, Z1, rx, ry, rz, dx, dy, dz);
#else
    *dx = *dy = *dz = CLTEX_RV(REAL_C(0.0));
#if CLTEX_DIM == 2
    return cltex_perlin2(CLTEX_LATTICE_ARGS, X0, X1, Y0, Y1, rx, ry);
#else
    return cltex_perlin3(CLTEX_LATTICE_ARGS, X0, X1, Y0, Y1, Z0, Z1, rx, ry, rz);
#endif
#endif
}

/* Integer lacunarity: advance one axis to the next octave, c <- (L c + floor(L r)) & mask.
 * Periodic: c < P_i and floor(L r) < L give L c + k < P_i L = P_(i+1), so no reduction is
 * needed until the period is a multiple of 256, from where on c is carried mod 256. */
/* r L >= 0 and below L, so its floor is its truncation */
#ifdef CLTEX_PERIODIC
#define CLTEX_ADVANCE(c, r, mask) { realv s_ = (r) * lac; intv k_ = CLTEX_TO_INT(s_);     \
    (r) = s_ - CLTEX_TO_REAL(k_); (c) = ((c) * ilac + k_) & (mask); }
#else
#define CLTEX_ADVANCE(c, r, mask) { realv s_ = (r) * lac; intv k_ = CLTEX_TO_INT(s_);     \
    (r) = s_ - CLTEX_TO_REAL(k_); (c) = CLTEX_LAC_WRAP(c, k_) & CLTEX_CELL_MASK; }
#endif

/* The fractal sum at q = c + r; returns the value, writes d/dq through d*.
 * itab: per octave i, ints 8i..8i+2 = period_i per axis, 8i+4..8i+6 = mask_i (255 once
 *       period_i is a multiple of 256, else -1).
 * otab: per octave i, reals 4i..4i+3 = (hi_i, lo_i) of L^i (for fractional lacunarity),
 *       the amplitude a_i = norm g^i w_i (formed in float64 on the host, so no float32
 *       overflow of g^i), and L^i (the chain-rule factor of the gradient). */
CLTEX_INLINE realv cltex_fractal(CLTEX_LATTICE_PARAMS, __constant const int *itab,
                                 __constant const real *otab, intv cx, intv cy, intv cz,
                                 realv rx, realv ry, realv rz, int count, int ilac, real lac,
                                 real ridge_offset, realv limit, real octave_mean,
                                 realv *dx, realv *dy, realv *dz)
{
    realv sum = CLTEX_RV(REAL_C(0.0));
    realv sx = sum, sy = sum, sz = sum;
    int px = 256, py = 256, pz = 256;
#ifndef CLTEX_FRACTIONAL_LACUNARITY
#ifdef CLTEX_PERIODIC
    /* chained: otherwise SLP pairs the axes (their periods are adjacent in itab) into
     * <2 x i32> code */
    cx = cltex_mod(cx, itab[0], REAL_C(0.0));
    cy = cltex_mod(cy, itab[1], CLTEX_CHAIN((real)cx));
    cz = cltex_mod(cz, itab[2], CLTEX_CHAIN((real)cy));
#else
    cx &= CLTEX_CELL_MASK;
    cy &= CLTEX_CELL_MASK;
    cz &= CLTEX_CELL_MASK;
#endif
#endif
    intv ix = cx, iy = cy, iz = cz;
    realv fx = rx, fy = ry, fz = rz;
    /* CLTEX_OCTAVE_COUNT is the count as a build-time constant: the loop then unrolls
     * fully, and the work-item loop that PoCL wraps around it is innermost and vectorises. */
#if defined(CLTEX_OCTAVE_COUNT) && CLTEX_LANES == 1
    count = CLTEX_OCTAVE_COUNT;
#pragma unroll
#endif
    for (int i = 0; i < count; ++i) {
#ifdef CLTEX_PERIODIC
        px = itab[8 * i];
        py = itab[8 * i + 1];
        pz = itab[8 * i + 2];
#endif
#ifdef CLTEX_FRACTIONAL_LACUNARITY
        real hi = otab[4 * i], lo = otab[4 * i + 1];
        ix = cltex_scaled_cell(cx, rx, hi, lo, &fx);
        iy = cltex_scaled_cell(cy, ry, hi, lo, &fy);
#if CLTEX_DIM == 3
        iz = cltex_scaled_cell(cz, rz, hi, lo, &fz);
#endif
#endif
        realv gx, gy, gz;
        realv n = cltex_octave_noise(CLTEX_LATTICE_ARGS, ix, iy, iz, fx, fy, fz, px, py, pz,
                                     &gx, &gy, &gz);
        realv weight = CLTEX_RV(otab[4 * i + 2]);
        real scale = otab[4 * i + 3];
#ifdef CLTEX_BAND_LIMIT
        /* per-point band limit: octave i fades out as limit - i goes from 1 to 0, and the
         * faded part contributes the octave's mean instead (0 for fbm), so the pixel keeps
         * its average value rather than aliasing or darkening */
        realv keep = limit - (real)i;
        keep = keep < REAL_C(0.0) ? CLTEX_RV(REAL_C(0.0)) : (keep > REAL_C(1.0) ? CLTEX_RV(REAL_C(1.0)) : keep);
        sum += (weight - weight * keep) * octave_mean;
        weight *= keep;
#endif
#if CLTEX_FRACTAL == 0
        sum += weight * n;
        realv dw = weight * scale;
#elif CLTEX_FRACTAL == 1
        realv sgn = cltex_sign_bit_one(n);
        sum += (weight * sgn) * n;
        realv dw = sgn * weight * scale;
#else
        realv sgn = cltex_sign_bit_one(n);
        realv ridge = ridge_offset - sgn * n;
        sum += weight * ridge * ridge;
        realv dw = REAL_C(-2.0) * weight * scale * ridge * sgn;
#endif
#ifdef CLTEX_GRADIENT
        sx += dw * gx;
        sy += dw * gy;
        sz += dw * gz;
#else
        (void)dw;   /* no gradient: the zero terms are not left to fold (0 x inf is NaN) */
#endif
#ifndef CLTEX_FRACTIONAL_LACUNARITY
        CLTEX_ADVANCE(ix, fx, itab[8 * i + 12])
        fy += CLTEX_CHAIN(fx);
        CLTEX_ADVANCE(iy, fy, itab[8 * i + 13])
#if CLTEX_DIM == 3
        fz += CLTEX_CHAIN(fy);
        CLTEX_ADVANCE(iz, fz, itab[8 * i + 14])
#endif
#endif
    }
    *dx = sx;
    *dy = sy;
    *dz = sz;
    return sum;
}

/* The value (and gradient d/dq) of the configured pattern at q = c + r (c unreduced). */
CLTEX_INLINE realv cltex_pattern(CLTEX_LATTICE_PARAMS, __constant const int *itab,
                                 __constant const real *otab, intv cx, intv cy, intv cz,
                                 realv rx, realv ry, realv rz, int count, int ilac, real lac,
                                 real ridge_offset, realv limit, real octave_mean,
                                 real pattern_hi, real pattern_lo, real distortion,
                                 realv *dx, realv *dy, realv *dz)
{
    realv value = cltex_fractal(CLTEX_LATTICE_ARGS, itab, otab, cx, cy, cz, rx, ry, rz, count,
                                ilac, lac, ridge_offset, limit, octave_mean, dx, dy, dz);
#if CLTEX_PATTERN == 1
    realv phase;
    /* chained to the turbulence value: otherwise SLP pairs this split with the grid's split
     * of the y coordinate (noise_grid) into <2 x float> code */
    (void)cltex_scaled_cell(cx, rx + CLTEX_CHAIN(value), pattern_hi, pattern_lo, &phase);
    realv turns = phase + distortion * value * REAL_C(0.15915494309189533577);  /* / 2 pi */
    realv sin_t = cltex_sin_turns(turns);
    /* cos chained to sin: SLP pairs the two otherwise-independent series (gradient only) */
    realv half_cos = REAL_C(0.5) * cltex_cos_turns(turns + CLTEX_CHAIN(sin_t));
    *dx = half_cos * (REAL_C(2.0) * CLTEX_PI * (pattern_hi + pattern_lo) + distortion * *dx);
    *dy = half_cos * distortion * *dy;
    *dz = half_cos * distortion * *dz;
    value = REAL_C(0.5) + REAL_C(0.5) * sin_t;
    value = value < REAL_C(0.0) ? CLTEX_RV(REAL_C(0.0))
          : (value > REAL_C(1.0) ? CLTEX_RV(REAL_C(1.0)) : value);
#elif CLTEX_PATTERN == 2
    real rings = pattern_hi + pattern_lo;
#ifdef CLTEX_WOOD_FP64
    /* measured: a float32 radius puts the ring phase off by 3e-4 at |q| = 1e4 */
    doublev qx = CLTEX_TO_DOUBLE(cx) + CLTEX_TO_DOUBLE(rx);
    doublev qy = CLTEX_TO_DOUBLE(cy) + CLTEX_TO_DOUBLE(ry);
    doublev rho = cltex_sqrt_d(qx * qx + qy * qy);
    doublev t = (double)pattern_hi * rho + (double)pattern_lo * rho
              + CLTEX_TO_DOUBLE(distortion * value);
    doublev whole = CLTEX_TO_DOUBLE(CLTEX_TO_LONG(t));
    value = CLTEX_TO_REAL(t - (whole > t ? whole - 1.0 : whole));
    realv inv = CLTEX_TO_REAL(rho > 0 ? rings / rho : (doublev)(0.0));
#else
    realv qx = CLTEX_TO_REAL(cx) + rx, qy = CLTEX_TO_REAL(cy) + ry;
    realv rho = cltex_sqrt(qx * qx + qy * qy);
    realv t = rings * rho + distortion * value;
    value = t - cltex_floor(t);
    realv inv = rho > 0 ? rings / rho : CLTEX_RV(REAL_C(0.0));
#endif
    *dx = CLTEX_TO_REAL(qx) * inv + distortion * *dx;
    *dy = CLTEX_TO_REAL(qy) * inv + distortion * *dy;
    *dz = distortion * *dz;
#endif
    return value;
}

#define CLTEX_NOISE_PARAMS                                                              \
    __constant const int *perm, int seed, __constant const int *itab,                   \
    __constant const real *otab, int count, int ilac, real lac, real ridge_offset,      \
    real octave_mean, real pattern_hi, real pattern_lo, real distortion, real grad_scale, \
    __global const real *band, __global real *out, __global real *grad

#define CLTEX_NOISE_ARGS perm, seed, itab, otab, count, ilac, lac, ridge_offset, octave_mean, \
    pattern_hi, pattern_lo, distortion, grad_scale, band, out, grad

/* Lanes: work-item w evaluates points base = CLTEX_LANES w ... base + CLTEX_LANES - 1 of n
 * (n need not be a multiple: the last block reads point n - 1 for its missing lanes and
 * writes only the points that exist). cltex_load reads component k of those points from an
 * array of n rows of `stride` reals; cltex_store writes one row component. */
#if CLTEX_LANES == 1
#define CLTEX_IOTA 0
CLTEX_INLINE realv cltex_load(__global const real *a, int stride, int k, int base, int n)
{
    return a[stride * base + k];
}
CLTEX_INLINE void cltex_store(__global real *a, int stride, int k, int base, int n, realv v)
{
    a[stride * base + k] = v;
}
#else
#if CLTEX_LANES == 4
#define CLTEX_IOTA ((intv)(0, 1, 2, 3))
#elif CLTEX_LANES == 8
#define CLTEX_IOTA ((intv)(0, 1, 2, 3, 4, 5, 6, 7))
#else
#define CLTEX_IOTA ((intv)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15))
#endif
typedef union { realv v; real s[CLTEX_LANES]; } cltex_lanes;
/* realv at any real-aligned address (a row of a grid starts anywhere) */
typedef realv __attribute__((aligned(4))) cltex_realv_u;
CLTEX_INLINE realv cltex_load(__global const real *a, int stride, int k, int base, int n)
{
    cltex_lanes u;
    if (base + CLTEX_LANES <= n) {
        if (stride == 1)     /* a whole block of a plain array: one vector load */
            return *(__global const cltex_realv_u *)(a + base);
        a += stride * base + k;
#pragma unroll
        for (int i = 0; i < CLTEX_LANES; ++i)
            u.s[i] = a[stride * i];
        return u.v;
    }
#pragma unroll
    for (int i = 0; i < CLTEX_LANES; ++i) {
        int j = base + i < n ? base + i : n - 1;
        u.s[i] = a[stride * j + k];
    }
    return u.v;
}
CLTEX_INLINE void cltex_store(__global real *a, int stride, int k, int base, int n, realv v)
{
    if (stride == 1 && base + CLTEX_LANES <= n) {
        *(__global cltex_realv_u *)(a + base) = v;
        return;
    }
    cltex_lanes u;
    u.v = v;
    if (base + CLTEX_LANES <= n) {
#pragma unroll
        for (int i = 0; i < CLTEX_LANES; ++i)
            a[stride * (base + i) + k] = u.s[i];
    } else {
        for (int i = 0; i < n - base; ++i)
            a[stride * (base + i) + k] = u.s[i];
    }
}
#endif

/* The CLTEX_DIM coordinates of points base.. of n from an (n, CLTEX_DIM) array: with 16
 * lanes and a whole block, CLTEX_DIM vector loads and a deinterleave (shuffles), not
 * 16 CLTEX_DIM scalar loads. */
CLTEX_INLINE void cltex_load_points(__global const real *a, int base, int n,
                                    realv *x, realv *y, realv *z)
{
#if CLTEX_LANES == 16
    if (base + 16 <= n) {
        __global const cltex_realv_u *v = (__global const cltex_realv_u *)(a + CLTEX_DIM * base);
        realv p = v[0], q = v[1];
#if CLTEX_DIM == 3
        realv r = v[2];
        *x = (realv)(p.s0369, p.scf, q.s258b, q.se, r.s147a, r.sd);
        *y = (realv)(p.s147a, p.sd, q.s0369, q.scf, r.s258b, r.se);
        *z = (realv)(p.s258b, p.se, q.s147a, q.sd, r.s0369, r.scf);
#else
        *x = (realv)(p.s02468ace, q.s02468ace);
        *y = (realv)(p.s13579bdf, q.s13579bdf);
#endif
        return;
    }
#endif
    *x = cltex_load(a, CLTEX_DIM, 0, base, n);
    *y = cltex_load(a, CLTEX_DIM, 1, base, n);
#if CLTEX_DIM == 3
    *z = cltex_load(a, CLTEX_DIM, 2, base, n);
#endif
}

/* Evaluate and write points base.. of n at out[out_base + lane], grad[CLTEX_DIM (...)]. */
CLTEX_INLINE void cltex_emit(int base, int n, int out_base, intv cx, intv cy, intv cz,
                             realv rx, realv ry, realv rz, CLTEX_NOISE_PARAMS)
{
    realv dx, dy, dz;
#ifdef CLTEX_BAND_LIMIT
    realv limit = cltex_load(band, 1, 0, base, n);   /* octaves this point's pixel can show */
#else
    realv limit = CLTEX_RV(REAL_C(64.0));
#endif
    realv value = cltex_pattern(perm, seed, itab, otab, cx, cy, cz, rx, ry, rz, count, ilac,
                                lac, ridge_offset, limit, octave_mean, pattern_hi, pattern_lo,
                                distortion, &dx, &dy, &dz);
    cltex_store(out + out_base, 1, 0, base, n, value);
#ifdef CLTEX_GRADIENT
    __global real *g = grad + CLTEX_DIM * out_base;
    cltex_store(g, CLTEX_DIM, 0, base, n, dx * grad_scale);
    cltex_store(g, CLTEX_DIM, 1, base, n, dy * grad_scale);
#if CLTEX_DIM == 3
    cltex_store(g, CLTEX_DIM, 2, base, n, dz * grad_scale);
#endif
#endif
}

/* Noise-space split of x f + o on one axis: f = f_hi + f_lo, o = o_cell + o_frac. */
CLTEX_INLINE realv cltex_affine_split(realv x, real f_hi, real f_lo, int o_cell, real o_frac,
                                      intv *c)
{
    realv A, B;
    cltex_two_prod(x, CLTEX_RV(f_hi), &A, &B);
    realv r = cltex_split(A, B + x * f_lo + o_frac, c);
    *c += o_cell;
    return r;
}

#if CLTEX_LANES > 1
/* 1 where every lane of `ok` is true (-1), else 0: a work-item's input check (bad[]). */
CLTEX_INLINE int cltex_all_lanes(intv ok)
{
    union { intv v; int s[CLTEX_LANES]; } u;
    u.v = ok;
    int all = -1;
#pragma unroll
    for (int i = 0; i < CLTEX_LANES; ++i)
        all &= u.s[i];
    return all != 0;
}
#endif

/* out[i] = pattern(frequency * points[i] + offset); points is (n, CLTEX_DIM) in real,
 * offset = oc + of per axis.
 * With lanes, work-item w also writes bad[w] = 1 where a coordinate of its points is not
 * within (-reach, reach) (NaN and infinities included), 0 elsewhere: the host's input
 * check, for free (the host then finds the culprit itself). Table lookups are masked and
 * the hash reads no memory, so such a point is harmless here.
 * No bounds check with one lane: the host launches exactly n work items (ceil(n / lanes)). */
#if !defined(CLTEX_ENTRY) || defined(CLTEX_ENTRY_POINTS)
__kernel void noise_points(__global const real *points, int n, real f_hi, real f_lo,
                           int ocx, int ocy, int ocz, real ofx, real ofy, real ofz,
                           real reach, __global int *bad, CLTEX_NOISE_PARAMS)
{
    int base = CLTEX_LANES * get_global_id(0);
    intv cx, cy, cz = 0;
    realv px, py, pz, rx, ry, rz = CLTEX_RV(REAL_C(0.0));
    cltex_load_points(points, base, n, &px, &py, &pz);
#if CLTEX_LANES > 1
    {
        intv ok = cltex_abs(px) < reach && cltex_abs(py) < reach;
#if CLTEX_DIM == 3
        ok = ok && cltex_abs(pz) < reach;
#endif
        bad[get_global_id(0)] = !cltex_all_lanes(ok);
    }
#endif
#if CLTEX_LANES > 1
    if (f_hi == REAL_C(1.0) && f_lo == REAL_C(0.0)) {
        /* frequency 1 (the default): x f is x, exactly, so the split needs no two-product
         * (the same values: B = 0 and x f_lo = 0 for every finite x). Only the split is
         * branched: one inlined copy of the octave loop (compile time) */
        rx = cltex_split(px, CLTEX_RV(ofx), &cx);
        ry = cltex_split(py, CLTEX_RV(ofy), &cy);
        cx += ocx;
        cy += ocy;
#if CLTEX_DIM == 3
        rz = cltex_split(pz, CLTEX_RV(ofz), &cz);
        cz += ocz;
#endif
    } else
#endif
    {
        rx = cltex_affine_split(px, f_hi, f_lo, ocx, ofx, &cx);
        ry = cltex_affine_split(py, f_hi, f_lo, ocy, ofy + CLTEX_CHAIN(rx), &cy);
#if CLTEX_DIM == 3
        rz = cltex_affine_split(pz, f_hi, f_lo, ocz, ofz + CLTEX_CHAIN(ry), &cz);
#endif
    }
    cltex_emit(base, n, 0, cx, cy, cz, rx, ry, rz, CLTEX_NOISE_ARGS);
}
#endif

/* Points already split on the host (float64 input): q = cells[i] + fracs[i]. */
#if defined(CLTEX_GRADIENT) && CLTEX_DIM == 3 && CLTEX_LANES > 1
#if !defined(CLTEX_ENTRY) || defined(CLTEX_ENTRY_HEIGHT)
/* A solid noise height on a device G-buffer g (gbuffer_device.cl's planes after `pad`:
 * 0-2 position, 6-8 p_u, 9-11 p_v, 15 mask) of npix pixels, what the bump kernels read
 * (bump.height_planes): at hit pixels (mask > 1/2) h = pattern(frequency (scale p) +
 * offset), d_u = scale grad . p_u, d_v = scale grad . p_v (grad including the frequency:
 * bump_height.NoiseHeight.evaluate's values, the products in real), 0 elsewhere; three
 * planes of npix after `pad` in out. The points are split as noise_points splits them
 * (scale p is the float32 product the host forms). bad[w] = 1 where work-item w has a hit
 * point out of reach or a result that is not finite (the host then takes evaluate's
 * path, which names it). No bounds check: ceil(npix / CLTEX_LANES) work-items. */
__kernel void noise_height(__global const real *g, int pad, int npix, real scale,
                           real f_hi, real f_lo, int ocx, int ocy, int ocz,
                           real ofx, real ofy, real ofz, real reach, __global int *bad,
                           CLTEX_NOISE_PARAMS)
{
    int base = CLTEX_LANES * get_global_id(0);
    g += pad;
    realv px = cltex_load(g, 1, 0, base, npix) * scale;
    realv py = cltex_load(g + npix, 1, 0, base, npix) * scale;
    realv pz = cltex_load(g + 2 * npix, 1, 0, base, npix) * scale;
    intv hit = cltex_load(g + 15 * npix, 1, 0, base, npix) > REAL_C(0.5);
    intv cx, cy, cz;
    realv rx = cltex_affine_split(px, f_hi, f_lo, ocx, ofx, &cx);
    realv ry = cltex_affine_split(py, f_hi, f_lo, ocy, ofy + CLTEX_CHAIN(rx), &cy);
    realv rz = cltex_affine_split(pz, f_hi, f_lo, ocz, ofz + CLTEX_CHAIN(ry), &cz);
    realv dx, dy, dz;
    realv value = cltex_pattern(perm, seed, itab, otab, cx, cy, cz, rx, ry, rz, count, ilac,
                                lac, ridge_offset, CLTEX_RV(REAL_C(64.0)), octave_mean,
                                pattern_hi, pattern_lo, distortion, &dx, &dy, &dz);
    realv s = CLTEX_RV(grad_scale * scale);
    dx *= s;
    dy *= s;
    dz *= s;
    realv du = dx * cltex_load(g + 6 * npix, 1, 0, base, npix)
             + dy * cltex_load(g + 7 * npix, 1, 0, base, npix)
             + dz * cltex_load(g + 8 * npix, 1, 0, base, npix);
    realv dv = dx * cltex_load(g + 9 * npix, 1, 0, base, npix)
             + dy * cltex_load(g + 10 * npix, 1, 0, base, npix)
             + dz * cltex_load(g + 11 * npix, 1, 0, base, npix);
    realv zero = CLTEX_RV(REAL_C(0.0));
    value = hit ? value : zero;
    du = hit ? du : zero;
    dv = hit ? dv : zero;
    {
        intv ok = (cltex_abs(px) < reach && cltex_abs(py) < reach && cltex_abs(pz) < reach) || !hit;
        ok = ok && value - value == zero && du - du == zero && dv - dv == zero;
        bad[get_global_id(0)] = !cltex_all_lanes(ok);
    }
    out += pad;
    cltex_store(out, 1, 0, base, npix, value);
    cltex_store(out + npix, 1, 0, base, npix, du);
    cltex_store(out + 2 * npix, 1, 0, base, npix, dv);
}
#endif
#endif

#if !defined(CLTEX_ENTRY) || defined(CLTEX_ENTRY_SPLIT)
__kernel void noise_points_split(__global const int *cells, __global const real *fracs, int n,
                                 CLTEX_NOISE_PARAMS)
{
    int base = CLTEX_LANES * get_global_id(0);
    realv rx = cltex_load(fracs, CLTEX_DIM, 0, base, n);
    realv ry = cltex_load(fracs, CLTEX_DIM, 1, base, n) + CLTEX_CHAIN(rx);
    realv rz = CLTEX_RV(REAL_C(0.0));
#if CLTEX_LANES == 1
    intv cx = cells[CLTEX_DIM * base], cy = cells[CLTEX_DIM * base + 1], cz = 0;
#if CLTEX_DIM == 3
    cz = cells[CLTEX_DIM * base + 2];
#endif
#else
    intv cx, cy, cz = 0;
    {
        union { intv v; int s[CLTEX_LANES]; } ux, uy, uz;
#pragma unroll
        for (int i = 0; i < CLTEX_LANES; ++i) {
            int j = base + i < n ? base + i : n - 1;
            ux.s[i] = cells[CLTEX_DIM * j];
            uy.s[i] = cells[CLTEX_DIM * j + 1];
#if CLTEX_DIM == 3
            uz.s[i] = cells[CLTEX_DIM * j + 2];
#endif
        }
        cx = ux.v;
        cy = uy.v;
#if CLTEX_DIM == 3
        cz = uz.v;
#endif
    }
#endif
#if CLTEX_DIM == 3
    rz = cltex_load(fracs, CLTEX_DIM, 2, base, n) + CLTEX_CHAIN(ry);
#endif
    cltex_emit(base, n, 0, cx, cy, cz, rx, ry, rz, CLTEX_NOISE_ARGS);
}
#endif

/* Image of width x height pixels, row 0 on top: pixel (i, j) samples
 * q = origin + j s_x + i s_y, origin = oc + of (pixel (0, 0)'s centre). Scalar arguments,
 * not float4, for the same reason as CLTEX_CHAIN. Work-item (w, i) computes pixels
 * j = CLTEX_LANES w + lane of row i.
 * No bounds check with one lane: the host launches exactly width x height work items. */
#if !defined(CLTEX_ENTRY) || defined(CLTEX_ENTRY_GRID)
__kernel void noise_grid(int width, int height, int ocx, int ocy, int ocz,
                         real ofx, real ofy, real ofz, real sxx, real sxy, real sxz,
                         real syx, real syy, real syz, CLTEX_NOISE_PARAMS)
{
    int j0 = CLTEX_LANES * get_global_id(0);
    int i = get_global_id(1);
    realv fj = CLTEX_TO_REAL(j0 + CLTEX_IOTA);
    real fi = (real)i;
    intv cx, cy, cz = 0;
    realv rx = cltex_split(ofx + fj * sxx, CLTEX_RV(fi * syx), &cx);
    realv ry = cltex_split(ofy + fj * sxy, CLTEX_RV(fi * syy + CLTEX_CHAIN(rx)), &cy);
    realv rz = CLTEX_RV(REAL_C(0.0));
#if CLTEX_DIM == 3
    rz = cltex_split(ofz + fj * sxz, CLTEX_RV(fi * syz + CLTEX_CHAIN(ry)), &cz);
#endif
    cltex_emit(j0, width, i * width, cx + ocx, cy + ocy, cz + ocz, rx, ry, rz,
               CLTEX_NOISE_ARGS);
}
#endif
