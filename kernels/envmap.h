/* envmap.h: environment-map lookup helpers shared by envmap.cl and reflect.cl (cube-map
 * face selection, seamless bilinear from padded faces, lat-long / sphere / angular image
 * coordinates, mip level of detail). Conventions and build options: see envmap.cl. */
#ifndef CLTEX_ENVMAP_H
#define CLTEX_ENVMAP_H
#include "common.h"

#ifndef CLTEX_SRC
#define CLTEX_SRC 0
#endif
#ifndef CLTEX_FILTER
#define CLTEX_FILTER 2
#endif
#ifndef CLTEX_CHANNELS
#define CLTEX_CHANNELS 3
#endif
#ifndef CLTEX_DST
#define CLTEX_DST 1
#endif
#ifndef CLTEX_SUPER
#define CLTEX_SUPER 1
#endif
#ifndef CLTEX_STORAGE
#define CLTEX_STORAGE 0
#endif

#define ENV_C CLTEX_CHANNELS

/* Cube storage CLTEX_STORAGE 1 ("half"): ENV_W planes of 32-bit words over the padded
 * texels (planar, like the float32 storage: word planes (ENV_W, 6, N + 2, N + 2), so the
 * gathers keep 32-bit indices), channels two per word as IEEE half floats (low half
 * first); with an odd channel count the last word holds the last channel of the texel
 * (low) and of its right neighbour (high), so with the seamless filter (c1 = c0 + 1) a
 * bilinear row of two taps costs ENV_C gathers, not 2 ENV_C (3 instead of 6 for RGB; the
 * per-face clamped bilinear filter reads the neighbour's word: 4).
 * Decoding without a call: the half's exponent and mantissa shifted into a float's, then
 * rescaled by 2^112 (exact for normal halves and 0; the packing leaves no subnormals and
 * no infinities). */
#define ENV_W ((ENV_C + 1) / 2)

/* The element type of an environment buffer: float, or the half storage's words. Read
 * through a uint pointer, not as floats reinterpreted: LLVM turns an as_uint of a float
 * load into an i32 load behind a pointer bitcast, and the gathers then get 64-bit
 * indices (vpgatherqd, 30% slower than vpgatherdd). */
#if CLTEX_STORAGE == 0
typedef float envmap_texel;
#else
typedef uint envmap_texel;
#endif
#define ENVMAP_HALF_LO(w) (as_float((((w) & 0x8000u) << 16) | (((w) & 0x7fffu) << 13)) * 0x1p112f)
#define ENVMAP_HALF_HI(w) (as_float(((w) & 0x80000000u) | (((w) >> 3) & 0x0fffe000u)) * 0x1p112f)

/* The half-float bits of x: round to nearest even; |x| clamped to 65504, the largest half;
 * |x| < 2^-14 (6.1e-5), the subnormal halves, flushed to 0, since a subnormal decodes to a
 * subnormal float and every multiplication of one costs a microcode assist on x86 (5x
 * slower conversions, measured). */
CLTEX_INLINE uint envmap_half_bits(float x)
{
    uint b = as_uint(x);
    float a = as_float(b & 0x7fffffffu);
    a = a < 65504.0f ? a : 65504.0f;
    a = a < 0x1p-14f ? 0.0f : a;
    uint u = as_uint(a * 0x1p-112f);
    u = u + 0x0fffu + ((u >> 13) & 1u);
    return ((b >> 16) & 0x8000u) | (u >> 13);
}


/* sqrt(q), q >= 0 (0 gives 0). */
CLTEX_INLINE real envmap_sqrt(real q)
{
#ifdef CLTEX_FP64
    return sqrt(q);
#else
    real qs = q > 1e-30f ? q : 1e-30f;
    return q > 0.0f ? q * cltex_rsqrt(qs) : 0.0f;
#endif
}

/* atan2(y, x) in (-pi, pi], atan2(0, 0) = 0. Float: atan(a) = a P(a^2) on [0, 1], an odd
 * degree-15 fit (max error 3.7e-8 rad), then the octant unfolded. */
