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
 *   CLTEX_BAND_LIMIT (per-point octave limit from band[], see noise_at's footprint).
 *
 * Integer lacunarity: c_{i+1} = (L c_i + floor(L r_i)) mod M_{i+1}, r_{i+1} = fract(L r_i),
 * exact for any |q| (the lattice repeats every 256 cells, and every period P L^i).
 * Fractional lacunarity: c_i + r_i = split(L^i q) with L^i given as hi + lo and the
 * product formed exactly by fma; exact while |c_0| < 2^24.
 */
/* CLTEX_GRAD_CHAIN (see perlin.h) where SLP reaches cltex_perlin3_grad's corners: marble's
 * gradient (the compares of its sin, cltex_sin_turns, lead through the turbulence sum into
 * several octaves' noise), wood's with a float32 ring phase (the floor of its fract; not
 * with CLTEX_WOOD_FP64, measured), and the low octave counts where the host sets
 * CLTEX_SERIAL_CORNERS (1-3 octaves in 2D, 1 in 3D: measured, as for the value noise).
 * Elsewhere it is left off: it makes fBm's 3D gradient kernel about 35% slower. */
#if defined(CLTEX_PATTERN) && (CLTEX_PATTERN == 1 || (CLTEX_PATTERN == 2 && !defined(CLTEX_WOOD_FP64)))
#define CLTEX_GRAD_CHAIN
#elif defined(CLTEX_SERIAL_CORNERS)
#define CLTEX_GRAD_CHAIN
#endif
#include "perlin.h"

/* CLTEX_CHAIN(a) adds 0 * a (not foldable without fast-math) to make one axis depend on
 * the previous one. PoCL's SLP pass otherwise pairs the x and y computations into
 * <2 x float> code, which its work-item loop vectoriser cannot widen: measured 2.5x
 * slower (see POCL_VECTORIZER_REMARKS=1). */
#define CLTEX_CHAIN(a) (REAL_C(0.0) * (a))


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
CLTEX_INLINE real cltex_sign_bit_one(real x)
{
#ifdef CLTEX_FP64
    return as_double((as_long(x) & (long)0x8000000000000000UL) | 0x3ff0000000000000L);
#else
    return as_float((as_int(x) & (int)0x80000000u) | 0x3f800000);
#endif
}

/* sqrt(x), x >= 0, without a call (sqrt is out of line in PoCL and stops the vectoriser:
 * "call instruction cannot be vectorized"): r = x rsqrt(x), then one Newton step
 * r + (x - r^2) / (2 r), which leaves about an ulp. sqrt(0) = 0 (r = 0 x y). */
CLTEX_INLINE real cltex_sqrt(real x)
{
    real y = cltex_rsqrt(x);
    real r = x * y;
    return r + (x - r * r) * (REAL_C(0.5) * y);
}

#ifdef CLTEX_WOOD_FP64
/* The same in double for the float kernels' double-precision wood radius (cltex_rsqrt
 * is float there). */
CLTEX_INLINE double cltex_sqrt_d(double x)
{
    double y = as_double(0x5fe6eb50c7b537a9L - (as_long(x) >> 1));
    double hx = 0.5 * x;
    y = y * (1.5 - hx * y * y);
    y = y * (1.5 - hx * y * y);
    y = y * (1.5 - hx * y * y);
    y = y * (1.5 - hx * y * y);
    double r = x * y;
    return r + (x - r * r) * (0.5 * y);
}
#endif

/* lattice cell of m (c0 + r0) mod 256 and its fraction, m = hi + lo, exactly */
CLTEX_INLINE int cltex_scaled_cell(int c0, real r0, real hi, real lo, real *frac)
{
    real cf = (real)c0, A, B;
    cltex_two_prod(cf, hi, &A, &B);
    real Ai = cltex_floor(A);
    real s = (A - Ai) + (B + cf * lo + r0 * hi);
    real k = cltex_floor(s);
    *frac = s - k;
    real m = Ai - REAL_C(256.0) * cltex_floor(Ai * REAL_C(0.00390625));
    return ((int)m + (int)k) & 255;
}

/* The two lattice indices of one axis. Periodic noise carries c in [0, period). */
#ifdef CLTEX_PERIODIC
#define CLTEX_AXIS(c, per, i0, i1)                                   \
    int i0 = (c) & 255;                                              \
    int i1 = (c) + 1 == (per) ? 0 : ((c) + 1) & 255;
#else
#define CLTEX_AXIS(c, per, i0, i1) int i0 = (c) & 255; int i1 = (i0 + 1) & 255;
#endif

/* c mod m for m > 0 without integer division (which does not vectorise); exact for
 * |c| < 2^24, which the host checks for periodic noise. link: a CLTEX_CHAIN (zero) that
 * makes this axis wait for the previous one (see cltex_fractal). */
CLTEX_INLINE int cltex_mod(int c, int m, real link)
{
    int q = (int)cltex_floor((real)c / (real)m + link);
    int r = c - q * m;
    r += r < 0 ? m : 0;
    return r >= m ? r - m : r;
}

/* One octave's noise at lattice cell c (already reduced), fraction r; gradient through d*. */
CLTEX_INLINE real cltex_octave_noise(__constant const int *perm, int cx, int cy, int cz,
                                     real rx, real ry, real rz, int px, int py, int pz,
                                     real *dx, real *dy, real *dz)
{
    CLTEX_AXIS(cx, px, X0, X1)
    CLTEX_AXIS(cy, py, Y0, Y1)
#if CLTEX_DIM == 2
    int Z0 = 0, Z1 = 0;
    rz = REAL_C(0.0);
#else
    CLTEX_AXIS(cz, pz, Z0, Z1)
#endif
#ifdef CLTEX_GRADIENT
    return cltex_perlin3_grad(perm, X0, X1, Y0, Y1, Z0, Z1, rx, ry, rz, dx, dy, dz);
#else
    *dx = *dy = *dz = REAL_C(0.0);
#if CLTEX_DIM == 2
    return cltex_perlin2(perm, X0, X1, Y0, Y1, rx, ry);
#else
    return cltex_perlin3(perm, X0, X1, Y0, Y1, Z0, Z1, rx, ry, rz);
#endif
#endif
}

/* Integer lacunarity: advance one axis to the next octave, c <- (L c + floor(L r)) & mask.
 * Periodic: c < P_i and floor(L r) < L give L c + k < P_i L = P_(i+1), so no reduction is
 * needed until the period is a multiple of 256, from where on c is carried mod 256. */
#ifdef CLTEX_PERIODIC
#define CLTEX_ADVANCE(c, r, mask) { real s_ = (r) * lac; real k_ = cltex_floor(s_); \
    (r) = s_ - k_; (c) = ((c) * ilac + (int)k_) & (mask); }
