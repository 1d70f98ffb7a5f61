/* envmap.cl: environment-map lookups (cube, lat-long, sphere map, angular map) by
 * directions, and resampling from one projection into another.
 *
 * Formulas and conventions: cltex/envmap_reference.py (the float64 reference) and
 * docs/conventions.md sections 2 and 4. In short:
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
 * out of line, which stops its work-item loop vectoriser): cltex_floor, cltex_rsqrt,
 * envmap_atan2 and cltex_sin_turns instead. No bounds checks: the host launches exact
 * sizes (a multiple of 16 plus a tail launch with a global offset).
 *
 * Build options:
 *   CLTEX_SRC      0 cube, 1 lat-long, 2 sphere map, 3 angular map
 *   CLTEX_FILTER   0 nearest, 1 bilinear (cube: per-face clamp), 2 seamless bilinear
 *   CLTEX_CHANNELS C, 1..4
 *   CLTEX_DST      envmap_resample only: 0 cube, 1 lat-long, 2 sphere map, 3 angular map
 *   CLTEX_SUPER    envmap_resample only: k x k subsamples per output texel
 *   CLTEX_DST_IDENTITY  envmap_resample to lat-long only: the "y_up" axes (no matrix)
 *   CLTEX_STORAGE  cube storage: 0 float32 planar (above), 1 half floats packed per texel
 *                  (ENV_W planes of words, see envmap.h), written by kernels/envmap_pack.cl
 */
#include "envmap.h"

/* out[k * C + c] = source(dirs[k], dirs[count + k], dirs[2 count + k]): directions planar,
 * results interleaved, the (M, C) array the caller gets (C-contiguous). */
#if !defined(CLTEX_ENTRY) || defined(CLTEX_ENTRY_SAMPLE)
__kernel void envmap_sample(__global const envmap_texel *src, int n0, int n1, ENVMAP_M_ARGS,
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
        out[k * ENV_C + c] = acc[c];
}
#endif

/* Trilinear lookups in a padded mip pyramid (see envmap_cube_trilinear):
 * out[k * C + c] = cube(dir k, lambda k) (interleaved), lambda from the footprint foot[k] (radians)
 * by envmap_cube_lambda; lam[k] = lambda (for the tests and for callers that want it). */
#if !defined(CLTEX_ENTRY) || defined(CLTEX_ENTRY_SAMPLE)
__kernel void envmap_sample_lod(__global const envmap_texel *src, __global const int *lv, int n,
                                int levels, real bias, __global const real *dirs,
                                __global const real *foot, int count, __global real *out,
                                __global real *lam)
{
    int k = get_global_id(0);
    real x = dirs[k], y = dirs[count + k], z = dirs[2 * count + k];
    real acc[ENV_C];
#pragma unroll
    for (int c = 0; c < ENV_C; ++c)
        acc[c] = REAL_C(0.0);
    real l = envmap_cube_lambda(n, levels, x, y, z, foot[k], bias);
    envmap_cube_trilinear(src, lv, n, levels, x, y, z, l, REAL_C(1.0), acc);
#pragma unroll
    for (int c = 0; c < ENV_C; ++c)
        out[k * ENV_C + c] = acc[c];
    lam[k] = l;
}
#endif

/* Direction (x, y, z) and solid-angle weight (the return value) of subsample (p, q) of
 * texel (ix, iy) on plane ``plane`` of a w x h destination grid (see envmap_resample). */
