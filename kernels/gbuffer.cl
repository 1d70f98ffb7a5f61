/* gbuffer.cl: the attribute phase of the mesh G-buffer (cltex.raster), after NumPy's
 * visibility phase has found the raster triangle t of every pixel (Mitsuba's two phases).
 *
 * Per item k, at the pixel p = pix[k] (-1: a miss, every channel 0) with centre offset
 * (dx, dy) = (column - ox_t, row - oy_t) from the triangle's origin pixel:
 *     q_j = a_j dx + b_j dy + c_j,   S = q_0 + q_1 + q_2,   beta_j = q_j / S
 * (q_j = l_j / z_j in perspective, so S = 1 / z and depth = 1 / S; affine otherwise),
 * attributes A = sum_j beta_j A_j of the face's corners j, the normal normalised (the
 * face normal where it vanishes), p_u and p_v minus their normal component, and the
 * footprint d beta_j / dx = (a_j - beta_j sum_i a_i) / S (likewise dy with b).
 * view_dir: mode 0 (perspective) normalise(eye - p), 1 (orthographic) -fwd, 2 (uv space)
 * the normal; depth: mode 0 1 / S, 1 (p - eye) . fwd, 2 zero.
 *
 * Layout, all planar: tri_i (3, T) int ox, oy, face; tri_q (9, T) a_j, b_j, c_j for
 * j = 0, 1, 2; corner (45, F): channel c (0-2 position, 3-5 normal, 6-7 uv, 8-10 p_u,
 * 11-13 p_v) of corner j at plane 14 j + c, the unit face normal at planes 42-44.
 * Output: one buffer per channel, interleaved within it (position[3 k + c]): the
 * (H, W, C) arrays of cltex.gbuffer.GBuffer, written in place (no transposes on the host).
 *
 * Build options: GB_FOOTPRINT also writes bary, face_normal, duv_dx, duv_dy, dp_dx, dp_dy;
 * GB_WIDTH (without GB_FOOTPRINT) only the pixel's world-space width
 * max(|dp_dx|, |dp_dy|) (a noise albedo's band limit: cltex/render.py); GB_DEVICE also
 * the planes of the device G-buffer (cltex/gbuffer_device.py) of the n items, so the
 * shading kernels read them without an upload (cltex.raster_attributes.resolve_device).
 * Vectorisation (PoCL's work-item loop, see common.h): no bounds checks (the host launches
 * exactly n items: a multiple of 16 plus a tail at an offset), no builtin calls
 * (gb_rsqrt), scalar code; loads from planes F apart, so SLP finds nothing to pair.
 */
#include "common.h"

/* 1 / sqrt(x) for x > 0 and normal without a call (PoCL's rsqrt is out of line): the
 * bit-level guess 0x5f375a86 - (bits >> 1) and three Newton steps (~1e-7 relative), as
 * cltex_rsqrt in common.h. */
CLTEX_INLINE float gb_rsqrt(float x)
{
    float y = as_float(0x5f375a86 - (as_int(x) >> 1));
    float hx = 0.5f * x;
    y = y * (1.5f - hx * y * y);
    y = y * (1.5f - hx * y * y);
    return y * (1.5f - hx * y * y);
}

/* sum_j w_j A_j of corner channel c */
#define GB_MIX(w0, w1, w2, c) \
    ((w0) * corner[(c) * F + f] + (w1) * corner[(14 + (c)) * F + f] + (w2) * corner[(28 + (c)) * F + f])
#define GB_PUT3(buf, x, y, z) { buf[3 * k] = (x); buf[3 * k + 1] = (y); buf[3 * k + 2] = (z); }
#define GB_PUT2(buf, x, y) { buf[2 * k] = (x); buf[2 * k + 1] = (y); }

