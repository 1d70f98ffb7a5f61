/* envmap.cl: environment-map lookups (cube, lat-long, sphere map, angular map) by
 * directions, and resampling from one projection into another.
 *
 * Formulas and conventions: cltex/envmap_reference.py (the float64 reference) and
 * shared/reference/conventions.md sections 2 and 4. In short:
 *   cube: faces +X -X +Y -Y +Z -Z; major axis picks the face (ties X > Y > Z, r >= 0 is +);
 *         s = (sc/|ma| + 1)/2, t = (tc/|ma| + 1)/2; row = floor(t N), column = floor(s N).
 *   lat-long "y_up": u = 1/2 + atan2(x, z)/(2 pi), v = 1/2 - atan2(y, hypot(x, z))/pi
 *         (v down), after the axis change src_m (row-major 3x3, map_from_world).
 *   sphere map: m = 2 sqrt(x^2 + y^2 + (z+1)^2), (s, t) = (x/m + 1/2, y/m + 1/2); image
 *         v = 1 - t (+y up in the picture). angular: r = acos(z)/(2 pi hypot(x, y)).
 *
 * Storage is planar float32: a cube is (C, 6, N + 2, N + 2), each face with a one-texel
 * border ring filled on the host from the neighbouring faces (ARB_seamless_cube_map; the
 * ring's corner texel is the mean of the three texels at the cube corner), so seamless
 * bilinear is plain bilinear; a 2D map is (C, H, W); results are
 * planar (C, count). No builtin calls in float builds (PoCL keeps floor, sqrt, atan2...
 * out of line, which stops its work-item loop vectoriser): cltex_floor, envmap_rsqrt,
 * envmap_atan2 and cltex_sin_turns instead. No bounds checks: the host launches exact
 * sizes (a multiple of 16 plus a tail launch with a global offset).
 *
 * Build options:
 *   CLTEX_SRC      0 cube, 1 lat-long, 2 sphere map, 3 angular map
 *   CLTEX_FILTER   0 nearest, 1 bilinear (cube: per-face clamp), 2 seamless bilinear
 *   CLTEX_CHANNELS C, 1..4
 *   CLTEX_DST      envmap_resample only: 0 cube, 1 lat-long, 2 sphere map, 3 angular map
 *   CLTEX_SUPER    envmap_resample only: k x k subsamples per output texel
 */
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

#define ENV_C CLTEX_CHANNELS

/* 1/sqrt(q), q > 0 and normal: the bit-level first guess 0x5f375a86 - (bits >> 1)
 * (error < 3.5%) and three Newton steps (rel. error ~1e-7). native_rsqrt is an
 * out-of-line call in PoCL, which stops the vectoriser. Double builds use the builtin. */
CLTEX_INLINE real envmap_rsqrt(real q)
{
#ifdef CLTEX_FP64
    return rsqrt(q);
#else
    real y = as_float(0x5f375a86 - (as_int(q) >> 1));
    real hq = 0.5f * q;
    y = y * (1.5f - hq * y * y);
    y = y * (1.5f - hq * y * y);
    return y * (1.5f - hq * y * y);
#endif
}

