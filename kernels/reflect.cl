/* reflect.cl: per-pixel environment shading of a G-buffer (mirror, glass, skybox).
 *
 * Per pixel (float64 reference: cltex/reflect.py reflect_shade_reference):
 *   n = normalize(normal), v = view_dir (unit, from the surface towards the eye), c = n.v
 *   reflection   r = 2 c n - v
 *   glass (ior > 0): outside (c >= 0) eta = 1/ior, inside (c < 0) n := -n, c := -c,
 *     eta = ior; k = 1 - eta^2 (1 - c^2); k < 0 is total internal reflection (F = 1),
 *     else t = -eta v + (eta c - sqrt k) n; Schlick F = F0 + (1 - F0) (1 - cos)^5 with
 *     F0 = ((ior - 1)/(ior + 1))^2 and cos the cosine on the less dense side (c outside,
 *     sqrt k inside); colour = refl (F env(r) + (1 - F) env(t))
 *   mirror (ior = 0): colour = refl env(r)
 *   miss (mask 0): the environment along the background direction (REFLECT_SKY), else 0.
 *   box projection (REFLECT_BOX): a lookup direction d from the hit point p is replaced by
 *     q - capture, q = p + tq d the exit point of the ray from the box [lo, hi].
 *   mip LOD (REFLECT_LOD, cube only): the footprint of each lookup is the largest chord
 *     |d - d'| to the same lookup of the 4 neighbour pixels of the same kind (hit or miss),
 *     then lambda as envmap_cube_lambda; trilinear between levels.
 * Scalar code, no builtin calls (see envmap.h). Exact launches over (W, H).
 *
 * Build options: CLTEX_SRC / CLTEX_FILTER / CLTEX_CHANNELS as envmap.cl, and
 *   REFLECT_GLASS, REFLECT_BOX, REFLECT_SKY, REFLECT_LOD (defined or not).
 */
#include "envmap.h"

/* The lookup directions of one pixel: o[0..2] the reflected one (unit; on a miss the
 * sky direction), o[3..5] the refracted one (unit; = r under TIR), o[6] the weight of the
 * reflection (F for glass, 1 for a mirror or a miss), o[7] 1 on a hit, 0 on a miss.
 * (An array, not a struct returned by value: PoCL's work-group compiler crashed on that.) */

/* unit (x, y, z) in place */
CLTEX_INLINE void reflect_normalize(real *x, real *y, real *z)
{
    real q = *x * *x + *y * *y + *z * *z;
    real k = cltex_rsqrt(q > REAL_C(1e-30) ? q : REAL_C(1e-30));
    *x *= k;
    *y = *y * k + REAL_C(0.0) * *x;   /* chained: no SLP pairs */
    *z = *z * k + REAL_C(0.0) * *y;
}

/* d := (p + t d) - capture, t the exit distance of the ray p + t d from the box [lo, hi] */
CLTEX_INLINE void reflect_box(real px, real py, real pz, real *dx, real *dy, real *dz,
                              real lx, real ly, real lz, real hx, real hy, real hz,
                              real cx, real cy, real cz)
{
    real x = *dx, y = *dy, z = *dz;
    real ex = x >= REAL_C(0.0) ? x : -x;
    real ey = y >= REAL_C(0.0) ? y : -y;
    real ez = z >= REAL_C(0.0) ? z : -z;
    real tx = ((x >= REAL_C(0.0) ? hx : lx) - px) / (ex > REAL_C(1e-20) ? x : REAL_C(1e-20));
    real ty = ((y >= REAL_C(0.0) ? hy : ly) - py) / (ey > REAL_C(1e-20) ? y : REAL_C(1e-20))
              + REAL_C(0.0) * tx;
    real tz = ((z >= REAL_C(0.0) ? hz : lz) - pz) / (ez > REAL_C(1e-20) ? z : REAL_C(1e-20))
              + REAL_C(0.0) * ty;
    tx = ex > REAL_C(1e-20) ? tx : REAL_C(1e30);
    ty = ey > REAL_C(1e-20) ? ty : REAL_C(1e30);
    tz = ez > REAL_C(1e-20) ? tz : REAL_C(1e30);
    real t = tx < ty ? tx : ty;
    t = t < tz ? t : tz;
    t = t > REAL_C(0.0) ? t : REAL_C(0.0);
    *dx = px + t * x - cx;
    *dy = py + t * y - cy + REAL_C(0.0) * *dx;
    *dz = pz + t * z - cz + REAL_C(0.0) * *dy;
}