__kernel void gbuffer_resolve(
    __global const int *pix, __global const int *winner, int width,
    __global const int *tri_i, __global const float *tri_q, int T,
    __global const float *corner, int F, int mode,
    float ex, float ey, float ez, float fx, float fy, float fz,
    __global float *o_pos, __global float *o_nrm, __global float *o_pu, __global float *o_pv,
    __global float *o_uv, __global float *o_depth, __global float *o_view, __global float *o_mask
#ifdef GB_FOOTPRINT
    , __global float *o_bary, __global float *o_fn, __global float *o_duvx,
    __global float *o_duvy, __global float *o_dpx, __global float *o_dpy
#endif
#ifdef GB_WIDTH
    , __global float *o_width
#endif
#ifdef GB_DEVICE
    , __global float *o_dev, int pad, int n
#endif
    )
{
    int k = get_global_id(0);
    int p = pix[k];
    int hit = p >= 0;
    p = hit ? p : 0;
    int t = winner[p];
    t = t < 0 ? 0 : t;                       /* a miss computes triangle 0, then writes 0 */
    int row = p / width;
    int col = p - row * width;
    float dx = (float)(col - tri_i[t]), dy = (float)(row - tri_i[T + t]);
    int f = tri_i[2 * T + t];

    float a0 = tri_q[t], a1 = tri_q[3 * T + t], a2 = tri_q[6 * T + t];
    float b0 = tri_q[T + t], b1 = tri_q[4 * T + t], b2 = tri_q[7 * T + t];
    float q0 = a0 * dx + b0 * dy + tri_q[2 * T + t];
    float q1 = a1 * dx + b1 * dy + tri_q[5 * T + t];
    float q2 = a2 * dx + b2 * dy + tri_q[8 * T + t];
    float S = q0 + q1 + q2;
    float inv = 1.0f / S;
    float w0 = q0 * inv, w1 = q1 * inv, w2 = q2 * inv;

    float px = GB_MIX(w0, w1, w2, 0), py = GB_MIX(w0, w1, w2, 1), pz = GB_MIX(w0, w1, w2, 2);
    float nx = GB_MIX(w0, w1, w2, 3), ny = GB_MIX(w0, w1, w2, 4), nz = GB_MIX(w0, w1, w2, 5);
    float u = GB_MIX(w0, w1, w2, 6), v = GB_MIX(w0, w1, w2, 7);
    float ux = GB_MIX(w0, w1, w2, 8), uy = GB_MIX(w0, w1, w2, 9), uz = GB_MIX(w0, w1, w2, 10);
    float vx = GB_MIX(w0, w1, w2, 11), vy = GB_MIX(w0, w1, w2, 12), vz = GB_MIX(w0, w1, w2, 13);
    float gx = corner[42 * F + f], gy = corner[43 * F + f], gz = corner[44 * F + f];

    /* unit normal, the face normal where the interpolated one vanishes (|n| <= 1e-12) */
    float n2 = nx * nx + ny * ny + nz * nz;
    int smooth = n2 > 1e-24f;
    float rn = gb_rsqrt(smooth ? n2 : 1.0f);
    nx = smooth ? nx * rn : gx;
    ny = smooth ? ny * rn : gy;
    nz = smooth ? nz * rn : gz;
    float du = ux * nx + uy * ny + uz * nz, dv = vx * nx + vy * ny + vz * nz;
    ux -= du * nx; uy -= du * ny; uz -= du * nz;
    vx -= dv * nx; vy -= dv * ny; vz -= dv * nz;

    float wx = ex - px, wy = ey - py, wz = ez - pz;
    float w2n = wx * wx + wy * wy + wz * wz;
    float rw = gb_rsqrt(w2n > 0.0f ? w2n : 1.0f);
    int persp = mode == 0, uvs = mode == 2;
    float vwx = persp ? wx * rw : (uvs ? nx : -fx);
    float vwy = persp ? wy * rw : (uvs ? ny : -fy);
    float vwz = persp ? wz * rw : (uvs ? nz : -fz);
    float depth = persp ? inv : (uvs ? 0.0f : -(wx * fx + wy * fy + wz * fz));

    float z = 0.0f;
    GB_PUT3(o_pos, hit ? px : z, hit ? py : z, hit ? pz : z)
    GB_PUT3(o_nrm, hit ? nx : z, hit ? ny : z, hit ? nz : z)
    GB_PUT3(o_pu, hit ? ux : z, hit ? uy : z, hit ? uz : z)
    GB_PUT3(o_pv, hit ? vx : z, hit ? vy : z, hit ? vz : z)
    GB_PUT2(o_uv, hit ? u : z, hit ? v : z)
    o_depth[k] = hit ? depth : z;
    GB_PUT3(o_view, hit ? vwx : z, hit ? vwy : z, hit ? vwz : z)
    o_mask[k] = hit ? 1.0f : z;
#ifdef GB_DEVICE
    {   /* also the device G-buffer's planes (cltex/gbuffer_device.py): after `pad` values,
         * 0-2 position, 3-5 normal, 6-8 p_u, 9-11 p_v, 12-14 view, 15 mask, 16-17 u, v */
        __global float *d = o_dev + pad + k;
        d[0] = hit ? px : z;        d[n] = hit ? py : z;        d[2 * n] = hit ? pz : z;
        d[3 * n] = hit ? nx : z;    d[4 * n] = hit ? ny : z;    d[5 * n] = hit ? nz : z;
        d[6 * n] = hit ? ux : z;    d[7 * n] = hit ? uy : z;    d[8 * n] = hit ? uz : z;
        d[9 * n] = hit ? vx : z;    d[10 * n] = hit ? vy : z;   d[11 * n] = hit ? vz : z;
        d[12 * n] = hit ? vwx : z;  d[13 * n] = hit ? vwy : z;  d[14 * n] = hit ? vwz : z;
        d[15 * n] = hit ? 1.0f : z; d[16 * n] = hit ? u : z;    d[17 * n] = hit ? v : z;
    }
#endif

#if defined(GB_FOOTPRINT) || defined(GB_WIDTH)
    float sa = a0 + a1 + a2, sb = b0 + b1 + b2;
    float x0 = (a0 - w0 * sa) * inv, x1 = (a1 - w1 * sa) * inv, x2 = (a2 - w2 * sa) * inv;
    float y0 = (b0 - w0 * sb) * inv, y1 = (b1 - w1 * sb) * inv, y2 = (b2 - w2 * sb) * inv;
#endif
#ifdef GB_WIDTH
    {
        /* the dy chain after the dx one (CLTEX_AFTER): SLP would pair the two isomorphic
         * chains into <2 x float> code the work-item vectoriser cannot widen */
        float ax = GB_MIX(x0, x1, x2, 0), ay = GB_MIX(x0, x1, x2, 1), az = GB_MIX(x0, x1, x2, 2);
        float la = ax * ax + ay * ay + az * az;
        float bx = GB_MIX(y0, y1, y2, 0) + CLTEX_AFTER(la), by = GB_MIX(y0, y1, y2, 1);
        float bz = GB_MIX(y0, y1, y2, 2);
        float lb = bx * bx + by * by + bz * bz;
        float m2 = la > lb ? la : lb;
        int some = hit & (m2 > 0.0f);
        o_width[k] = some ? m2 * gb_rsqrt(some ? m2 : 1.0f) : z;
    }
#endif
#ifdef GB_FOOTPRINT
    GB_PUT3(o_bary, hit ? w0 : z, hit ? w1 : z, hit ? w2 : z)
    GB_PUT3(o_fn, hit ? gx : z, hit ? gy : z, hit ? gz : z)
    GB_PUT2(o_duvx, hit ? GB_MIX(x0, x1, x2, 6) : z, hit ? GB_MIX(x0, x1, x2, 7) : z)
    GB_PUT2(o_duvy, hit ? GB_MIX(y0, y1, y2, 6) : z, hit ? GB_MIX(y0, y1, y2, 7) : z)
    GB_PUT3(o_dpx, hit ? GB_MIX(x0, x1, x2, 0) : z, hit ? GB_MIX(x0, x1, x2, 1) : z,
            hit ? GB_MIX(x0, x1, x2, 2) : z)
    GB_PUT3(o_dpy, hit ? GB_MIX(y0, y1, y2, 0) : z, hit ? GB_MIX(y0, y1, y2, 1) : z,
            hit ? GB_MIX(y0, y1, y2, 2) : z)
#endif
}