/* sqrt(q), q >= 0 (0 gives 0). */
CLTEX_INLINE real envmap_sqrt(real q)
{
#ifdef CLTEX_FP64
    return sqrt(q);
#else
    real qs = q > 1e-30f ? q : 1e-30f;
    return q > 0.0f ? q * envmap_rsqrt(qs) : 0.0f;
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

/* acc[c] += wgt * cube(x, y, z)[c] with the build's filter. */
CLTEX_INLINE void envmap_cube(__global const float *cube, int n, real x, real y, real z,
                              real wgt, real *acc)
{
    real sc, tc, ma;
    int f = envmap_cube_select(x, y, z, &sc, &tc, &ma);
    int np2 = n + 2;                           /* padded face side */
    int stride = 6 * np2 * np2;
    int base = f * np2 * np2 + np2 + 1;        /* texel (0, 0) of face f */
    real inv = REAL_C(1.0) / ma;
    real s = (sc * inv + REAL_C(1.0)) * REAL_C(0.5);
    real t = (tc * inv + REAL_C(1.0)) * REAL_C(0.5) + REAL_C(0.0) * s;   /* no SLP pair */
#if CLTEX_FILTER == 0
    int i = (int)(s * (real)n), j = (int)(t * (real)n);   /* s, t >= 0: truncation = floor */
    i = i > n - 1 ? n - 1 : i;
    j = ENVMAP_DEP(j, i);
    j = j > n - 1 ? n - 1 : j;
    int addr = base + j * np2 + i;
#pragma unroll
    for (int c = 0; c < ENV_C; ++c)
        acc[c] += wgt * (real)cube[c * stride + addr];
#else
    /* each second-axis value is chained to the first (+ 0 * ...): independent isomorphic
     * u / v chains get paired into <2 x float> by the SLP pass, which stops the loop
     * vectoriser ("instruction return type cannot be vectorized") */
    real u = s * (real)n - REAL_C(0.5);
    real v = t * (real)n - REAL_C(0.5) + REAL_C(0.0) * u;
    real u0 = cltex_floor(u);
    real v0 = cltex_floor(v + REAL_C(0.0) * u0);
    real fu = u - u0;
    real fv = v - v0 + REAL_C(0.0) * fu;
    int i0 = (int)u0, j0 = ENVMAP_DEP((int)v0, fv);     /* in [-1, N - 1] */
#if CLTEX_FILTER == 1
    int c0 = i0 < 0 ? 0 : i0, c1 = i0 + 1 > n - 1 ? n - 1 : i0 + 1;   /* per-face clamp */
    int r0 = j0 < 0 ? 0 : j0, r1 = j0 + 1 > n - 1 ? n - 1 : j0 + 1;
#else
    /* seamless: the border ring of the padded faces holds the neighbouring faces' texels
     * (and at the corners the mean of the three), so the footprint is read as it is */
    int c0 = i0, c1 = i0 + 1, r0 = j0, r1 = j0 + 1;
#endif
    int a00 = base + r0 * np2 + c0, a10 = base + r0 * np2 + c1;
    int a01 = base + r1 * np2 + c0, a11 = base + r1 * np2 + c1;
#pragma unroll
    for (int c = 0; c < ENV_C; ++c) {
        __global const float *p = cube + c * stride;
        real top = (real)p[a00] + fu * ((real)p[a10] - (real)p[a00]);
        real bot = (real)p[a01] + fu * ((real)p[a11] - (real)p[a01]);
        acc[c] += wgt * (top + fv * (bot - top));
    }
#endif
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
    real k = envmap_rsqrt(x * x + y * y + z * z);
    x *= k;
    y = y * k + REAL_C(0.0) * x;     /* chained: no SLP pairs (see envmap_cube) */
    z = z * k + REAL_C(0.0) * y;
    real zp = z + REAL_C(1.0);
    real q = x * x + y * y + zp * zp;
    int sing = q < REAL_C(1e-12);
    real im = REAL_C(0.5) * envmap_rsqrt(sing ? REAL_C(1.0) : q);   /* 1/m */
    real uu = sing ? REAL_C(1.0) : x * im + REAL_C(0.5);
    *u = uu;
    *v = sing ? REAL_C(0.5) : REAL_C(0.5) - y * im + REAL_C(0.0) * uu;   /* 1 - t */
}

CLTEX_INLINE void envmap_angular_uv(real x, real y, real z, real *u, real *v)
{
    real k = envmap_rsqrt(x * x + y * y + z * z);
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
#else
    c0 = c0 < 0 ? 0 : (c0 > w - 1 ? w - 1 : c0);
#endif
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
CLTEX_INLINE void envmap_lookup(__global const float *src, int n0, int n1,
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

#define ENVMAP_M_ARGS real m0, real m1, real m2, real m3, real m4, real m5, real m6, real m7, real m8
#define ENVMAP_M m0, m1, m2, m3, m4, m5, m6, m7, m8

/* out[c * count + k] = source(dirs[k], dirs[count + k], dirs[2 count + k]). */
__kernel void envmap_sample(__global const float *src, int n0, int n1, ENVMAP_M_ARGS,
                            __global const real *dirs, int count, __global real *out)
{
    int k = get_global_id(0);
    real x = dirs[k], y = dirs[count + k], z = dirs[2 * count + k];
    real acc[ENV_C];
#pragma unroll
    for (int c = 0; c < ENV_C; ++c)
        acc[c] = REAL_C(0.0);
    envmap_lookup(src, n0, n1, ENVMAP_M, x, y, z, REAL_C(1.0), acc);
#pragma unroll
    for (int c = 0; c < ENV_C; ++c)
        out[c * count + k] = acc[c];
}

/* Resample the source into a destination grid of w x h texels (x, y) on plane p (the
 * cube face, 0 for 2D maps): k x k subsamples per texel, each weighted by the solid angle
 * per unit of destination area (so the average is over the texel's solid angle):
 *   cube 1/(1 + sc^2 + tc^2)^(3/2); lat-long cos(lat); sphere map 1 (equal-area);
 *   angular sin(pi rho)/rho. Texels of a disc map outside the disc get 0.
 * d: world_from_map of the destination (lat-long axes; transpose of map_from_world). */
__kernel void envmap_resample(__global const float *src, int n0, int n1, ENVMAP_M_ARGS,
                              int w, int h,
                              real d0, real d1, real d2, real d3, real d4, real d5,
                              real d6, real d7, real d8, __global float *out)
{
    int ix = get_global_id(0), iy = get_global_id(1), plane = get_global_id(2);
    real acc[ENV_C];
#pragma unroll
    for (int c = 0; c < ENV_C; ++c)
        acc[c] = REAL_C(0.0);
    real wsum = REAL_C(0.0);
    const real step = REAL_C(1.0) / (real)CLTEX_SUPER;
    /* unrolled: an inner loop left in place stops the work-item loop vectoriser */
#pragma unroll
    for (int q = 0; q < CLTEX_SUPER; ++q) {
#pragma unroll
        for (int p = 0; p < CLTEX_SUPER; ++p) {
            real u = ((real)ix + ((real)p + REAL_C(0.5)) * step) / (real)w;
            real v = ((real)iy + ((real)q + REAL_C(0.5)) * step) / (real)h;
            real x, y, z, wgt;
#if CLTEX_DST == 0
            real a = REAL_C(2.0) * u - REAL_C(1.0), b = REAL_C(2.0) * v - REAL_C(1.0);  /* sc, tc */
            int f = plane;   /* the face table, without equality chains (LLVM makes a switch
                              * of those, which stops the vectoriser): sc negated on faces
                              * 0 and 5 (mask 33), tc on 0, 1, 3, 4, 5 (mask 59) */
            real sa = ((33 >> f) & 1) ? -a : a, tb = ((59 >> f) & 1) ? -b : b;
            real mm = (f & 1) ? REAL_C(-1.0) : REAL_C(1.0);
            x = f < 2 ? mm : sa;
            y = (f >> 1) == 1 ? mm : tb;
            z = f < 2 ? sa : (f < 4 ? tb : mm);
            real r = envmap_rsqrt(REAL_C(1.0) + a * a + b * b);
            wgt = r * r * r;
#elif CLTEX_DST == 1
            real lat_t = REAL_C(0.5) * (REAL_C(0.5) - v);          /* latitude in turns */
            /* each value chained to the previous one: no SLP pairs */
            real sp = cltex_sin_turns(u - REAL_C(0.5));
            real cp = cltex_cos_turns(u - REAL_C(0.5) + REAL_C(0.0) * sp);
            real sl = cltex_sin_turns(lat_t + REAL_C(0.0) * cp);
            real cl = cltex_cos_turns(lat_t + REAL_C(0.0) * sl);
            real X = cl * sp, Y = sl, Z = cl * cp;
            x = d0 * X + d1 * Y + d2 * Z;
            y = d3 * X + d4 * Y + d5 * Z + REAL_C(0.0) * x;
            z = d6 * X + d7 * Y + d8 * Z + REAL_C(0.0) * y;
            wgt = cl;
#elif CLTEX_DST == 2
            real a = REAL_C(2.0) * u - REAL_C(1.0), b = REAL_C(1.0) - REAL_C(2.0) * v;
            real rr = a * a + b * b;
            int inside = rr <= REAL_C(1.0);
            real nz = envmap_sqrt(inside ? REAL_C(1.0) - rr : REAL_C(0.0));
            x = REAL_C(2.0) * nz * a;
            y = REAL_C(2.0) * nz * b;
            z = REAL_C(2.0) * nz * nz - REAL_C(1.0);
            wgt = inside ? REAL_C(1.0) : REAL_C(0.0);
#else
            real a = REAL_C(2.0) * u - REAL_C(1.0), b = REAL_C(1.0) - REAL_C(2.0) * v;
            real rr = a * a + b * b;
            int inside = rr <= REAL_C(1.0);
            real rho = envmap_sqrt(inside ? rr : REAL_C(1.0));
            real st = cltex_sin_turns(REAL_C(0.5) * rho);
            real ct = cltex_cos_turns(REAL_C(0.5) * rho + REAL_C(0.0) * st);   /* no SLP pair */
            real kk = rho > REAL_C(1e-20) ? st / (rho > REAL_C(1e-20) ? rho : REAL_C(1.0)) : CLTEX_PI;
            kk = inside ? kk : REAL_C(0.0);
            x = a * kk;
            y = b * kk;
            z = inside ? ct : REAL_C(-1.0);
            wgt = kk;
#endif
            envmap_lookup(src, n0, n1, ENVMAP_M, x, y, z, wgt, acc);
            wsum += wgt;
        }
    }
    real inv = wsum > REAL_C(0.0) ? REAL_C(1.0) / wsum : REAL_C(0.0);
    int count = w * h * get_global_size(2);
    int o = (plane * h + iy) * w + ix;
#pragma unroll
    for (int c = 0; c < ENV_C; ++c)
        out[c * count + o] = (float)(acc[c] * inv);
}

/* Bandwidth baseline for the benchmark: out[k] = in[k]. */
__kernel void envmap_copy(__global const float *in, __global float *out)
{
    int k = get_global_id(0);
    out[k] = in[k];
}