#define REFLECT_BOX_ARGS real lx, real ly, real lz, real hx, real hy, real hz, \
                         real cx, real cy, real cz
#define REFLECT_BOX_PASS lx, ly, lz, hx, hy, hz, cx, cy, cz

/* The unit normal (a zero normal reads as +z), c = n . v and the mirror direction
 * r = 2 c n - v (not normalised) of normal (nx, ny, nz) and view v, in place. */
CLTEX_INLINE real reflect_mirror(real *nx, real *ny, real *nz, real vx, real vy, real vz,
                                 real *rx, real *ry, real *rz)
{
    *nz = (*nx == REAL_C(0.0) && *ny == REAL_C(0.0) && *nz == REAL_C(0.0)) ? REAL_C(1.0) : *nz;
    reflect_normalize(nx, ny, nz);
    real c = *nx * vx + *ny * vy + *nz * vz;
    *rx = REAL_C(2.0) * c * *nx - vx;
    *ry = REAL_C(2.0) * c * *ny - vy + REAL_C(0.0) * *rx;
    *rz = REAL_C(2.0) * c * *nz - vz + REAL_C(0.0) * *ry;
    return c;
}

/* The lookup directions of pixel k (planar inputs of plane size count). */
CLTEX_INLINE void reflect_pixel(real *o, int k, int count, __global const float *nrm,
                                        __global const float *view, __global const float *pos,
                                        __global const float *mask, __global const float *bg,
                                        real ior, REFLECT_BOX_ARGS)
{
    int hit = mask[k] > 0.5f;
    real nx = nrm[k], ny = nrm[count + k], nz = nrm[2 * count + k];
    real vx = view[k], vy = view[count + k], vz = view[2 * count + k];
    real rx, ry, rz;
    real c = reflect_mirror(&nx, &ny, &nz, vx, vy, vz, &rx, &ry, &rz);
#ifdef REFLECT_GLASS
    int inside = c < REAL_C(0.0);
    real eta = inside ? ior : REAL_C(1.0) / ior;
    real cs = inside ? -c : c;
    real sg = inside ? REAL_C(-1.0) : REAL_C(1.0);
    real kk = REAL_C(1.0) - eta * eta * (REAL_C(1.0) - cs * cs);
    int tir = kk < REAL_C(0.0);
    real ct = envmap_sqrt(tir ? REAL_C(0.0) : kk);
    real a = (eta * cs - ct) * sg;
    real tx = a * nx - eta * vx;
    real ty = a * ny - eta * vy + REAL_C(0.0) * tx;
    real tz = a * nz - eta * vz + REAL_C(0.0) * ty;
    real f0 = (ior - REAL_C(1.0)) / (ior + REAL_C(1.0));
    f0 *= f0;
    real cf = eta > REAL_C(1.0) ? ct : cs;
    real m = REAL_C(1.0) - cf;
    real m2 = m * m;
    real fr = f0 + (REAL_C(1.0) - f0) * m2 * m2 * m;
    fr = tir ? REAL_C(1.0) : fr;
    tx = tir ? rx : tx;
    ty = tir ? ry : ty;
    tz = tir ? rz : tz;
#else
    real tx = rx, ty = ry, tz = rz, fr = REAL_C(1.0);
#endif
#ifdef REFLECT_BOX
    real px = pos[k], py = pos[count + k], pz = pos[2 * count + k];
    reflect_box(px, py, pz, &rx, &ry, &rz, REFLECT_BOX_PASS);
#ifdef REFLECT_GLASS
    reflect_box(px, py, pz, &tx, &ty, &tz, REFLECT_BOX_PASS);
#endif
#endif
    reflect_normalize(&rx, &ry, &rz);
#ifdef REFLECT_GLASS
    reflect_normalize(&tx, &ty, &tz);
#else
    tx = rx; ty = ry; tz = rz;
#endif
#ifdef REFLECT_SKY
    real sx = bg[k], sy = bg[count + k], sz = bg[2 * count + k];
    reflect_normalize(&sx, &sy, &sz);
#else
    real sx = REAL_C(0.0), sy = REAL_C(0.0), sz = REAL_C(1.0);
#endif
    o[0] = hit ? rx : sx;
    o[1] = hit ? ry : sy;
    o[2] = hit ? rz : sz;
    o[3] = hit ? tx : sx;
    o[4] = hit ? ty : sy;
    o[5] = hit ? tz : sz;
    o[6] = hit ? fr : REAL_C(1.0);
    o[7] = hit ? REAL_C(1.0) : REAL_C(0.0);
}