CLTEX_INLINE real envmap_atan2(real y, real x)
{
#ifdef CLTEX_FP64
    return atan2(y, x);
#else
    real ax = cltex_abs(x), ay = cltex_abs(y);
    real mx = ax > ay ? ax : ay, mn = ax > ay ? ay : ax;
    real a = mn / (mx > 0.0f ? mx : 1.0f);
    real s = a * a;
    real p = -0.004054538999882487f;
    p = p * s + 0.021862878643113492f;
    p = p * s - 0.05591225556833892f;
    p = p * s + 0.09642196401146294f;
    p = p * s - 0.13908631575213892f;
    p = p * s + 0.1994656678349935f;
    p = p * s - 0.33329860992090565f;
    p = p * s + 0.9999993356882574f;
    real r = a * p;
    r = ay > ax ? 1.57079632679489662f - r : r;
    r = x < 0.0f ? 3.14159265358979324f - r : r;
    return y < 0.0f ? -r : r;
#endif
}

/* i, made to depend on x for the optimiser (the value is i): orders otherwise
 * independent isomorphic integer chains, which SLP would pair (see common.h) */
#define ENVMAP_DEP(i, x) ((i) + (int)(REAL_C(0.0) * (real)(x)))

/* ------------------------------------------------------------------------------------
 * Cube maps
 * ------------------------------------------------------------------------------------ */

/* Face selection (OpenGL table): face index, sc, tc and |ma|. */
CLTEX_INLINE int envmap_cube_select(real x, real y, real z, real *sc, real *tc, real *ma)
{
    real ax = cltex_abs(x), ay = cltex_abs(y), az = cltex_abs(z);
    int isx = ax >= ay && ax >= az;
    int isy = !isx && ay >= az;
    *sc = isx ? (x >= 0 ? -z : z) : (isy ? x : (z >= 0 ? x : -x));
    *tc = isx ? -y : (isy ? (y >= 0 ? z : -z) : -y);
    *ma = isx ? ax : (isy ? ay : az);
    return isx ? (x < 0 ? 1 : 0) : (isy ? (y < 0 ? 3 : 2) : (z < 0 ? 5 : 4));
}

/* The bilinear footprint of (x, y, z) in a cube of face size n: returns the face; (i0, j0)
 * its top-left texel (each in [-1, N - 1]: -1 is the padded ring) and (fu, fv) the weights
 * of the right and lower taps. u = s N - 1/2 with s = (sc / |ma| + 1) / 2, likewise v;
 * each second-axis value is chained to the first (+ 0 * ...): independent isomorphic
 * u / v chains get paired into <2 x float> by the SLP pass, which stops the loop
 * vectoriser ("instruction return type cannot be vectorized"). u, v >= -1/2, so
 * floor(u) = (int)(u + 1) - 1. */
CLTEX_INLINE int envmap_cube_footprint(int n, real x, real y, real z, int *i0, int *j0,
                                       real *fu, real *fv)
{
    real sc, tc, ma;
    int f = envmap_cube_select(x, y, z, &sc, &tc, &ma);
    real half_n = REAL_C(0.5) * (real)n;
    real scale = half_n / ma;
    real u = sc * scale + (half_n - REAL_C(0.5));
    real v = tc * scale + (half_n - REAL_C(0.5)) + REAL_C(0.0) * u;
    /* u, v in [-1/2, N - 1/2] for any non-zero direction; clamped (NaN to -1/2) so that
     * no input, a zero direction included, addresses outside the padded face */
    u = u > REAL_C(-0.5) ? u : REAL_C(-0.5);
    u = u < half_n * REAL_C(2.0) - REAL_C(0.5) ? u : half_n * REAL_C(2.0) - REAL_C(0.5);
    v = v > REAL_C(-0.5) + REAL_C(0.0) * u ? v : REAL_C(-0.5);
    v = v < half_n * REAL_C(2.0) - REAL_C(0.5) ? v : half_n * REAL_C(2.0) - REAL_C(0.5);
    real u0 = (real)((int)(u + REAL_C(1.0)) - 1);
    real v0 = (real)((int)(v + REAL_C(1.0) + REAL_C(0.0) * u0) - 1);
    *fu = u - u0;
    *fv = v - v0 + REAL_C(0.0) * *fu;
    *i0 = (int)u0;
    *j0 = ENVMAP_DEP((int)v0, *fv);
    return f;
}