CLTEX_INLINE real envmap_dst_direction(int ix, int iy, int plane, int p, int q, int w, int h,
                                       real d0, real d1, real d2, real d3, real d4, real d5,
                                       real d6, real d7, real d8, __global const real *lon,
                                       __global const real *lat, real *x, real *y, real *z)
{
    const real step = REAL_C(1.0) / (real)CLTEX_SUPER;
    real u = ((real)ix + ((real)p + REAL_C(0.5)) * step) / (real)w;
    real v = ((real)iy + ((real)q + REAL_C(0.5)) * step) / (real)h;
    real wgt;
#if CLTEX_DST == 0
    real a = REAL_C(2.0) * u - REAL_C(1.0), b = REAL_C(2.0) * v - REAL_C(1.0);  /* sc, tc */
    int f = plane;   /* the face table, without equality chains (LLVM makes a switch
                      * of those, which stops the vectoriser): sc negated on faces
                      * 0 and 5 (mask 33), tc on 0, 1, 3, 4, 5 (mask 59) */
    real sa = ((33 >> f) & 1) ? -a : a, tb = ((59 >> f) & 1) ? -b : b;
    real mm = (f & 1) ? REAL_C(-1.0) : REAL_C(1.0);
    *x = f < 2 ? mm : sa;
    *y = (f >> 1) == 1 ? mm : tb;
    *z = f < 2 ? sa : (f < 4 ? tb : mm);
    real r = cltex_rsqrt(REAL_C(1.0) + a * a + b * b);
    wgt = r * r * r;
#elif CLTEX_DST == 1
    /* sin and cos of the longitude per column and of the latitude per row come
     * from tables made once on the host (lon: sin of column c at c, cos at
     * w k + c; lat likewise with h k rows): no trigonometry per texel */
    int col = ix * CLTEX_SUPER + p, row = iy * CLTEX_SUPER + q;
    real sp = lon[col];
    real cp = lon[w * CLTEX_SUPER + col] + REAL_C(0.0) * sp;   /* chained: no SLP */
    real sl = lat[row] + REAL_C(0.0) * cp;
    real cl = lat[h * CLTEX_SUPER + row] + REAL_C(0.0) * sl;
    real X = cl * sp, Y = sl, Z = cl * cp;
#ifdef CLTEX_DST_IDENTITY
    *x = X; *y = Y; *z = Z;               /* "y_up": world_from_map is the identity */
#else
    *x = d0 * X + d1 * Y + d2 * Z;
    *y = d3 * X + d4 * Y + d5 * Z + REAL_C(0.0) * *x;
    *z = d6 * X + d7 * Y + d8 * Z + REAL_C(0.0) * *y;
#endif
    wgt = cl;
#elif CLTEX_DST == 2
    real a = REAL_C(2.0) * u - REAL_C(1.0), b = REAL_C(1.0) - REAL_C(2.0) * v;
    real rr = a * a + b * b;
    int inside = rr <= REAL_C(1.0);
    real nz = envmap_sqrt(inside ? REAL_C(1.0) - rr : REAL_C(0.0));
    *x = REAL_C(2.0) * nz * a;
    *y = REAL_C(2.0) * nz * b;
    *z = REAL_C(2.0) * nz * nz - REAL_C(1.0);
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
    *x = a * kk;
    *y = b * kk;
    *z = inside ? ct : REAL_C(-1.0);
    wgt = kk;
#endif
    return wgt;
}

/* Resample the source into a destination grid of w x h texels (x, y) on plane p (the
 * cube face, 0 for 2D maps): k x k subsamples per texel, each weighted by the solid angle
 * per unit of destination area (so the average is over the texel's solid angle):
 *   cube 1/(1 + sc^2 + tc^2)^(3/2); lat-long cos(lat); sphere map 1 (equal-area);
 *   (lat-long: lon and lat hold the sines and cosines of each subsample column and row;
 *   other destinations ignore them)
 *   angular sin(pi rho)/rho. Texels of a disc map outside the disc get 0.
 * d: world_from_map of the destination (lat-long axes; transpose of map_from_world). */
