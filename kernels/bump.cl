/* bump.cl: Blinn (1978) bump mapping on a planar G-buffer, and normal-map baking.
 *
 * Blinn's perturbed normal, for p(u, v), n = p_u x p_v and height s d(u, v):
 *     n' = n + s (d_u (n x p_v) - d_v (n x p_u)) / |n|          (note the minus sign)
 * evaluated here in the equivalent surface-gradient form (Mikkelsen 2010), with N the
 * unit geometric normal and det = (p_u x p_v) . N the signed area of the uv frame:
 *     g  = (d_u (p_v x N) + d_v (N x p_u)) / det,   n' = normalize(N - s g)
 * (g . p_u = d_u, g . p_v = d_v, g . N = 0; the same as Blinn's n' / |n| when det > 0,
 * and right for mirrored uv, det < 0). Where the frame degenerates (|det| small against
 * |p_u|^2 + |p_v|^2: uv-sphere poles, zero-area uv) g comes from screen-space
 * differences of position and height instead, which need no tangents (Mikkelsen 2010):
 *     R1 = sy x N, R2 = N x sx, g = (dh_x R1 + dh_y R2) / (sx . R1),
 * sx, sy the position differences to a neighbouring hit pixel, dh_x, dh_y the height's.
 *
 * Build options: CLTEX_SCHEME 0 backward | 1 forward | 2 central | 3 Sobel | 4 Scharr,
 * CLTEX_FILTER 0 bilinear | 1 bicubic, CLTEX_WRAP (color.h), CLTEX_FP64.
 * No kernel has a bounds check (an early exit stops PoCL's vectoriser): the host launches
 * exactly the needed size, a multiple of 16 plus a tail launch at an offset.
 */
#include "color.h"

#ifndef CLTEX_SCHEME
#define CLTEX_SCHEME 2
#endif
#ifndef CLTEX_FILTER
#define CLTEX_FILTER 0
#endif

#if CLTEX_FILTER == 0
#define CLTEX_SAMPLE(u, v) cltex_bilinear(tex, tw, th, (u), (v))
#else
#define CLTEX_SAMPLE(u, v) cltex_bicubic(tex, tw, th, (u), (v))
#endif

/* Pass 1 (height textures): height h and its derivatives d_u, d_v at each pixel's uv,
 * from filtered samples one texel (1/tw in u, 1/th in v) apart, divided by the texel size. */
__kernel void bump_derivs(__global const float *tex, int tw, int th,
                          __global const real *uv, int npix,
                          __global real *hd)
{
    int i = get_global_id(0);
    real u = uv[i], v = uv[npix + i];
    real hu = REAL_C(1.0) / (real)tw, hv = REAL_C(1.0) / (real)th;
    real c = CLTEX_SAMPLE(u, v);
    real du, dv;
#if CLTEX_SCHEME == 0
    du = (c - CLTEX_SAMPLE(u - hu, v)) * (real)tw;
    dv = (c - CLTEX_SAMPLE(u, v - hv)) * (real)th;
#elif CLTEX_SCHEME == 1
    du = (CLTEX_SAMPLE(u + hu, v) - c) * (real)tw;
    dv = (CLTEX_SAMPLE(u, v + hv) - c) * (real)th;
#elif CLTEX_SCHEME == 2
    du = (CLTEX_SAMPLE(u + hu, v) - CLTEX_SAMPLE(u - hu, v)) * (REAL_C(0.5) * (real)tw);
    dv = (CLTEX_SAMPLE(u, v + hv) - CLTEX_SAMPLE(u, v - hv)) * (REAL_C(0.5) * (real)th);
#else
#if CLTEX_SCHEME == 3
    const real wc = REAL_C(0.5), we = REAL_C(0.25);       /* Sobel 1/8 [1 2 1] x [-1 0 1] */
#else
    const real wc = REAL_C(0.625), we = REAL_C(0.1875);   /* Scharr 1/32 [3 10 3] x [-1 0 1] */
#endif
    real pp = CLTEX_SAMPLE(u + hu, v + hv), pm = CLTEX_SAMPLE(u + hu, v - hv);
    real mp = CLTEX_SAMPLE(u - hu, v + hv), mm = CLTEX_SAMPLE(u - hu, v - hv);
    real cp = CLTEX_SAMPLE(u, v + hv), cm = CLTEX_SAMPLE(u, v - hv);
    real pc = CLTEX_SAMPLE(u + hu, v), mc = CLTEX_SAMPLE(u - hu, v);
    du = (wc * (pc - mc) + we * ((pp - mp) + (pm - mm))) * (REAL_C(0.5) * (real)tw);
    dv = (wc * (cp - cm) + we * ((pp - pm) + (mp - mm))) * (REAL_C(0.5) * (real)th);
#endif
    hd[i] = c;                 /* planes h, d_u, d_v */
    hd[npix + i] = du;
    hd[2 * npix + i] = dv;
}

