/* shade.cl: per-pixel Lambert + Blinn-Phong in linear light, sRGB-encoded output.
 *
 * For each light l with unit direction L towards it and radiance E (directional: E = colour;
 * point: E = colour / |x_l - p|^2), with n the (bumped) unit normal, V = view_dir,
 * H = normalize(L + V):
 *     c = albedo * ambient + sum_l E_l (albedo max(n . L, 0) + ks [n . L > 0] max(n . H, 0)^shininess)
 * then sRGB-encoded (IEC 61966-2-1) unless CLTEX_LINEAR_OUT; misses get the background.
 *
 * Build options: CLTEX_LIGHTS (count, the light loop unrolls), CLTEX_POINT_LIGHTS (bit l
 * set: light l is a point light; directional ones skip the per-pixel normalisation),
 * CLTEX_FACE_VIEWER (bump_shade, see bump.cl), CLTEX_ALBEDO 0 constant |
 * 1 planar per-pixel buffer (linear RGB) | 2 sRGB texture sampled at uv (bilinear, repeat),
 * CLTEX_AMBIENT_SH (the ambient term is the environment's diffuse light, albedo E(n) / pi,
 * E the SH9 irradiance of kernels/ibl.h from 27 constants after the lights),
 * CLTEX_SHADOWED (bit l set: light l's term is multiplied by plane l of `vis`, its
 * visibility from cltex/shadow.py's lookup, 1 lit, 0 in shadow),
 * CLTEX_LINEAR_OUT, CLTEX_BUMP_SHADE (the bump_shade kernels, which include bump.cl: a
 * program of the plain shade kernel compiles none of bump.cl's kernels). Lights: 8 floats each: type (0 directional, 1 point), x, y, z
 * (direction towards the light, unit; or position), r, g, b, unused.
 * g: the device G-buffer (cltex.bump.device_gbuffer: `pad` leading values, then planes
 * 0-2 position, 3-5 normal, ..., 12-14 view, 15 mask, 16-17 u, v).
 * bump_shade: bump_normals (bump.cl) and shade fused, for render(): the normal never
 * leaves registers. Both kernels vectorise (POCL_VECTORIZER_REMARKS=1: "vectorized loop
 * (vectorization width: 8"); the texture albedo's three fetches are linked by CLTEX_AFTER,
 * which SLP otherwise pairs (see color.h).
 */
#define CLTEX_WRAP 0
#ifdef CLTEX_BUMP_SHADE
#include "bump.cl"
#else
#include "color.h"
#endif
#ifdef CLTEX_AMBIENT_SH
#include "ibl.h"
#endif

#ifndef CLTEX_LIGHTS
#define CLTEX_LIGHTS 1
#endif
#ifndef CLTEX_ALBEDO
#define CLTEX_ALBEDO 0
#endif
#ifndef CLTEX_POINT_LIGHTS
#define CLTEX_POINT_LIGHTS 0        /* bit l set: light l is a point light */
#endif
#ifndef CLTEX_SHADOWED
#define CLTEX_SHADOWED 0            /* bit l set: light l's term times its visibility plane */
#endif

#define CLTEX_SHADE_PARAMS                                                                 \
    __global const float *alb, int tw, int th, __constant const float *lights,             \
    __global const float *vis,                     /* CLTEX_LIGHTS planes of visibility */ \
    float ar, float ag, float ab,                          /* constant albedo (linear) */  \
    float amb_r, float amb_g, float amb_b, float ks, float shininess,                      \
    float bg_r, float bg_g, float bg_b
#define CLTEX_SHADE_ARGS alb, tw, th, lights, vis, ar, ag, ab, amb_r, amb_g, amb_b, ks, shininess, \
    bg_r, bg_g, bg_b