#ifdef REFLECT_LOD
/* widen the chord footprints dr (reflection) and dt (refraction) by neighbour k2 */
CLTEX_INLINE void reflect_widen(const real *o, const real *q, real *dr, real *dt)
{
    real ax = o[0] - q[0], ay = o[1] - q[1], az = o[2] - q[2];
    real bx = o[3] - q[3], by = o[4] - q[4], bz = o[5] - q[5];
    real a = ax * ax + ay * ay + az * az;
    real b = bx * bx + by * by + bz * bz + REAL_C(0.0) * a;
    int same = o[7] == q[7];
    a = same ? a : REAL_C(0.0);
    b = same ? b : REAL_C(0.0);
    *dr = a > *dr ? a : *dr;
    *dt = b > *dt ? b : *dt;
}
#endif

#ifndef REFLECT_ADD   /* reflect_add's program holds it alone */
__kernel void reflect_shade(__global const envmap_texel *src, int n0, int n1, ENVMAP_M_ARGS,
                            __global const int *lv, int levels, real bias,
                            __global const float *nrm, __global const float *view,
                            __global const float *pos, __global const float *mask,
                            __global const float *bg, int w, int h, real refl, real ior,
                            REFLECT_BOX_ARGS, __global float *out)
{
    int ix = get_global_id(0), iy = get_global_id(1);
    int count = w * h;
    int k = iy * w + ix;
    real o[8], q[8];
    reflect_pixel(o, k, count, nrm, view, pos, mask, bg, ior, REFLECT_BOX_PASS);
    int hit = o[7] > REAL_C(0.5);
    real acc[ENV_C];
#pragma unroll
    for (int c = 0; c < ENV_C; ++c)
        acc[c] = REAL_C(0.0);
    real wr = hit ? refl * o[6] : REAL_C(1.0);
    real wt = hit ? refl * (REAL_C(1.0) - o[6]) : REAL_C(0.0);
#ifndef REFLECT_SKY
    wr = hit ? wr : REAL_C(0.0);
#endif
#ifdef REFLECT_LOD
    int xl = ix > 0 ? ix - 1 : ix, xr = ix < w - 1 ? ix + 1 : ix;
    int yu = iy > 0 ? iy - 1 : iy, yd = iy < h - 1 ? iy + 1 : iy;
    real dr = REAL_C(0.0), dt = REAL_C(0.0);
    reflect_pixel(q, iy * w + xl, count, nrm, view, pos, mask, bg, ior, REFLECT_BOX_PASS);
    reflect_widen(o, q, &dr, &dt);
    reflect_pixel(q, iy * w + xr, count, nrm, view, pos, mask, bg, ior, REFLECT_BOX_PASS);
    reflect_widen(o, q, &dr, &dt);
    reflect_pixel(q, yu * w + ix, count, nrm, view, pos, mask, bg, ior, REFLECT_BOX_PASS);
    reflect_widen(o, q, &dr, &dt);
    reflect_pixel(q, yd * w + ix, count, nrm, view, pos, mask, bg, ior, REFLECT_BOX_PASS);
    reflect_widen(o, q, &dr, &dt);
    dr = envmap_sqrt(dr);
    dt = envmap_sqrt(dt);
    real lr = envmap_cube_lambda(n0, levels, o[0], o[1], o[2], dr, bias);
    envmap_cube_trilinear(src, lv, n0, levels, o[0], o[1], o[2], lr, wr, acc);
#ifdef REFLECT_GLASS
    real lt = envmap_cube_lambda(n0, levels, o[3], o[4], o[5], dt, bias);
    envmap_cube_trilinear(src, lv, n0, levels, o[3], o[4], o[5], lt, wt, acc);
#endif
#else
    envmap_lookup(src, n0, n1, ENVMAP_M, o[0], o[1], o[2], wr, acc);
#ifdef REFLECT_GLASS
    envmap_lookup(src, n0, n1, ENVMAP_M, o[3], o[4], o[5], wt, acc);
#endif
#endif
#pragma unroll
    for (int c = 0; c < ENV_C; ++c)
        out[c * count + k] = (float)acc[c];
}
#endif