#if !defined(CLTEX_ENTRY) || defined(CLTEX_ENTRY_CONVERT)
__kernel void envmap_resample(__global const envmap_texel *src, int n0, int n1, ENVMAP_M_ARGS,
                              int w, int h,
                              real d0, real d1, real d2, real d3, real d4, real d5,
                              real d6, real d7, real d8, __global const real *lon,
                              __global const real *lat, __global float *out)
{
    int ix = get_global_id(0), iy = get_global_id(1), plane = get_global_id(2);
    real acc[ENV_C];
#pragma unroll
    for (int c = 0; c < ENV_C; ++c)
        acc[c] = REAL_C(0.0);
    real wsum = REAL_C(0.0);
    /* unrolled: an inner loop left in place stops the work-item loop vectoriser */
#pragma unroll
    for (int q = 0; q < CLTEX_SUPER; ++q) {
#pragma unroll
        for (int p = 0; p < CLTEX_SUPER; ++p) {
            real x, y, z;
            real wgt = envmap_dst_direction(ix, iy, plane, p, q, w, h, d0, d1, d2, d3, d4, d5,
                                            d6, d7, d8, lon, lat, &x, &y, &z);
#if CLTEX_SUPER == 1 && CLTEX_DST < 2
            wgt = REAL_C(1.0);   /* one subsample of weight > 0: the normalisation cancels it */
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
#endif

/* Cached-geometry conversion from a cube (the remap of py360convert and cv2.remap): the
 * seamless bilinear footprint of every destination texel depends on the grid only, so
 * the first conversion onto a grid, envmap_remap_build, also stores it - idx: padded texel
 * index of the top-left tap within a (6, N + 2, N + 2) plane, wu and wv: its weights -
 * and later ones, envmap_remap, read it instead of the direction, face and address
 * arithmetic. One subsample per texel (CLTEX_SUPER 1), cube or lat-long destinations
 * (weights > 0); both return what envmap_resample returns, bit for bit (same footprint
 * and fetch code). */
/* out[c * count + o] = the seamless bilinear mix of the footprint at padded texel a
 * (top-left tap) with weights fu, fv, in a padded cube of face size n. */
CLTEX_INLINE void envmap_remap_texel(__global const envmap_texel *src, int n, int a, real fu,
                                     real fv, int o, int count, __global float *out)
{
    int np2 = n + 2;
    real acc[ENV_C];
#pragma unroll
    for (int c = 0; c < ENV_C; ++c)
        acc[c] = REAL_C(0.0);
    envmap_cube_fetch(src, 6 * np2 * np2, a, a + 1, a + np2, a + np2 + 1, fu, fv,
                      REAL_C(1.0), acc);
#pragma unroll
    for (int c = 0; c < ENV_C; ++c)
        out[c * count + o] = (float)acc[c];
}

#if !defined(CLTEX_ENTRY) || defined(CLTEX_ENTRY_CONVERT)
__kernel void envmap_remap_build(__global const envmap_texel *src, int n, int w, int h,
                                 real d0, real d1, real d2, real d3, real d4, real d5,
                                 real d6, real d7, real d8, __global const real *lon,
                                 __global const real *lat, __global int *idx,
                                 __global float *wu, __global float *wv, __global int *sidx,
                                 __global float *out)
{
    int ix = get_global_id(0), iy = get_global_id(1), plane = get_global_id(2);
    real x, y, z, fu, fv;
    envmap_dst_direction(ix, iy, plane, 0, 0, w, h, d0, d1, d2, d3, d4, d5, d6, d7, d8,
                         lon, lat, &x, &y, &z);
    int i0, j0, np2 = n + 2;
    int f = envmap_cube_footprint(n, x, y, z, &i0, &j0, &fu, &fv);
    int o = (plane * h + iy) * w + ix, count = w * h * get_global_size(2);
    int a = (f * np2 + j0 + 1) * np2 + i0 + 1;
    idx[o] = a;
    wu[o] = fu;
    wv[o] = fv;
    /* the top-left tap in the unpadded (6, N, N) planes when all four taps lie inside
     * the face, else -1 (a footprint on the ring: envmap_remap_edges) */
    int inside = i0 >= 0 && i0 <= n - 2 && j0 >= 0 && j0 <= n - 2;
    sidx[o] = inside ? (f * n + j0) * n + i0 : -1;
    envmap_remap_texel(src, n, a, fu, fv, o, count, out);
}
#endif

#if !defined(CLTEX_ENTRY) || defined(CLTEX_ENTRY_REMAP)
__kernel void envmap_remap(__global const envmap_texel *src, int n, __global const int *idx,
                           __global const float *wu, __global const float *wv, int count,
                           __global float *out)
{
    int o = get_global_id(0);
    envmap_remap_texel(src, n, idx[o], wu[o], wv[o], o, count, out);
}
#endif

/* The footprint table read from the unpadded planar (C, 6, N, N) float32 cube (the
 * EnvMap's own data; no padded copy to build): sidx holds the top-left tap of every
 * footprint inside its face (edge footprints hold 0 there, and envmap_remap_edges
 * overwrites their texels afterwards). The same fetch code and values as envmap_remap:
 * the same bits. Float32 storage only. */
#if !defined(CLTEX_ENTRY) || defined(CLTEX_ENTRY_REMAP)
__kernel void envmap_remap_planar(__global const envmap_texel *src, int n,
                                  __global const int *sidx, __global const float *wu,
                                  __global const float *wv, int count, __global float *out)
{
    int o = get_global_id(0), s = sidx[o];
    real acc[ENV_C];
#pragma unroll
    for (int c = 0; c < ENV_C; ++c)
        acc[c] = REAL_C(0.0);
    envmap_cube_fetch(src, 6 * n * n, s, s + 1, s + n, s + n + 1, wu[o], wv[o], REAL_C(1.0),
                      acc);
#pragma unroll
    for (int c = 0; c < ENV_C; ++c)
        out[c * count + o] = (float)acc[c];
}
#endif

/* The texels whose footprint touches the seamless ring, after envmap_remap_planar: ent
 * holds 14 ints per texel, o, then the three source texels (flat in (6, N, N)) of each
 * tap, top-left, right, below, below right, and flags (bit t: tap t is a ring corner, the
 * mean of its three; else its first). The ring's values exactly as envmap_pack_ring
 * writes them, then the fetch of envmap_cube_fetch: the bits of envmap_remap. */
#if !defined(CLTEX_ENTRY) || defined(CLTEX_ENTRY_REMAP)
__kernel void envmap_remap_edges(__global const float *src, int n, __global const int *ent,
                                 __global const float *wu, __global const float *wv, int count,
                                 __global float *out)
{
    __global const int *q = ent + 14 * get_global_id(0);
    int o = q[0], flags = q[13], plane = 6 * n * n;
    real fu = wu[o], fv = wv[o], wgt = REAL_C(1.0);
#pragma unroll
    for (int c = 0; c < ENV_C; ++c) {
        __global const float *p = src + c * plane;
        float v[4];
#pragma unroll
        for (int t = 0; t < 4; ++t) {
            __global const int *r = q + 1 + 3 * t;
            v[t] = ((flags >> t) & 1) ? (p[r[0]] + p[r[1]] + p[r[2]]) / 3.0f : p[r[0]];
        }
        real acc = REAL_C(0.0);
        real top = (real)v[0] + fu * ((real)v[1] - (real)v[0]);
        real bot = (real)v[2] + fu * ((real)v[3] - (real)v[2]);
        acc += wgt * (top + fv * (bot - top));
        out[c * count + o] = (float)acc;
    }
}
#endif

/* Bandwidth baseline for the benchmark: out[k] = in[k]. */
#if !defined(CLTEX_ENTRY) || defined(CLTEX_ENTRY_COPY)
__kernel void envmap_copy(__global const float *in, __global float *out)
{
    int k = get_global_id(0);
    out[k] = in[k];
}
#endif
