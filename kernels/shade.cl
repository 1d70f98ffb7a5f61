/* shade.cl: per-pixel Lambert + Blinn-Phong in linear light, sRGB-encoded output.
 *
 * For each light l with unit direction L towards it and radiance E (directional: E = colour;
 * point: E = colour / |x_l - p|^2), with n the (bumped) unit normal, V = view_dir,
 * H = normalize(L + V):
 *     c = albedo * ambient + sum_l E_l (albedo max(n . L, 0) + ks [n . L > 0] max(n . H, 0)^shininess)
 * then sRGB-encoded (IEC 61966-2-1) unless CLTEX_LINEAR_OUT; misses get the background.
 *
 * Build options: CLTEX_LIGHTS (count, the light loop unrolls), CLTEX_ALBEDO 0 constant |
 * 1 planar per-pixel buffer (linear RGB) | 2 sRGB texture sampled at uv (bilinear, repeat),
 * CLTEX_LINEAR_OUT. Lights: 8 floats each: type (0 directional, 1 point), x, y, z
 * (direction towards the light, unit; or position), r, g, b, unused.
 * g: the packed G-buffer (cltex.bump.pack_gbuffer planes: 0-2 position, 12-14 view, 15 mask).
 */
#define CLTEX_WRAP 0
#include "color.h"

#ifndef CLTEX_LIGHTS
#define CLTEX_LIGHTS 1
#endif
#ifndef CLTEX_ALBEDO
#define CLTEX_ALBEDO 0
#endif

__kernel void shade(__global const float *g, __global const float *nrm, __global const float *alb,
                    __global const float *uvb, int tw, int th,
                    __constant const float *lights, int w, int h,
                    float ar, float ag, float ab,          /* constant albedo (linear) */
                    float amb_r, float amb_g, float amb_b, float ks, float shininess,
                    float bg_r, float bg_g, float bg_b, __global float *out)
{
    int col = get_global_id(0), row = get_global_id(1);
    int npix = w * h;
    int i = row * w + col;
    float px = g[i], py = g[npix + i], pz = g[2 * npix + i];
    float vx = g[12 * npix + i], vy = g[13 * npix + i], vz = g[14 * npix + i];
    float m = g[15 * npix + i];
    float nx = nrm[i], ny = nrm[npix + i], nz = nrm[2 * npix + i];
#if CLTEX_ALBEDO == 1
    ar = alb[i]; ag = alb[npix + i]; ab = alb[2 * npix + i];
#elif CLTEX_ALBEDO == 2
    {
        float u = uvb[i], v = uvb[npix + i];
        ar = cltex_srgb_to_linear(cltex_bilinear(alb, tw, th, u, v));
        ag = cltex_srgb_to_linear(cltex_bilinear(alb + tw * th, tw, th, u, v));
        ab = cltex_srgb_to_linear(cltex_bilinear(alb + 2 * tw * th, tw, th, u, v));
    }
#endif
    float cr = ar * amb_r, cg = ag * amb_g, cb = ab * amb_b;
#pragma unroll
    for (int l = 0; l < CLTEX_LIGHTS; ++l) {
        __constant const float *L = lights + 8 * l;
        float point = L[0];
        float lx = L[1] - point * px, ly = L[2] - point * py, lz = L[3] - point * pz;
        float d2 = lx * lx + ly * ly + lz * lz;
        float inv = cltex_rsqrt(d2 > 1e-30f ? d2 : 1e-30f);
        lx *= inv; ly *= inv; lz *= inv;
        float fall = point > 0.5f ? inv * inv : 1.0f;          /* inverse square for points */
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