#ifdef REFLECT_ADD
/* reflect_add (the renderer's mirror and glossy terms, REFLECT_ADD builds only): in place
 * on colour planes `out` (3 x count) of the pixels of a device G-buffer `g` (planar,
 * cltex/gbuffer_device.py: view 12-14, mask 15, after `pad` values) with world normals
 * from `nrm` + `noff` (3 planes, unit; the G-buffer's own: nrm = g, noff = pad + 3 count),
 * each channel becomes
 *     out * keep + w env(r),   r = 2 (n.v) n - v in the environment's frame,
 * the world vectors turned by ENV_FROM_WORLD, (x, y, z) -> (x, z, -y) (cltex.render);
 * w = weight (a mirror's reflectivity), or with REFLECT_TABLE weight times the table
 * (33 values at n.v = 0, 1/32, ..., 1, linear between, clamped) at n.v: a glossy lobe's
 * energy (cltex.render_light.glossy). Misses (mask 0) keep out * keep. A 1-channel
 * environment adds its value to all three. Single-level lookups, no glass, no box. */
__kernel void reflect_add(__global const envmap_texel *src, int n0, int n1, ENVMAP_M_ARGS,
                          __global const float *g, int pad, __global const float *nrm,
                          int noff, int count, real keep, real weight,
                          __constant const float *table, __global float *out)
{
    int k = get_global_id(0);
    nrm += noff;
    __global const float *gb = g + pad;
    int hit = gb[15 * count + k] > 0.5f;
    real vx = gb[12 * count + k], vy = gb[14 * count + k], vz = -gb[13 * count + k];
    real nx = nrm[k], ny = nrm[2 * count + k], nz = -nrm[count + k];
    real rx, ry, rz;
    real c = reflect_mirror(&nx, &ny, &nz, vx, vy, vz, &rx, &ry, &rz);
    reflect_normalize(&rx, &ry, &rz);
    real w = weight;
#ifdef REFLECT_TABLE
    {
        real x = c > REAL_C(0.0) ? (c < REAL_C(1.0) ? c : REAL_C(1.0)) : REAL_C(0.0);
        x *= REAL_C(32.0);
        int i = (int)x;
        i = i < 31 ? i : 31;
        real f = x - (real)i;
        w *= (real)table[i] + f * ((real)table[i + 1] - (real)table[i]);
    }
#endif
    w = hit ? w : REAL_C(0.0);
    real acc[ENV_C];
#pragma unroll
    for (int ch = 0; ch < ENV_C; ++ch)
        acc[ch] = REAL_C(0.0);
    envmap_lookup(src, n0, n1, ENVMAP_M, rx, ry, rz, w, acc);
#pragma unroll
    for (int ch = 0; ch < 3; ++ch) {
        real a = acc[ENV_C >= 3 ? ch : 0];
        out[ch * count + k] = (float)((real)out[ch * count + k] * keep + a);
    }
}
#endif