/* acc[c] += wgt * the bilinear mix of taps a00, a10 (right), a01 (below), a11 with weights
 * fu, fv: texel indices into planes of ``stride`` elements (float32: a plane per channel;
 * half: a plane per word, and with odd C the last channel of a10 / a11 read from the
 * high halves of a00 / a01 when CLTEX_FILTER is 2 (then a10 = a00 + 1)). */
CLTEX_INLINE void envmap_cube_fetch(__global const envmap_texel *cube, int stride, int a00,
                                    int a10, int a01, int a11, real fu, real fv, real wgt,
                                    real *acc)
{
#if CLTEX_STORAGE == 0
#pragma unroll
    for (int c = 0; c < ENV_C; ++c) {
        __global const float *p = cube + c * stride;
        real top = (real)p[a00] + fu * ((real)p[a10] - (real)p[a00]);
        real bot = (real)p[a01] + fu * ((real)p[a11] - (real)p[a01]);
        acc[c] += wgt * (top + fv * (bot - top));
    }
#else
    real t00[ENV_C], t10[ENV_C], t01[ENV_C], t11[ENV_C];
#pragma unroll
    for (int k = 0; k < ENV_C / 2; ++k) {
        __global const uint *wp = cube + k * stride;
        uint q00 = wp[a00], q10 = wp[a10], q01 = wp[a01], q11 = wp[a11];
        t00[2 * k] = ENVMAP_HALF_LO(q00); t00[2 * k + 1] = ENVMAP_HALF_HI(q00);
        t10[2 * k] = ENVMAP_HALF_LO(q10); t10[2 * k + 1] = ENVMAP_HALF_HI(q10);
        t01[2 * k] = ENVMAP_HALF_LO(q01); t01[2 * k + 1] = ENVMAP_HALF_HI(q01);
        t11[2 * k] = ENVMAP_HALF_LO(q11); t11[2 * k + 1] = ENVMAP_HALF_HI(q11);
    }
#if ENV_C % 2
    {
        __global const uint *wp = cube + (ENV_W - 1) * stride;
        uint q0 = wp[a00], q1 = wp[a01];
        t00[ENV_C - 1] = ENVMAP_HALF_LO(q0);
        t01[ENV_C - 1] = ENVMAP_HALF_LO(q1);
#if CLTEX_FILTER == 2
        t10[ENV_C - 1] = ENVMAP_HALF_HI(q0);     /* c1 = c0 + 1: the pair's high half */
        t11[ENV_C - 1] = ENVMAP_HALF_HI(q1);
#else
        t10[ENV_C - 1] = ENVMAP_HALF_LO(wp[a10]);   /* clamped c1 */
        t11[ENV_C - 1] = ENVMAP_HALF_LO(wp[a11]);
#endif
    }
#endif
#pragma unroll
    for (int c = 0; c < ENV_C; ++c) {
        real top = t00[c] + fu * (t10[c] - t00[c]);
        real bot = t01[c] + fu * (t11[c] - t01[c]);
        acc[c] += wgt * (top + fv * (bot - top));
    }
#endif
}

/* acc[c] += wgt * cube(x, y, z)[c] with the build's filter; the padded cube starts at
 * offset off of the buffer (a mip level of a pyramid; in floats, in texels for the half
 * storage; an offset, not a pointer computed per work-item, which PoCL's work-group
 * compiler crashed on). */