/* Pass 2: the perturbed normal per pixel. g: planar G-buffer, planes
 *   0-2 position, 3-5 normal, 6-8 p_u, 9-11 p_v, 12-14 view_dir, 15 mask,
 * each npix = w * h values; hd: planes h, d_u, d_v. Writes 3 planes of n' (0 on a miss).
 * face_viewer != 0 bends n' with n' . V < 0 to n' + (0.01 - n' . V) V, normalised. */
__kernel void bump_normals(__global const real *g, __global const real *hd, int w, int h,
                           real strength, int face_viewer, __global real *out)
{
    int col = get_global_id(0), row = get_global_id(1);
    int npix = w * h;
    int i = row * w + col;
    real nx = g[3 * npix + i], ny = g[4 * npix + i], nz = g[5 * npix + i];
    real ux = g[6 * npix + i], uy = g[7 * npix + i], uz = g[8 * npix + i];
    real vx = g[9 * npix + i], vy = g[10 * npix + i], vz = g[11 * npix + i];
    real m = g[15 * npix + i];
    real du = hd[npix + i], dv = hd[2 * npix + i];

    /* regular frame: g = (d_u (p_v x N) + d_v (N x p_u)) / det */
    real ax = vy * nz - vz * ny, ay = vz * nx - vx * nz, az = vx * ny - vy * nx;   /* p_v x N */
    real bx = ny * uz - nz * uy, by = nz * ux - nx * uz, bz = nx * uy - ny * ux;   /* N x p_u */
    real det = ux * ax + uy * ay + uz * az;                                        /* (p_u x p_v) . N */
    real scale = ux * ux + uy * uy + uz * uz + vx * vx + vy * vy + vz * vz;
    int regular = cltex_abs(det) > REAL_C(1e-3) * scale;
    real inv = regular ? REAL_C(1.0) / det : REAL_C(0.0);
    real gx = (du * ax + dv * bx) * inv, gy = (du * ay + dv * by) * inv, gz = (du * az + dv * bz) * inv;

    /* degenerate frame: screen-space surface gradient from hit neighbours */
    int cr = col + 1 < w ? i + 1 : i, cl = col > 0 ? i - 1 : i;
    int rd = row + 1 < h ? i + w : i, ru = row > 0 ? i - w : i;
    int xa = g[15 * npix + cr] > REAL_C(0.5) ? cr : i, xb = xa == i ? cl : i;   /* forward, else backward */
    xb = g[15 * npix + xb] > REAL_C(0.5) ? xb : i;
    int ya = g[15 * npix + rd] > REAL_C(0.5) ? rd : i, yb = ya == i ? ru : i;
    yb = g[15 * npix + yb] > REAL_C(0.5) ? yb : i;
    real sxx = g[xa] - g[xb], sxy = g[npix + xa] - g[npix + xb], sxz = g[2 * npix + xa] - g[2 * npix + xb];
    real syx = g[ya] - g[yb], syy = g[npix + ya] - g[npix + yb], syz = g[2 * npix + ya] - g[2 * npix + yb];
    real dhx = hd[xa] - hd[xb], dhy = hd[ya] - hd[yb];
    real r1x = syy * nz - syz * ny, r1y = syz * nx - syx * nz, r1z = syx * ny - syy * nx;   /* sy x N */
    real r2x = ny * sxz - nz * sxy, r2y = nz * sxx - nx * sxz, r2z = nx * sxy - ny * sxx;   /* N x sx */
    real sdet = sxx * r1x + sxy * r1y + sxz * r1z;
    real sarea = sxx * sxx + sxy * sxy + sxz * sxz + syx * syx + syy * syy + syz * syz;
    real sinv = cltex_abs(sdet) > REAL_C(1e-6) * sarea && sarea > REAL_C(0.0) ? REAL_C(1.0) / sdet : REAL_C(0.0);
    gx = regular ? gx : (dhx * r1x + dhy * r2x) * sinv;
    gy = regular ? gy : (dhx * r1y + dhy * r2y) * sinv;
    gz = regular ? gz : (dhx * r1z + dhy * r2z) * sinv;

    /* zero gradient (constant height, strength 0): N is returned as it is, bit for bit */
    int flat = strength == REAL_C(0.0) || (gx == REAL_C(0.0) && gy == REAL_C(0.0) && gz == REAL_C(0.0));
    real px = nx - strength * gx, py = ny - strength * gy, pz = nz - strength * gz;
    real len2 = px * px + py * py + pz * pz;
    real k = flat || !(len2 > REAL_C(0.0)) ? REAL_C(1.0) : cltex_rsqrt(len2);
    px *= k; py *= k; pz *= k;

    real wx = g[12 * npix + i], wy = g[13 * npix + i], wz = g[14 * npix + i];
    real nv = px * wx + py * wy + pz * wz;
    int bent = face_viewer != 0 && nv < REAL_C(0.0);
    real bend = bent ? REAL_C(0.01) - nv : REAL_C(0.0);
    px += bend * wx; py += bend * wy; pz += bend * wz;
    len2 = px * px + py * py + pz * pz;
    k = bent && len2 > REAL_C(0.0) ? cltex_rsqrt(len2) : REAL_C(1.0);
    int hit = m > REAL_C(0.5);
    out[i] = hit ? px * k : REAL_C(0.0);
    out[npix + i] = hit ? py * k : REAL_C(0.0);
    out[2 * npix + i] = hit ? pz * k : REAL_C(0.0);
}