/* The shaded colour of pixel i (g already offset by its pad) with unit normal n. */
CLTEX_INLINE void cltex_shade_pixel(__global const float *g, int npix, int i,
                                    float nx, float ny, float nz, CLTEX_SHADE_PARAMS,
                                    __global float *out)
{
    float px = g[i], py = g[npix + i], pz = g[2 * npix + i];
    float vx = g[12 * npix + i], vy = g[13 * npix + i], vz = g[14 * npix + i];
    float m = g[15 * npix + i];
#if CLTEX_ALBEDO == 1
    ar = alb[i]; ag = alb[npix + i]; ab = alb[2 * npix + i];
#elif CLTEX_ALBEDO == 2
    {   /* one set of taps for the three planes; each plane's fetch after the previous */
        float u = g[16 * npix + i], v = g[17 * npix + i];
        int o00, o01, o10, o11;
        float fx, fy;
        cltex_bilinear_taps(tw, th, u, v, &o00, &o01, &o10, &o11, &fx, &fy);
        int plane = tw * th;
        ar = cltex_srgb_to_linear(cltex_bilinear_fetch(alb, o00, o01, o10, o11, fx, fy, fy));
        ag = cltex_srgb_to_linear(cltex_bilinear_fetch(alb + plane, o00, o01, o10, o11, fx, fy, ar));
        ab = cltex_srgb_to_linear(cltex_bilinear_fetch(alb + 2 * plane, o00, o01, o10, o11, fx, fy, ag));
    }
#endif
#ifdef CLTEX_AMBIENT_SH
    /* the environment's irradiance at n (SH9, kernels/ibl.h), already divided by pi: the
     * 27 constants follow the lights in `lights` */
    float er, eg, eb;
    cltex_sh9_irradiance(lights + 8 * CLTEX_LIGHTS, nx, ny, nz, &er, &eg, &eb);
    float cr = ar * er, cg = ag * eg, cb = ab * eb;
#else
    float cr = ar * amb_r, cg = ag * amb_g, cb = ab * amb_b;
#endif
#pragma unroll
    for (int l = 0; l < CLTEX_LIGHTS; ++l) {
        __constant const float *L = lights + 8 * l;
        float lx = L[1], ly = L[2], lz = L[3], fall = 1.0f;      /* directional: unit already */
        if ((CLTEX_POINT_LIGHTS >> l) & 1) {                    /* point (a constant per build) */
            lx -= px; ly -= py; lz -= pz;
            float d2 = lx * lx + ly * ly + lz * lz;
            float inv = cltex_rsqrt(d2 > 1e-30f ? d2 : 1e-30f);
            lx *= inv; ly *= inv; lz *= inv;
            fall = inv * inv;                                   /* inverse square */
        }
        if ((CLTEX_SHADOWED >> l) & 1)                          /* a constant per build */
            fall *= vis[l * npix + i];
        float hx = lx + vx, hy = ly + vy, hz = lz + vz;
        float hl = hx * hx + hy * hy + hz * hz;
        float hk = cltex_rsqrt(hl > 1e-30f ? hl : 1e-30f);
        float ndl = nx * lx + ny * ly + nz * lz;
        float ndh = (nx * hx + ny * hy + nz * hz) * hk;
        ndl = ndl > 0.0f ? ndl : 0.0f;
        ndh = ndh > 0.0f ? ndh : 0.0f;
        float spec = ndl > 0.0f ? ks * cltex_powf(ndh, shininess) : 0.0f;
        cr += fall * L[4] * (ar * ndl + spec);
        cg += fall * L[5] * (ag * ndl + spec);
        cb += fall * L[6] * (ab * ndl + spec);
    }
#ifndef CLTEX_LINEAR_OUT
    cr = cltex_linear_to_srgb(cr);
    cg = cltex_linear_to_srgb(cg);
    cb = cltex_linear_to_srgb(cb);
#endif
    int hit = m > 0.5f;
    out[i] = hit ? cr : bg_r;
    out[npix + i] = hit ? cg : bg_g;
    out[2 * npix + i] = hit ? cb : bg_b;
}

/* Shading with given normals: 3 planes from nrm + noff (the G-buffer's own normals are
 * planes 3-5 of g: nrm = g, noff = pad + 3 w h; no copy of them). */
__kernel void shade(__global const float *g, int pad, __global const float *nrm, int noff,
                    int w, int h, CLTEX_SHADE_PARAMS, __global float *out)
{
    int col = get_global_id(0), row = get_global_id(1);
    int npix = w * h;
    int i = row * w + col;
    nrm += noff;
    float nx = nrm[i], ny = nrm[npix + i], nz = nrm[2 * npix + i];
    cltex_shade_pixel(g + pad, npix, i, nx, ny, nz, CLTEX_SHADE_ARGS, out);
}

#ifdef CLTEX_BUMP_SHADE
/* Bump mapping and shading in one pass (hd: the height planes of bump_derivs), regular
 * frames only; then bump_shade_fix over the listed pixels (see bump_normals_fix). */
__kernel void bump_shade(__global const float *g, __global const float *hd, int pad, int w,
                         int h, float strength, int face_viewer, CLTEX_SHADE_PARAMS,
                         __global float *out)
{
    int col = get_global_id(0), row = get_global_id(1);
    int npix = w * h;
    float nx, ny, nz;
    cltex_bump_normal(g + pad, hd + pad, w, h, npix, col, row, strength, CLTEX_FACE(face_viewer), 0, &nx, &ny, &nz);
    cltex_shade_pixel(g + pad, npix, row * w + col, nx, ny, nz, CLTEX_SHADE_ARGS, out);
}

__kernel void bump_shade_fix(__global const float *g, __global const float *hd, int pad, int w,
                             int h, float strength, int face_viewer, CLTEX_SHADE_PARAMS,
                             __global const int *idx, __global float *out)
{
    int i = idx[get_global_id(0)];
    int npix = w * h;
    float nx, ny, nz;
    cltex_bump_normal(g + pad, hd + pad, w, h, npix, i % w, i / w, strength, CLTEX_FACE(face_viewer), 1, &nx, &ny, &nz);
    cltex_shade_pixel(g + pad, npix, i, nx, ny, nz, CLTEX_SHADE_ARGS, out);
}
#endif

/* IEC 61966-2-1 encode (color.h) of linear values src times `gain` (the camera's
 * exposure, 2^EV) into dst, one value per work-item: the renderer's output, band by band
 * (cltex/render_output.py). */
__kernel void srgb_encode(__global const float *src, __global float *dst, float gain)
{
    int i = get_global_id(0);
    dst[i] = cltex_linear_to_srgb(src[i] * gain);
}

/* The same encode into 8-bit PNG levels (color.h cltex_unorm8: imageio.to_unorm's
 * rounding, exactly): cltex render's PNG rows come from the kernel as they are stored. */
__kernel void srgb_encode_unorm8(__global const float *src, __global uchar *dst, float gain)
{
    int i = get_global_id(0);
    dst[i] = cltex_unorm8(cltex_linear_to_srgb(src[i] * gain));
}