CLTEX_INLINE void envmap_cube_at(__global const envmap_texel *cube, int off, int n, real x, real y,
                                 real z, real wgt, real *acc)
{
    int np2 = n + 2;                           /* padded face side */
    int stride = 6 * np2 * np2;
#if CLTEX_FILTER == 0
    real sc, tc, ma;
    int f = envmap_cube_select(x, y, z, &sc, &tc, &ma);
    int base = off + f * np2 * np2 + np2 + 1;  /* texel (0, 0) of face f */
    real inv = REAL_C(1.0) / ma;
    real s = (sc * inv + REAL_C(1.0)) * REAL_C(0.5);
    real t = (tc * inv + REAL_C(1.0)) * REAL_C(0.5) + REAL_C(0.0) * s;   /* no SLP pair */
    real sn = s * (real)n, tn = t * (real)n + REAL_C(0.0) * sn;
    sn = sn > REAL_C(0.0) ? sn : REAL_C(0.0);  /* >= 0 (NaN to 0): truncation = floor */
    tn = tn > REAL_C(0.0) + REAL_C(0.0) * sn ? tn : REAL_C(0.0);
    int i = (int)(sn < (real)n ? sn : (real)n), j = (int)(tn < (real)n ? tn : (real)n);
    i = i > n - 1 ? n - 1 : i;
    j = ENVMAP_DEP(j, i);
    j = j > n - 1 ? n - 1 : j;
    int addr = base + j * np2 + i;
#if CLTEX_STORAGE == 0
#pragma unroll
    for (int c = 0; c < ENV_C; ++c)
        acc[c] += wgt * (real)cube[c * stride + addr];
#else
#pragma unroll
    for (int k = 0; k < ENV_W; ++k) {
        uint q = (cube + k * stride)[addr];
        acc[2 * k] += wgt * ENVMAP_HALF_LO(q);
        if (2 * k + 1 < ENV_C)
            acc[2 * k + 1] += wgt * ENVMAP_HALF_HI(q);
    }
#endif
#else
    int i0, j0;
    real fu, fv;
    int f = envmap_cube_footprint(n, x, y, z, &i0, &j0, &fu, &fv);
    int base = off + f * np2 * np2 + np2 + 1;  /* texel (0, 0) of face f */
#if CLTEX_FILTER == 1
    int c0 = i0 < 0 ? 0 : i0, c1 = i0 + 1 > n - 1 ? n - 1 : i0 + 1;   /* per-face clamp */
    int r0 = j0 < 0 ? 0 : j0, r1 = j0 + 1 > n - 1 ? n - 1 : j0 + 1;
#else
    /* seamless: the border ring of the padded faces holds the neighbouring faces' texels
     * (and at the corners the mean of the three), so the footprint is read as it is */
    int c0 = i0, c1 = i0 + 1, r0 = j0, r1 = j0 + 1;
#endif
    envmap_cube_fetch(cube, stride, base + r0 * np2 + c0, base + r0 * np2 + c1,
                      base + r1 * np2 + c0, base + r1 * np2 + c1, fu, fv, wgt, acc);
#endif
}

CLTEX_INLINE void envmap_cube(__global const envmap_texel *cube, int n, real x, real y, real z,
                              real wgt, real *acc)
{
    envmap_cube_at(cube, 0, n, x, y, z, wgt, acc);
}

/* ------------------------------------------------------------------------------------
 * 2D maps: image coordinates (u right, v down) of a direction
 * ------------------------------------------------------------------------------------ */

CLTEX_INLINE void envmap_latlong_uv(real x, real y, real z, real *u, real *v)
{
    real h = envmap_sqrt(x * x + z * z);
    real uu = REAL_C(0.5) + envmap_atan2(x, z) * REAL_C(0.15915494309189534);
    *u = uu;
    *v = REAL_C(0.5) - envmap_atan2(y + REAL_C(0.0) * uu, h) * REAL_C(0.31830988618379067);
}

CLTEX_INLINE void envmap_sphere_uv(real x, real y, real z, real *u, real *v)
{
    real k = cltex_rsqrt(x * x + y * y + z * z);
    x *= k;
    y = y * k + REAL_C(0.0) * x;     /* chained: no SLP pairs (see envmap_cube) */
    z = z * k + REAL_C(0.0) * y;
    real zp = z + REAL_C(1.0);
    real q = x * x + y * y + zp * zp;
    int sing = q < REAL_C(1e-12);
    real im = REAL_C(0.5) * cltex_rsqrt(sing ? REAL_C(1.0) : q);   /* 1/m */
    real uu = sing ? REAL_C(1.0) : x * im + REAL_C(0.5);
    *u = uu;
    *v = sing ? REAL_C(0.5) : REAL_C(0.5) - y * im + REAL_C(0.0) * uu;   /* 1 - t */
}