/* Normal-map baking from an (h, w) height image, tangent space with +X right (u), +Y up
 * (v, towards row 0), +Z out: n = normalize(-sx su dh/du, -sy sv dh/dv, 1), RGB = (n + 1)/2,
 * su = strength * w and sv = strength * h turn texel differences into derivatives;
 * sx, sy = +-1 carry invert-X and the DirectX / invert-Y green flips.
 * Work item (j, r): row r, columns CLTEX_PIX j .. CLTEX_PIX j + CLTEX_PIX - 1 (the host
 * covers the last partial group with a launch at CLTEX_PIX = 1). Output: planar R, G, B
 * (interleaved RGB stores measured 28% of copy bandwidth, planar ones more). */
#ifndef CLTEX_PIX
#define CLTEX_PIX 1
#endif
__kernel void normal_map(__global const float *hgt, int w, int h, float su, float sv,
                         int col0, __global float *rgb)
{
    int r = get_global_id(1);
    int rc = r * w, npix = w * h;
    int rn = (r > 0 ? r - 1 : cltex_wrap(-1, h)) * w;
    int rs = (r + 1 < h ? r + 1 : cltex_wrap(h, h)) * w;   /* north is up */
    int base = col0 + CLTEX_PIX * get_global_id(0);
#if CLTEX_PIX > 1
#pragma unroll
#endif
    for (int k = 0; k < CLTEX_PIX; ++k) {
        int c = base + k;
        int cw = c > 0 ? c - 1 : cltex_wrap(-1, w), ce = c + 1 < w ? c + 1 : cltex_wrap(w, w);
#if CLTEX_SCHEME == 0
        float dx = hgt[rc + c] - hgt[rc + cw];
        float dy = hgt[rc + c] - hgt[rs + c];
#elif CLTEX_SCHEME == 1
        float dx = hgt[rc + ce] - hgt[rc + c];
        float dy = hgt[rn + c] - hgt[rc + c];
#elif CLTEX_SCHEME == 2
        float dx = 0.5f * (hgt[rc + ce] - hgt[rc + cw]);
        float dy = 0.5f * (hgt[rn + c] - hgt[rs + c]);
#else
#if CLTEX_SCHEME == 3
        const float wc = 0.25f, we = 0.125f;
#else
        const float wc = 0.3125f, we = 0.09375f;
#endif
        float ne = hgt[rn + ce], nw = hgt[rn + cw], se = hgt[rs + ce], sw = hgt[rs + cw];
        float dx = wc * (hgt[rc + ce] - hgt[rc + cw]) + we * ((ne - nw) + (se - sw));
        float dy = wc * (hgt[rn + c] - hgt[rs + c]) + we * ((ne - se) + (nw - sw));
#endif
        float x = -su * dx, y = -sv * dy;
        float k2 = cltex_rsqrt(x * x + y * y + 1.0f);
        int o = rc + c;
        rgb[o] = 0.5f + 0.5f * x * k2;                 /* planar: R, G, B planes of w h */
        rgb[npix + o] = 0.5f + 0.5f * y * k2;
        rgb[2 * npix + o] = 0.5f + 0.5f * k2;
    }
}

/* A plain copy, timed by bench/bump.py as this machine's attainable bandwidth. */
__kernel void copy_f32(__global const float *src, __global float *dst)
{
    int i = get_global_id(0);
    dst[i] = src[i];
}