#else
#define CLTEX_ADVANCE(c, r, mask) { real s_ = (r) * lac; real k_ = cltex_floor(s_); \
    (r) = s_ - k_; (c) = ((c) * ilac + (int)k_) & 255; }
#endif

/* The fractal sum at q = c + r; returns the value, writes d/dq through d*.
 * itab: per octave i, ints 8i..8i+2 = period_i per axis, 8i+4..8i+6 = mask_i (255 once
 *       period_i is a multiple of 256, else -1).
 * otab: per octave i, reals 4i..4i+3 = (hi_i, lo_i) of L^i (for fractional lacunarity),
 *       the amplitude a_i = norm g^i w_i (formed in float64 on the host, so no float32
 *       overflow of g^i), and L^i (the chain-rule factor of the gradient). */
CLTEX_INLINE real cltex_fractal(__constant const int *perm, __constant const int *itab,
                                __constant const real *otab, int cx, int cy, int cz,
                                real rx, real ry, real rz, int count, int ilac, real lac,
                                real ridge_offset, real limit, real octave_mean,
                                real *dx, real *dy, real *dz)
{
    real sum = REAL_C(0.0);
    real sx = REAL_C(0.0), sy = REAL_C(0.0), sz = REAL_C(0.0);
    int px = 256, py = 256, pz = 256;
#ifndef CLTEX_FRACTIONAL_LACUNARITY
#ifdef CLTEX_PERIODIC
    /* chained: otherwise SLP pairs the axes (their periods are adjacent in itab) into
     * <2 x i32> code */
    cx = cltex_mod(cx, itab[0], REAL_C(0.0));
    cy = cltex_mod(cy, itab[1], CLTEX_CHAIN((real)cx));
    cz = cltex_mod(cz, itab[2], CLTEX_CHAIN((real)cy));
#else
    cx &= 255;
    cy &= 255;
    cz &= 255;
#endif
#endif
    int ix = cx, iy = cy, iz = cz;
    real fx = rx, fy = ry, fz = rz;
    /* CLTEX_OCTAVE_COUNT is the count as a build-time constant: the loop then unrolls
     * fully, and the work-item loop that PoCL wraps around it is innermost and vectorises. */
#ifdef CLTEX_OCTAVE_COUNT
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
        real gx, gy, gz;
        real n = cltex_octave_noise(perm, ix, iy, iz, fx, fy, fz, px, py, pz, &gx, &gy, &gz);
        real weight = otab[4 * i + 2];
        real scale = otab[4 * i + 3];
#ifdef CLTEX_BAND_LIMIT
        /* per-point band limit: octave i fades out as limit - i goes from 1 to 0, and the
         * faded part contributes the octave's mean instead (0 for fbm), so the pixel keeps
         * its average value rather than aliasing or darkening */
        real keep = limit - (real)i;
        keep = keep < REAL_C(0.0) ? REAL_C(0.0) : (keep > REAL_C(1.0) ? REAL_C(1.0) : keep);
        sum += (weight - weight * keep) * octave_mean;
        weight *= keep;
#endif
#if CLTEX_FRACTAL == 0
        sum += weight * n;
        real dw = weight * scale;
#elif CLTEX_FRACTAL == 1
        real sgn = cltex_sign_bit_one(n);
        sum += (weight * sgn) * n;
        real dw = sgn * weight * scale;
#else
        real sgn = cltex_sign_bit_one(n);
        real ridge = ridge_offset - sgn * n;
        sum += weight * ridge * ridge;
        real dw = REAL_C(-2.0) * weight * scale * ridge * sgn;
#endif
        sx += dw * gx;
        sy += dw * gy;
        sz += dw * gz;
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
CLTEX_INLINE real cltex_pattern(__constant const int *perm, __constant const int *itab,
                                __constant const real *otab, int cx, int cy, int cz,
                                real rx, real ry, real rz, int count, int ilac, real lac,
                                real ridge_offset, real limit, real octave_mean,
                                real pattern_hi, real pattern_lo, real distortion,
                                real *dx, real *dy, real *dz)
{
    real value = cltex_fractal(perm, itab, otab, cx, cy, cz, rx, ry, rz, count, ilac, lac,
                               ridge_offset, limit, octave_mean, dx, dy, dz);
#if CLTEX_PATTERN == 1
    real phase;
    /* chained to the turbulence value: otherwise SLP pairs this split with the grid's split
     * of the y coordinate (noise_grid) into <2 x float> code */
    (void)cltex_scaled_cell(cx, rx + CLTEX_CHAIN(value), pattern_hi, pattern_lo, &phase);
    real turns = phase + distortion * value * REAL_C(0.15915494309189533577);  /* / 2 pi */
    real sin_t = cltex_sin_turns(turns);
    /* cos chained to sin: SLP pairs the two otherwise-independent series (gradient only) */
    real half_cos = REAL_C(0.5) * cltex_cos_turns(turns + CLTEX_CHAIN(sin_t));
    *dx = half_cos * (REAL_C(2.0) * CLTEX_PI * (pattern_hi + pattern_lo) + distortion * *dx);
    *dy = half_cos * distortion * *dy;
    *dz = half_cos * distortion * *dz;
    value = REAL_C(0.5) + REAL_C(0.5) * sin_t;
    value = value < REAL_C(0.0) ? REAL_C(0.0) : (value > REAL_C(1.0) ? REAL_C(1.0) : value);
#elif CLTEX_PATTERN == 2
    real rings = pattern_hi + pattern_lo;
#ifdef CLTEX_WOOD_FP64
    /* measured: a float32 radius puts the ring phase off by 3e-4 at |q| = 1e4 */
    double qx = (double)cx + (double)rx, qy = (double)cy + (double)ry;
    double rho = cltex_sqrt_d(qx * qx + qy * qy);
    double t = (double)pattern_hi * rho + (double)pattern_lo * rho + (double)(distortion * value);
    double whole = (double)(long)t;
    value = (real)(t - (whole > t ? whole - 1.0 : whole));
#else
    real qx = (real)cx + rx, qy = (real)cy + ry;
    real rho = cltex_sqrt(qx * qx + qy * qy);
    real t = rings * rho + distortion * value;
    value = t - cltex_floor(t);
#endif
    real inv = rho > 0 ? (real)(rings / rho) : REAL_C(0.0);
    *dx = (real)qx * inv + distortion * *dx;
    *dy = (real)qy * inv + distortion * *dy;
    *dz = distortion * *dz;
#endif
    return value;
}

#define CLTEX_NOISE_PARAMS                                                              \
    __constant const int *perm, __constant const int *itab, __constant const real *otab, \
    int count, int ilac, real lac, real ridge_offset, real octave_mean, real pattern_hi, \
    real pattern_lo, real distortion, real grad_scale, __global const real *band,      \
    __global real *out, __global real *grad

#define CLTEX_NOISE_ARGS perm, itab, otab, count, ilac, lac, ridge_offset, octave_mean, \
    pattern_hi, pattern_lo, distortion, grad_scale, band, out, grad

CLTEX_INLINE void cltex_emit(int gid, int cx, int cy, int cz, real rx, real ry, real rz,
                             CLTEX_NOISE_PARAMS)
{
    real dx, dy, dz;
#ifdef CLTEX_BAND_LIMIT
    real limit = band[gid];   /* octaves this point's pixel footprint can show */
#else
    real limit = REAL_C(64.0);
#endif
    real value = cltex_pattern(perm, itab, otab, cx, cy, cz, rx, ry, rz, count, ilac, lac,
                               ridge_offset, limit, octave_mean, pattern_hi, pattern_lo,
                               distortion, &dx, &dy, &dz);
    out[gid] = value;
#ifdef CLTEX_GRADIENT
    grad[CLTEX_DIM * gid] = dx * grad_scale;
    grad[CLTEX_DIM * gid + 1] = dy * grad_scale;
#if CLTEX_DIM == 3
    grad[CLTEX_DIM * gid + 2] = dz * grad_scale;
#endif
#endif
}

/* Noise-space split of x f + o on one axis: f = f_hi + f_lo, o = o_cell + o_frac. */
CLTEX_INLINE real cltex_affine_split(real x, real f_hi, real f_lo, int o_cell, real o_frac, int *c)
{
    real A, B;
    cltex_two_prod(x, f_hi, &A, &B);
    real r = cltex_split(A, B + x * f_lo + o_frac, c);
    *c += o_cell;
    return r;
}

/* out[i] = pattern(frequency * points[i] + offset); points is (n, CLTEX_DIM) in real,
 * offset = oc + of per axis.
 * No bounds check: the host launches exactly n work items. */
__kernel void noise_points(__global const real *points, int n, real f_hi, real f_lo,
                           int ocx, int ocy, int ocz, real ofx, real ofy, real ofz,
                           CLTEX_NOISE_PARAMS)
{
    int gid = get_global_id(0);
    int cx, cy, cz = 0;
    real rx, ry, rz = REAL_C(0.0);
    rx = cltex_affine_split(points[CLTEX_DIM * gid], f_hi, f_lo, ocx, ofx, &cx);
    ry = cltex_affine_split(points[CLTEX_DIM * gid + 1], f_hi, f_lo, ocy, ofy + CLTEX_CHAIN(rx), &cy);
#if CLTEX_DIM == 3
    rz = cltex_affine_split(points[CLTEX_DIM * gid + 2], f_hi, f_lo, ocz, ofz + CLTEX_CHAIN(ry), &cz);
#endif
    cltex_emit(gid, cx, cy, cz, rx, ry, rz, CLTEX_NOISE_ARGS);
}

/* Points already split on the host (float64 input): q = cells[i] + fracs[i]. */
__kernel void noise_points_split(__global const int *cells, __global const real *fracs, int n,
                                 CLTEX_NOISE_PARAMS)
{
    int gid = get_global_id(0);
    int d = CLTEX_DIM * gid;
    real rx = fracs[d];
    real ry = fracs[d + 1] + CLTEX_CHAIN(rx);
#if CLTEX_DIM == 3
    cltex_emit(gid, cells[d], cells[d + 1], cells[d + 2], rx, ry, fracs[d + 2] + CLTEX_CHAIN(ry),
               CLTEX_NOISE_ARGS);
#else
    cltex_emit(gid, cells[d], cells[d + 1], 0, rx, ry, REAL_C(0.0), CLTEX_NOISE_ARGS);
#endif
}

/* Image of width x height pixels, row 0 on top: pixel (i, j) samples
 * q = origin + j s_x + i s_y, origin = oc + of (pixel (0, 0)'s centre). Scalar arguments,
 * not float4, for the same reason as CLTEX_CHAIN.
 * No bounds check: the host launches exactly width x height work items. */
__kernel void noise_grid(int width, int height, int ocx, int ocy, int ocz,
                         real ofx, real ofy, real ofz, real sxx, real sxy, real sxz,
                         real syx, real syy, real syz, CLTEX_NOISE_PARAMS)
{
    int j = get_global_id(0);
    int i = get_global_id(1);
    real fj = (real)j, fi = (real)i;
    int cx, cy, cz = 0;
    real rx = cltex_split(ofx + fj * sxx, fi * syx, &cx);
    real ry = cltex_split(ofy + fj * sxy, fi * syy + CLTEX_CHAIN(rx), &cy);
    real rz = REAL_C(0.0);
#if CLTEX_DIM == 3
    rz = cltex_split(ofz + fj * sxz, fi * syz + CLTEX_CHAIN(ry), &cz);
#endif
    cltex_emit(i * width + j, cx + ocx, cy + ocy, cz + ocz, rx, ry, rz,
               CLTEX_NOISE_ARGS);
}