CLTEX_INLINE void envmap_angular_uv(real x, real y, real z, real *u, real *v)
{
    real k = cltex_rsqrt(x * x + y * y + z * z);
    x *= k;
    y = y * k + REAL_C(0.0) * x;
    z = z * k + REAL_C(0.0) * y;
    real rho = envmap_sqrt(x * x + y * y);
    real theta = envmap_atan2(rho, z);                 /* acos(z) */
    int sing = rho < REAL_C(1e-30);
    real r = theta * REAL_C(0.15915494309189534) / (sing ? REAL_C(1.0) : rho);
    int back = sing && z < REAL_C(0.0);
    *u = back ? REAL_C(1.0) : (sing ? REAL_C(0.5) : REAL_C(0.5) + x * r);
    *v = back ? REAL_C(0.5) : (sing ? REAL_C(0.5) : REAL_C(0.5) - y * r);
}

/* acc[c] += wgt * image(u, v)[c]; lat-long wraps in u, everything clamps in v. */
CLTEX_INLINE void envmap_image(__global const float *img, int w, int h, real u, real v,
                               real wgt, real *acc)
{
    int stride = w * h;
#if CLTEX_FILTER == 0
    real fc = cltex_floor(u * (real)w);
    int c0 = (int)fc, r0 = (int)cltex_floor(v * (real)h + REAL_C(0.0) * fc);   /* no SLP pair */
#if CLTEX_SRC == 1
    c0 = c0 < 0 ? c0 + w : (c0 >= w ? c0 - w : c0);
#endif
    c0 = c0 < 0 ? 0 : (c0 > w - 1 ? w - 1 : c0);   /* lat-long: u outside [-1, 2] too */
    r0 = r0 < 0 ? 0 : (r0 > h - 1 ? h - 1 : r0);
    int addr = r0 * w + c0;
#pragma unroll
    for (int c = 0; c < ENV_C; ++c)
        acc[c] += wgt * (real)img[c * stride + addr];
#else
    /* y chained to x throughout: no SLP pairs (see envmap_cube) */
    real x = u * (real)w - REAL_C(0.5);
    real y = v * (real)h - REAL_C(0.5) + REAL_C(0.0) * x;
    real x0 = cltex_floor(x);
    real y0 = cltex_floor(y + REAL_C(0.0) * x0);
    real fx = x - x0;
    real fy = y - y0 + REAL_C(0.0) * fx;
    int c0 = (int)x0, c1 = c0 + 1, r0 = ENVMAP_DEP((int)y0, fy), r1 = r0 + 1;
#if CLTEX_SRC == 1
    c0 = c0 < 0 ? c0 + w : (c0 >= w ? c0 - w : c0);
    c0 = c0 < 0 ? 0 : (c0 > w - 1 ? w - 1 : c0);   /* u outside [-1, 2]: clamped */
    c1 = c0 + 1 >= w ? 0 : c0 + 1;
#else
    c0 = c0 < 0 ? 0 : (c0 > w - 1 ? w - 1 : c0);
    c1 = c1 < 0 ? 0 : (c1 > w - 1 ? w - 1 : c1);
    c1 = ENVMAP_DEP(c1, c0);
#endif
    r0 = r0 < 0 ? 0 : (r0 > h - 1 ? h - 1 : r0);
    r1 = ENVMAP_DEP(r1, r0);                   /* chained: no SLP pair */
    r1 = r1 < 0 ? 0 : (r1 > h - 1 ? h - 1 : r1);
    r0 *= w; r1 *= w;
#pragma unroll
    for (int c = 0; c < ENV_C; ++c) {
        __global const float *p = img + c * stride;
        real top = (real)p[r0 + c0] + fx * ((real)p[r0 + c1] - (real)p[r0 + c0]);
        real bot = (real)p[r1 + c0] + fx * ((real)p[r1 + c1] - (real)p[r1 + c0]);
        acc[c] += wgt * (top + fy * (bot - top));
    }
#endif
}

/* acc += wgt * source(direction), source chosen by CLTEX_SRC. m: map_from_world (lat-long). */
CLTEX_INLINE void envmap_lookup(__global const envmap_texel *src, int n0, int n1,
                                real m0, real m1, real m2, real m3, real m4, real m5,
                                real m6, real m7, real m8,
                                real x, real y, real z, real wgt, real *acc)
{
#if CLTEX_SRC == 0
    envmap_cube(src, n0, x, y, z, wgt, acc);
#else
    real u, v;
#if CLTEX_SRC == 1
    real X = m0 * x + m1 * y + m2 * z;
    real Y = m3 * x + m4 * y + m5 * z + REAL_C(0.0) * X;   /* chained: no SLP pairs */
    real Z = m6 * x + m7 * y + m8 * z + REAL_C(0.0) * Y;
    envmap_latlong_uv(X, Y, Z, &u, &v);
#elif CLTEX_SRC == 2
    envmap_sphere_uv(x, y, z, &u, &v);
#else
    envmap_angular_uv(x, y, z, &u, &v);
#endif
    envmap_image(src, n0, n1, u, v, wgt, acc);
#endif
}

