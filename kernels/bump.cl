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
 * CLTEX_FILTER 0 bilinear | 1 bicubic, CLTEX_WRAP (color.h), CLTEX_FP64, CLTEX_FACE_VIEWER
 * (0 / 1: the face_viewer argument as a constant), CLTEX_PIX. The G-buffer's upload and
 * its degenerate-frame list are kernels/gbuffer_device.cl.
 * No kernel has a bounds check (an early exit stops PoCL's vectoriser): the host launches
 * exactly the needed size, a multiple of the local size plus a tail launch at an offset.
 * PoCL vectorises every kernel here but normal_map at CLTEX_PIX > 1, which is written in
 * explicit vectors (`python bench/bump.py --vectorization`: "vectorized
 * loop (vectorization width: 8" for float, 4 for double): scalar code, no builtin calls, no
 * branch around a load, and CLTEX_AFTER (color.h) where LLVM's SLP pass would otherwise pair
 * two isomorphic chains (the x and y texel index chains; the regular and screen-space
 * frames of bump_normals). That choice of SLP's is a knife edge: check after any edit.
 */
#include "color.h"

#ifndef CLTEX_SCHEME
#define CLTEX_SCHEME 2
#endif
#ifndef CLTEX_FILTER
#define CLTEX_FILTER 0
#endif

/* Device layout (cltex.gbuffer_device.device_gbuffer): g holds 18 planes of npix = w h values
 * after `pad` (>= w) leading values,
 *   0-2 position, 3-5 normal, 6-8 p_u, 9-11 p_v, 12-14 view_dir, 15 mask, 16-17 u, v;
 * hd holds the planes h, d_u, d_v, also after `pad` leading values. The pads keep the
 * neighbour loads g[i - w], g[i - 1] of pixel 0's row in bounds: neighbours are loaded
 * unconditionally (plain vector loads) and selected, never gathered at a chosen index. */

/* Pass 1 (height textures): height h and its derivatives d_u, d_v at each pixel's uv,
 * from filtered samples one texel (1/tw in u, 1/th in v) apart, divided by the texel size.
 * Samples a whole number of texels apart share their fractions fx, fy: they are blends of
 * one footprint around the centre sample (rows R_k = row y0 + k, columns C_k = x0 + k,
 * wrapped), so the footprint's indices are computed once and each texel is loaded once
 * (central bilinear: 12 texels, not 4 x 4 + 4). A sample (a, b) texels off the centre
 * (+a right, +b down: v + hv is b = -1) is written S(a, b). */
#define CLTEX_T(r, c) ((real)tex[(r) + (c)])   /* r: row offset (row * tw), c: column */

#if !defined(CLTEX_ENTRY) || defined(CLTEX_ENTRY_DERIVS)
__kernel void bump_derivs(__global const float *tex, int tw, int th,
                          __global const real *g, int pad, int npix, __global real *hd)
{
    int i = get_global_id(0);
    g += pad;
    hd += pad;
    real u = g[16 * npix + i];
    real v = g[17 * npix + i];
    real fw = (real)tw, fh = (real)th;
    int t, tm;
    real x = u * fw - REAL_C(0.5);
    real x0 = cltex_floor(x);
    real fx = x - x0;
    int C0 = cltex_wrap_first((int)x0, tw, &t);
    tm = t;
    int C1 = cltex_wrap_next(C0, tw, &t);
    int C2 = cltex_wrap_next(C1, tw, &t);
    int Cm = cltex_wrap_prev(C0, tw, &tm);
#if CLTEX_FILTER == 1
    int C3 = cltex_wrap_next(C2, tw, &t);      /* bicubic: one more texel each way */
    int Cm2 = cltex_wrap_prev(Cm, tw, &tm);
#endif
    real y = (REAL_C(1.0) - v) * fh - REAL_C(0.5) + CLTEX_AFTER(fx + (real)Cm);   /* after x (SLP) */
    real y0 = cltex_floor(y);
    real fy = y - y0;
    int R0 = cltex_wrap_first((int)y0, th, &t);
    tm = t;
    int R1 = cltex_wrap_next(R0, th, &t);
    int R2 = cltex_wrap_next(R1, th, &t);
    int Rm = cltex_wrap_prev(R0, th, &tm);
#if CLTEX_FILTER == 1
    int R3 = cltex_wrap_next(R2, th, &t) * tw;
    int Rm2 = cltex_wrap_prev(Rm, th, &tm) * tw;
#endif
    R0 *= tw; R1 *= tw; R2 *= tw; Rm *= tw;

#if CLTEX_FILTER == 0
    /* row r blended between columns a and a + 1 of the footprint, then two rows */
#define CLTEX_ROW(r, ca, cb) (CLTEX_T(r, ca) + fx * (CLTEX_T(r, cb) - CLTEX_T(r, ca)))
#define CLTEX_COL(top, bot) ((top) + fy * ((bot) - (top)))
    real m00 = CLTEX_ROW(R0, C0, C1), m10 = CLTEX_ROW(R1, C0, C1);
    real c = CLTEX_COL(m00, m10);
#if CLTEX_SCHEME != 0
    real e0 = CLTEX_ROW(R0, C1, C2), e1 = CLTEX_ROW(R1, C1, C2);
    real mn = CLTEX_ROW(Rm, C0, C1);
#define CLTEX_S_E CLTEX_COL(e0, e1)                /* S(+1, 0) */
#define CLTEX_S_N CLTEX_COL(mn, m00)               /* S(0, -1) */
#endif
#if CLTEX_SCHEME != 1
    real w0 = CLTEX_ROW(R0, Cm, C0), w1 = CLTEX_ROW(R1, Cm, C0);
    real ms = CLTEX_ROW(R2, C0, C1);
#define CLTEX_S_W CLTEX_COL(w0, w1)                /* S(-1, 0) */
#define CLTEX_S_S CLTEX_COL(m10, ms)               /* S(0, +1) */
#endif
#if CLTEX_SCHEME >= 3
    real en = CLTEX_ROW(Rm, C1, C2), es = CLTEX_ROW(R2, C1, C2);
    real wn = CLTEX_ROW(Rm, Cm, C0), ws = CLTEX_ROW(R2, Cm, C0);
#define CLTEX_S_EN CLTEX_COL(en, e0)
#define CLTEX_S_ES CLTEX_COL(e1, es)
#define CLTEX_S_WN CLTEX_COL(wn, w0)
#define CLTEX_S_WS CLTEX_COL(w1, ws)
#endif

#else
    /* bicubic (Catmull-Rom): samples are ref + sum over 4 rows of 4-column windows,
     * offsets from the centre's nearest texel ref (a constant texture comes back exactly) */
    CLTEX_CR_WEIGHTS(fx, a0, a1, a2, a3)
    CLTEX_CR_WEIGHTS(fy, b0, b1, b2, b3)
    real ref = CLTEX_T(R0, C0);
#define CLTEX_ROW4(r, ca, cb, cc, cd) (a0 * (CLTEX_T(r, ca) - ref) + a1 * (CLTEX_T(r, cb) - ref) \
                                     + a2 * (CLTEX_T(r, cc) - ref) + a3 * (CLTEX_T(r, cd) - ref))
#define CLTEX_W0(r) CLTEX_ROW4(r, Cm, C0, C1, C2)  /* window of the centre column */
#define CLTEX_WE(r) CLTEX_ROW4(r, C0, C1, C2, C3)  /* one texel right */
#define CLTEX_WW(r) CLTEX_ROW4(r, Cm2, Cm, C0, C1) /* one texel left */
#define CLTEX_COL4(p, q, s_, z) (ref + (b0 * (p) + b1 * (q) + b2 * (s_) + b3 * (z)))
    real k0m = CLTEX_W0(Rm), k00 = CLTEX_W0(R0), k01 = CLTEX_W0(R1), k02 = CLTEX_W0(R2);
    real c = CLTEX_COL4(k0m, k00, k01, k02);
#if CLTEX_SCHEME != 0
    real kem = CLTEX_WE(Rm), ke0 = CLTEX_WE(R0), ke1 = CLTEX_WE(R1), ke2 = CLTEX_WE(R2);
    real k0n = CLTEX_W0(Rm2);
#define CLTEX_S_E CLTEX_COL4(kem, ke0, ke1, ke2)
#define CLTEX_S_N CLTEX_COL4(k0n, k0m, k00, k01)
#endif
#if CLTEX_SCHEME != 1
    real kwm = CLTEX_WW(Rm), kw0 = CLTEX_WW(R0), kw1 = CLTEX_WW(R1), kw2 = CLTEX_WW(R2);
    real k0s = CLTEX_W0(R3);
#define CLTEX_S_W CLTEX_COL4(kwm, kw0, kw1, kw2)
#define CLTEX_S_S CLTEX_COL4(k00, k01, k02, k0s)
#endif
#if CLTEX_SCHEME >= 3
    real ken = CLTEX_WE(Rm2), kes = CLTEX_WE(R3), kwn = CLTEX_WW(Rm2), kws = CLTEX_WW(R3);
#define CLTEX_S_EN CLTEX_COL4(ken, kem, ke0, ke1)
#define CLTEX_S_ES CLTEX_COL4(ke0, ke1, ke2, kes)
#define CLTEX_S_WN CLTEX_COL4(kwn, kwm, kw0, kw1)
#define CLTEX_S_WS CLTEX_COL4(kw0, kw1, kw2, kws)
#endif
#endif

    real du, dv;
#if CLTEX_SCHEME == 0
    du = (c - CLTEX_S_W) * fw;
    dv = (c - CLTEX_S_S) * fh;
#elif CLTEX_SCHEME == 1
    du = (CLTEX_S_E - c) * fw;
    dv = (CLTEX_S_N - c) * fh;
#elif CLTEX_SCHEME == 2
    du = (CLTEX_S_E - CLTEX_S_W) * (REAL_C(0.5) * fw);
    dv = (CLTEX_S_N - CLTEX_S_S) * (REAL_C(0.5) * fh);
#else
#if CLTEX_SCHEME == 3
    const real wc = REAL_C(0.5), we = REAL_C(0.25);       /* Sobel 1/8 [1 2 1] x [-1 0 1] */
#else
    const real wc = REAL_C(0.625), we = REAL_C(0.1875);   /* Scharr 1/32 [3 10 3] x [-1 0 1] */
#endif
    real pp = CLTEX_S_EN, pm = CLTEX_S_ES, mp = CLTEX_S_WN, mm = CLTEX_S_WS;
    du = (wc * (CLTEX_S_E - CLTEX_S_W) + we * ((pp - mp) + (pm - mm))) * (REAL_C(0.5) * fw);
    dv = (wc * (CLTEX_S_N - CLTEX_S_S) + we * ((pp - pm) + (mp - mm))) * (REAL_C(0.5) * fh);
#endif
    hd[i] = c;                 /* planes h, d_u, d_v */
    hd[npix + i] = du;
    hd[2 * npix + i] = dv;
}
#endif

/* The perturbed unit normal of pixel (col, row), i = row w + col, into *ox, *oy, *oz
 * (0 on a miss), from the device G-buffer g and height planes hd (both already offset by
 * their pads). face_viewer != 0 bends n' with n' . V < 0 to n' + (0.01 - n' . V) V,
 * normalised. The screen-space fallback starts after det (CLTEX_AFTER): otherwise SLP
 * pairs it with the regular frame's identical arithmetic. Links are few on purpose: each
 * one serialises two chains (less overlap of independent work), measured up to 40%. */
CLTEX_INLINE void cltex_bump_normal(__global const real *g, __global const real *hd, int w,
                                    int h, int npix, int col, int row, real strength,
                                    int face_viewer, int fallback, real *ox, real *oy, real *oz)
{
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

    /* degenerate frame: screen-space surface gradient from hit neighbours, forward
     * differences where the next pixel is a hit, else backward, else none. All loads are
     * unconditional (no short-circuit && or ?: around a load: that would be a branch).
     * Only with fallback (a constant after inlining): the main kernels skip it, and the
     * *_fix kernels redo the pixels whose frame may degenerate (device_gbuffer lists them) */
    if (fallback) {
    real link = CLTEX_AFTER(det);
    real p0 = g[i] + link, p1 = g[npix + i], p2 = g[2 * npix + i];
    real h0 = hd[i];
    int fwd_x = (col + 1 < w) & (g[15 * npix + i + 1] > REAL_C(0.5));
    int bwd_x = !fwd_x & (col > 0) & (g[15 * npix + i - 1] > REAL_C(0.5));
    int fwd_y = (row + 1 < h) & (g[15 * npix + i + w] > REAL_C(0.5));
    int bwd_y = !fwd_y & (row > 0) & (g[15 * npix + i - w] > REAL_C(0.5));
#define CLTEX_DIFF(f, b, p, c, q) ((f) ? (p) - (c) : ((b) ? (c) - (q) : REAL_C(0.0)))
    real e0 = g[i + 1], w0 = g[i - 1], e1 = g[npix + i + 1], w1 = g[npix + i - 1];
    real e2 = g[2 * npix + i + 1], w2 = g[2 * npix + i - 1], eh = hd[i + 1], wh = hd[i - 1];
    real s0 = g[i + w], n0 = g[i - w], s1 = g[npix + i + w], n1 = g[npix + i - w];
    real s2 = g[2 * npix + i + w], n2 = g[2 * npix + i - w], sh = hd[i + w], nh = hd[i - w];
    real sxx = CLTEX_DIFF(fwd_x, bwd_x, e0, p0, w0), syx = CLTEX_DIFF(fwd_y, bwd_y, s0, p0, n0);
    real sxy = CLTEX_DIFF(fwd_x, bwd_x, e1, p1, w1), syy = CLTEX_DIFF(fwd_y, bwd_y, s1, p1, n1);
    real sxz = CLTEX_DIFF(fwd_x, bwd_x, e2, p2, w2), syz = CLTEX_DIFF(fwd_y, bwd_y, s2, p2, n2);
    real dhx = CLTEX_DIFF(fwd_x, bwd_x, eh, h0, wh), dhy = CLTEX_DIFF(fwd_y, bwd_y, sh, h0, nh);
    real r1x = syy * nz - syz * ny, r1y = syz * nx - syx * nz, r1z = syx * ny - syy * nx;   /* sy x N */
    real r2x = ny * sxz - nz * sxy, r2y = nz * sxx - nx * sxz, r2z = nx * sxy - ny * sxx;   /* N x sx */
    real sdet = sxx * r1x + sxy * r1y + sxz * r1z;
    real sarea = sxx * sxx + sxy * sxy + sxz * sxz + syx * syx + syy * syy + syz * syz;
    real sinv = ((cltex_abs(sdet) > REAL_C(1e-6) * sarea) & (sarea > REAL_C(0.0))) ? REAL_C(1.0) / sdet : REAL_C(0.0);
    gx = regular ? gx : (dhx * r1x + dhy * r2x) * sinv;
    gy = regular ? gy : (dhx * r1y + dhy * r2y) * sinv;
    gz = regular ? gz : (dhx * r1z + dhy * r2z) * sinv;
    }

    /* zero gradient (constant height, strength 0): N is returned as it is, bit for bit */
    int flat = (strength == REAL_C(0.0)) | ((gx == REAL_C(0.0)) & (gy == REAL_C(0.0)) & (gz == REAL_C(0.0)));
    real px = nx - strength * gx, py = ny - strength * gy, pz = nz - strength * gz;
    real len2 = px * px + py * py + pz * pz;
    real k = (flat | !(len2 > REAL_C(0.0))) ? REAL_C(1.0) : cltex_rsqrt(len2);
    px *= k; py *= k; pz *= k;

    if (face_viewer) {          /* a constant where the build sets CLTEX_FACE_VIEWER */
        real wx = g[12 * npix + i], wy = g[13 * npix + i], wz = g[14 * npix + i];
        real nv = px * wx + py * wy + pz * wz;
        int bent = nv < REAL_C(0.0);
        real bend = bent ? REAL_C(0.01) - nv : REAL_C(0.0);
        px += bend * wx; py += bend * wy; pz += bend * wz;
        len2 = px * px + py * py + pz * pz;
        k = (bent & (len2 > REAL_C(0.0))) ? cltex_rsqrt(len2) : REAL_C(1.0);
        px *= k; py *= k; pz *= k;
    }
    int hit = m > REAL_C(0.5);
    *ox = hit ? px : REAL_C(0.0);
    *oy = hit ? py : REAL_C(0.0);
    *oz = hit ? pz : REAL_C(0.0);
}

/* CLTEX_FACE_VIEWER (0 or 1), where set, replaces the face_viewer argument by a constant:
 * the bend and its second normalisation drop out of the build that does not bend. */
#ifdef CLTEX_FACE_VIEWER
#define CLTEX_FACE(arg) (CLTEX_FACE_VIEWER)
#else
#define CLTEX_FACE(arg) (arg)
#endif

/* Pass 2: the perturbed normal per pixel, 3 planes of out (0 on a miss), regular frames
 * only; then bump_normals_fix over the listed pixels (idx) whose frame may degenerate. */
#if !defined(CLTEX_ENTRY) || defined(CLTEX_ENTRY_NORMALS)
__kernel void bump_normals(__global const real *g, __global const real *hd, int pad, int w,
                           int h, real strength, int face_viewer, __global real *out)
{
    int col = get_global_id(0), row = get_global_id(1);
    int npix = w * h;
    int i = row * w + col;
    real x, y, z;
    cltex_bump_normal(g + pad, hd + pad, w, h, npix, col, row, strength, CLTEX_FACE(face_viewer), 0,
                      &x, &y, &z);
    out[i] = x;
    out[npix + i] = y;
    out[2 * npix + i] = z;
}
#endif

#if !defined(CLTEX_ENTRY) || defined(CLTEX_ENTRY_NORMALS)
__kernel void bump_normals_fix(__global const real *g, __global const real *hd, int pad, int w,
                               int h, real strength, int face_viewer, __global const int *idx,
                               __global real *out)
{
    int i = idx[get_global_id(0)];
    int npix = w * h;
    real x, y, z;
    cltex_bump_normal(g + pad, hd + pad, w, h, npix, i % w, i / w, strength, CLTEX_FACE(face_viewer), 1,
                      &x, &y, &z);
    out[i] = x;
    out[npix + i] = y;
    out[2 * npix + i] = z;
}
#endif

/* Normal-map baking from an (h, w) height image, tangent space with +X right (u), +Y up
 * (v, towards row 0), +Z out: n = normalize(-sx su dh/du, -sy sv dh/dv, 1), RGB = (n + 1)/2,
 * su = strength * w and sv = strength * h turn texel differences into derivatives;
 * sx, sy = +-1 carry invert-X and the DirectX / invert-Y green flips.
 * Work item (j, r): row r, columns col0 + CLTEX_PIX j .. col0 + CLTEX_PIX j + CLTEX_PIX - 1
 * (the host covers the last W % CLTEX_PIX columns with a launch at CLTEX_PIX = 1).
 * Output: interleaved RGB, (h, w, 3) floats, as NumPy wants it.
 *
 * Written in explicit vectors, not left to PoCL's work-item-loop vectoriser: that one
 * turns the three stride-3 stores of a pixel into scalar stores (interleaved output
 * measured half the speed of planar). Here a work item computes CLTEX_NV = min(CLTEX_PIX,
 * 16) pixels as one floatN (16 x 32 bits: one AVX-512 register), CLTEX_PIX / CLTEX_NV
 * times, from unaligned vector loads of the row and its shifts by one column (the first
 * and last run of a row shift the wrapped edge texel in), and writes 3 N floats as three
 * vstoreN of R, G, B interleaved by two shuffles each. Lane for lane it is the same
 * arithmetic as the one-pixel path (CLTEX_PIX = 1), so the results are identical. */
#ifndef CLTEX_PIX
#define CLTEX_PIX 1
#endif
/* clamps to [0, 1] (rounding reaches 1 + 1e-7, and -2e-8); NaN passes as before */
#define CLTEX_UNIT(v, T) ((v) < 0.0f ? (T)(0.0f) : ((v) > 1.0f ? (T)(1.0f) : (v)))
#define CLTEX_UNIT1(v, T) ((v) > 1.0f ? (T)(1.0f) : (v))

#if CLTEX_PIX == 1
#if !defined(CLTEX_ENTRY) || defined(CLTEX_ENTRY_MAP)
__kernel void normal_map(__global const float *hgt, int w, int h, float su, float sv,
                         int col0, __global float *rgb)
{
    int r = get_global_id(1);
    int rc = r * w;
    int rn = (r > 0 ? r - 1 : cltex_wrap(-1, h)) * w;
    int rs = (r + 1 < h ? r + 1 : cltex_wrap(h, h)) * w;   /* north is up */
    int c = col0 + get_global_id(0);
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
    float cr = 0.5f + 0.5f * x * k2, cg = 0.5f + 0.5f * y * k2, cb = 0.5f + 0.5f * k2;
    int o = 3 * (rc + c);
    rgb[o] = CLTEX_UNIT(cr, float);
    rgb[o + 1] = CLTEX_UNIT(cg, float);
    rgb[o + 2] = CLTEX_UNIT1(cb, float);
}
#endif

#else
#if CLTEX_PIX < 16
#define CLTEX_NV CLTEX_PIX
#else
#define CLTEX_NV 16
#endif
typedef CLTEX_CAT(float, CLTEX_NV) cltex_fv;
typedef CLTEX_CAT(int, CLTEX_NV) cltex_iv;
/* Unaligned vector loads and stores: PoCL's vloadN / vstoreN are out-of-line calls (one
 * per 16 pixels cost more than the arithmetic), a vector type of 4-byte alignment is a
 * plain (v)movups. Other compilers get vloadN / vstoreN. */
#ifdef __clang__
typedef float cltex_fvu __attribute__((ext_vector_type(CLTEX_NV), aligned(4)));
#define CLTEX_VLOAD(i, p) (*(__global const cltex_fvu *)((p) + (i) * CLTEX_NV))
#define CLTEX_VSTORE(v, i, p) (*(__global cltex_fvu *)((p) + (i) * CLTEX_NV) = (v))
#else
#define CLTEX_VLOAD CLTEX_CAT(vload, CLTEX_NV)
#define CLTEX_VSTORE CLTEX_CAT(vstore, CLTEX_NV)
#endif
#ifdef __clang__
#define CLTEX_SHUF(a, b, m) __builtin_shufflevector(a, b, CLTEX_CAT(m, CLTEX_NV))
#else
/* OpenCL's own shuffle2 (an undefined lane, -1, becomes lane 2N - 1) */
#define CLTEX_SHUF(a, b, m) shuffle2(a, b, \
    (CLTEX_CAT(uint, CLTEX_NV))(CLTEX_CAT(m, CLTEX_NV)) & (uint)(2 * CLTEX_NV - 1))
#endif

/* Shuffle masks, N lanes: [x, v0 .. v(N-2)] (SHL), [v1 .. v(N-1), x] (SHR), and output
 * chunk m of R, G, B interleaved: RGm takes R and G into their lanes, Bm adds B. */
#define CLTEX_SHL_2 0, 2
#define CLTEX_SHR_2 1, 2
#define CLTEX_RG0_2 0, 2
#define CLTEX_B0_2 0, 1
#define CLTEX_RG1_2 -1, 1
#define CLTEX_B1_2 2, 1
#define CLTEX_RG2_2 3, -1
#define CLTEX_B2_2 0, 3
#define CLTEX_SHL_4 0, 4, 5, 6
#define CLTEX_SHR_4 1, 2, 3, 4
#define CLTEX_RG0_4 0, 4, -1, 1
#define CLTEX_B0_4 0, 1, 4, 3
#define CLTEX_RG1_4 5, -1, 2, 6
#define CLTEX_B1_4 0, 5, 2, 3
#define CLTEX_RG2_4 -1, 3, 7, -1
#define CLTEX_B2_4 6, 1, 2, 7
#define CLTEX_SHL_8 0, 8, 9, 10, 11, 12, 13, 14
#define CLTEX_SHR_8 1, 2, 3, 4, 5, 6, 7, 8
#define CLTEX_RG0_8 0, 8, -1, 1, 9, -1, 2, 10
#define CLTEX_B0_8 0, 1, 8, 3, 4, 9, 6, 7
#define CLTEX_RG1_8 -1, 3, 11, -1, 4, 12, -1, 5
#define CLTEX_B1_8 10, 1, 2, 11, 4, 5, 12, 7
#define CLTEX_RG2_8 13, -1, 6, 14, -1, 7, 15, -1
#define CLTEX_B2_8 0, 13, 2, 3, 14, 5, 6, 15
#define CLTEX_SHL_16 0, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29, 30
#define CLTEX_SHR_16 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16
#define CLTEX_RG0_16 0, 16, -1, 1, 17, -1, 2, 18, -1, 3, 19, -1, 4, 20, -1, 5
#define CLTEX_B0_16 0, 1, 16, 3, 4, 17, 6, 7, 18, 9, 10, 19, 12, 13, 20, 15
#define CLTEX_RG1_16 21, -1, 6, 22, -1, 7, 23, -1, 8, 24, -1, 9, 25, -1, 10, 26
#define CLTEX_B1_16 0, 21, 2, 3, 22, 5, 6, 23, 8, 9, 24, 11, 12, 25, 14, 15
#define CLTEX_RG2_16 -1, 11, 27, -1, 12, 28, -1, 13, 29, -1, 14, 30, -1, 15, 31, -1
#define CLTEX_B2_16 26, 1, 2, 27, 4, 5, 28, 7, 8, 29, 10, 11, 30, 13, 14, 31

/* Streaming (non-temporal) stores of the output, x86 with clang (PoCL's CPU devices), 16
 * lanes, 64-byte aligned runs: the 48 MB of a 2048^2 map are not read for ownership
 * first and do not evict the input from the cache (measured ~1.4x faster under load). */
#if defined(__clang__) && (defined(__x86_64__) || defined(__i386__)) && CLTEX_NV == 16 \
    && !defined(CLTEX_NO_NT)
#define CLTEX_NT 1
#else
#define CLTEX_NT 0
#endif

/* 1 / sqrt(x) lane by lane, cltex_rsqrt's steps exactly (no call) */
CLTEX_INLINE cltex_fv cltex_rsqrt_v(cltex_fv x)
{
    cltex_fv y = CLTEX_CAT(as_float, CLTEX_NV)((cltex_iv)(0x5f375a86) - (CLTEX_CAT(as_int, CLTEX_NV)(x) >> 1));
    cltex_fv hx = 0.5f * x;
    y = y * (1.5f - hx * y * y);
    y = y * (1.5f - hx * y * y);
    return y * (1.5f - hx * y * y);
}

/* The N texels of row p from column c, and the row shifted by one column each way
 * (*l[k] = column c + k - 1, *e[k] = c + k + 1), edge texels wrapped */
CLTEX_INLINE void cltex_row3(__global const float *p, int c, int w, cltex_fv *l, cltex_fv *m,
                             cltex_fv *e)
{
    cltex_fv v = CLTEX_VLOAD(0, p + c);
    *m = v;
    *l = c > 0 ? CLTEX_VLOAD(0, p + c - 1)
               : CLTEX_SHUF((cltex_fv)(p[cltex_wrap(-1, w)]), v, CLTEX_SHL_);
    *e = c + CLTEX_NV < w ? CLTEX_VLOAD(0, p + c + 1)
                          : CLTEX_SHUF(v, (cltex_fv)(p[cltex_wrap(w, w)]), CLTEX_SHR_);
}

/* The smaller (*lo) and larger (*hi) of a and b, lane by lane; a NaN in b is dropped (the
 * caller carries NaN and infinity in a sum of b * 0 instead) */
#define CLTEX_MINMAX(T, a, b, lo_, hi_) T lo_ = (b) < (a) ? (b) : (a), hi_ = (b) > (a) ? (b) : (a)

/* The vector kernel also writes span[2 i], span[2 i + 1] = the least and the greatest height
 * of its pixels, i = r (w / CLTEX_PIX) + j, the greatest plus 0 x every height (NaN if any
 * height is NaN or infinite): the host checks the heights from these (one pass over them,
 * not two more). */
#if !defined(CLTEX_ENTRY) || defined(CLTEX_ENTRY_MAP)
__kernel void normal_map(__global const float *hgt, int w, int h, float su, float sv,
                         int col0, __global float *rgb, __global float *span)
{
    int r = get_global_id(1);
    int rc = r * w;
    int rn = (r > 0 ? r - 1 : cltex_wrap(-1, h)) * w;
    int rs = (r + 1 < h ? r + 1 : cltex_wrap(h, h)) * w;   /* north is up */
    cltex_fv lo, hi, z;
    for (int k = 0; k < CLTEX_PIX / CLTEX_NV; ++k) {
        int c = col0 + CLTEX_PIX * (int)get_global_id(0) + CLTEX_NV * k;
        cltex_fv cw, cc, ce, nw, nc, ne, sw, sc, se;
        cltex_row3(hgt + rc, c, w, &cw, &cc, &ce);
        if (k == 0) {
            lo = cc;
            hi = cc;
            z = 0.0f * cc;
        } else {
            lo = cc < lo ? cc : lo;
            hi = cc > hi ? cc : hi;
            z += 0.0f * cc;
        }
#if CLTEX_SCHEME >= 3
        cltex_row3(hgt + rn, c, w, &nw, &nc, &ne);
        cltex_row3(hgt + rs, c, w, &sw, &sc, &se);
#else
        nc = CLTEX_VLOAD(0, hgt + rn + c);
        sc = CLTEX_VLOAD(0, hgt + rs + c);
#endif
#if CLTEX_SCHEME == 0
        cltex_fv dx = cc - cw;
        cltex_fv dy = cc - sc;
#elif CLTEX_SCHEME == 1
        cltex_fv dx = ce - cc;
        cltex_fv dy = nc - cc;
#elif CLTEX_SCHEME == 2
        cltex_fv dx = 0.5f * (ce - cw);
        cltex_fv dy = 0.5f * (nc - sc);
#else
#if CLTEX_SCHEME == 3
        const float wc = 0.25f, we = 0.125f;
#else
        const float wc = 0.3125f, we = 0.09375f;
#endif
        cltex_fv dx = wc * (ce - cw) + we * ((ne - nw) + (se - sw));
        cltex_fv dy = wc * (nc - sc) + we * ((ne - se) + (nw - sw));
#endif
        cltex_fv x = -su * dx, y = -sv * dy;
        cltex_fv k2 = cltex_rsqrt_v(x * x + y * y + 1.0f);
        cltex_fv cr = 0.5f + 0.5f * x * k2, cg = 0.5f + 0.5f * y * k2, cb = 0.5f + 0.5f * k2;
        cr = CLTEX_UNIT(cr, cltex_fv);
        cg = CLTEX_UNIT(cg, cltex_fv);
        cb = CLTEX_UNIT1(cb, cltex_fv);
        __global float *o = rgb + 3 * (rc + c);
        cltex_fv o0 = CLTEX_SHUF(CLTEX_SHUF(cr, cg, CLTEX_RG0_), cb, CLTEX_B0_);
        cltex_fv o1 = CLTEX_SHUF(CLTEX_SHUF(cr, cg, CLTEX_RG1_), cb, CLTEX_B1_);
        cltex_fv o2 = CLTEX_SHUF(CLTEX_SHUF(cr, cg, CLTEX_RG2_), cb, CLTEX_B2_);
#if CLTEX_NT
        if (((ulong)o & 63) == 0) {       /* every run when w % 16 == 0: rows of 192 B x k */
            __builtin_nontemporal_store(o0, (__global cltex_fv *)o);
            __builtin_nontemporal_store(o1, (__global cltex_fv *)o + 1);
            __builtin_nontemporal_store(o2, (__global cltex_fv *)o + 2);
        } else
#endif
        {
            CLTEX_VSTORE(o0, 0, o);
            CLTEX_VSTORE(o1, 1, o);
            CLTEX_VSTORE(o2, 2, o);
        }
    }
#if CLTEX_NT
    /* streaming stores are weakly ordered: fence them before the group's end is signalled
     * (PoCL runs a group's work-items in order on one thread, so the last one's fence
     * covers the group's; one per item costs 40x the kernel: it waits for the stores) */
    if (get_local_id(0) == get_local_size(0) - 1)
        __builtin_ia32_sfence();
#endif
    /* lanes halved down to one */
#if CLTEX_NV == 16
    CLTEX_MINMAX(float8, lo.lo, lo.hi, lo8, t8); CLTEX_MINMAX(float8, hi.lo, hi.hi, s8, hi8);
    float8 z8 = z.lo + z.hi;
#elif CLTEX_NV == 8
    float8 lo8 = lo, hi8 = hi, z8 = z;
#endif
#if CLTEX_NV >= 8
    CLTEX_MINMAX(float4, lo8.lo, lo8.hi, lo4, t4); CLTEX_MINMAX(float4, hi8.lo, hi8.hi, s4, hi4);
    float4 z4 = z8.lo + z8.hi;
#elif CLTEX_NV == 4
    float4 lo4 = lo, hi4 = hi, z4 = z;
#endif
#if CLTEX_NV >= 4
    CLTEX_MINMAX(float2, lo4.lo, lo4.hi, lo2, t2); CLTEX_MINMAX(float2, hi4.lo, hi4.hi, s2, hi2);
    float2 z2 = z4.lo + z4.hi;
#else
    float2 lo2 = lo, hi2 = hi, z2 = z;
#endif
    CLTEX_MINMAX(float, lo2.s0, lo2.s1, lo1, t1); CLTEX_MINMAX(float, hi2.s0, hi2.s1, s1, hi1);
    int i = r * (w / CLTEX_PIX) + (int)get_global_id(0);
    span[2 * i] = lo1;
    span[2 * i + 1] = hi1 + (z2.s0 + z2.s1);
}
#endif
#endif

/* A plain copy, timed by bench/bump.py as this machine's attainable bandwidth. */
#if !defined(CLTEX_ENTRY) || defined(CLTEX_ENTRY_COPY)
__kernel void copy_f32(__global const float *src, __global float *dst)
{
    int i = get_global_id(0);
    dst[i] = src[i];
}
#endif