/* ------------------------------------------------------------------------------------
 * Mipmapped cube maps: level of detail and trilinear filtering
 * ------------------------------------------------------------------------------------ */

/* log2(x), x > 0 and normal, without a call: the exponent bits plus log2 of the mantissa
 * m in [1, 2) as (m - 1) P(m - 1), P a degree-6 fit (max error 3.1e-6). */
CLTEX_INLINE real envmap_log2(real x)
{
#ifdef CLTEX_FP64
    return log2(x);
#else
    int b = as_int(x);
    real e = (real)((b >> 23) - 127);
    real t = as_float((b & 0x007fffff) | 0x3f800000) - 1.0f;
    real p = 0.02023647f;
    p = p * t - 0.09488624f;
    p = p * t + 0.21367291f;
    p = p * t - 0.3378412f;
    p = p * t + 0.47722605f;
    p = p * t - 0.72109573f;
    p = p * t + 1.44269079f;
    return e + t * p;
#endif
}

/* Level of detail of a lookup along (x, y, z) whose footprint is an angle delta
 * (radians): after face selection the face coordinates are a = sc/|ma|, b = tc/|ma| in
 * [-1, 1]; a cone of angular diameter delta covers delta (1 + a^2 + b^2) face units
 * along its major (radial) axis and delta sqrt(1 + a^2 + b^2) across, so
 *     rho = delta (N / 2) (1 + a^2 + b^2)  texels of level 0 (the larger axis, as GL),
 *     lambda = log2(rho) + bias, clamped to [0, levels - 1].
 * The same on both sides of a face edge (a or b = +-1 there): continuous across faces. */
CLTEX_INLINE real envmap_cube_lambda(int n, int levels, real x, real y, real z, real delta,
                                     real bias)
{
    real sc, tc, ma;
    envmap_cube_select(x, y, z, &sc, &tc, &ma);
    real inv = REAL_C(1.0) / ma;
    real a = sc * inv;
    real b = tc * inv + REAL_C(0.0) * a;
    real rho = delta * (real)n * REAL_C(0.5) * (REAL_C(1.0) + a * a + b * b);
    rho = rho > REAL_C(1e-30) ? rho : REAL_C(1e-30);
    real lam = envmap_log2(rho) + bias;
    real top = (real)(levels - 1);
    lam = lam < REAL_C(0.0) ? REAL_C(0.0) : lam;
    return lam > top ? top : lam;
}

/* acc += wgt * trilinear(levels, direction, lambda): the build's filter (seamless
 * bilinear by default) on levels floor(lambda) and floor(lambda) + 1, mixed linearly.
 * lv[l]: offset in floats of level l in the concatenated padded pyramid, whose level l has
 * faces of n >> l texels. At lambda = 0 the second weight is exactly 0 (bilinear). */
CLTEX_INLINE void envmap_cube_trilinear(__global const envmap_texel *src, __global const int *lv,
                                        int n, int levels, real x, real y, real z, real lam,
                                        real wgt, real *acc)
{
    int l0 = (int)lam;                            /* lam >= 0: truncation = floor */
    int l1 = l0 + 1 > levels - 1 ? levels - 1 : l0 + 1;
    real f = lam - (real)l0;
    envmap_cube_at(src, lv[l0], n >> l0, x, y, z, wgt * (REAL_C(1.0) - f), acc);
    envmap_cube_at(src, lv[l1], n >> l1, x, y, z, wgt * f, acc);
}

#define ENVMAP_M_ARGS real m0, real m1, real m2, real m3, real m4, real m5, real m6, real m7, real m8
#define ENVMAP_M m0, m1, m2, m3, m4, m5, m6, m7, m8


#endif /* CLTEX_ENVMAP_H */
