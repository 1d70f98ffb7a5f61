/* envmap_pack.cl: a cube map padded (and packed) on the device, the storage the lookups
 * of envmap.cl read (see there and cltex/envmap_device.py device_cube). A program of its
 * own: building it takes a fraction of envmap.cl's lookups and conversions.
 *
 * Build options: CLTEX_CHANNELS C, 1..4; CLTEX_STORAGE 0 float32 planar, 1 half floats
 * packed per texel (envmap.h).
 */
#include "envmap.h"

/* Device-side padding (and packing) of a cube: src is (C, 6, N, N) float32 planar; dst
 * the padded cube of the build's storage. envmap_pack_interior copies texel (i, j) of
 * face f to padded texel (i + 1, j + 1) (global size N x N x 6); envmap_pack_ring then
 * writes the listed padded texels from their sources. ent holds 8 ints per entry:
 *   d, s0, s1, s2, r0, r1, r2, flags
 * d the padded texel; s0..s2 its source texels (flat in (6, N, N)) and r0..r2 those of its
 * right neighbour (half storage with odd C: the pair's high half); the value is src[s0]
 * or, with flag bit 0 (bit 1 for r), the mean of the three (a ring corner). The list holds
 * the ring and, for half storage with odd C, column N - 1, whose right neighbour is on the
 * ring (the interior pass paired it with a clamped column). */
CLTEX_INLINE void envmap_pack_store(__global uint *dst, int pplane, int d, const float *v,
                                    float right)
{
#if CLTEX_STORAGE == 0
    __global float *o = (__global float *)dst;
#pragma unroll
    for (int c = 0; c < ENV_C; ++c)
        o[c * pplane + d] = v[c];
#else
    /* each conversion chained to the one before (+ 0 * ...): independent isomorphic
     * conversions are paired by the SLP pass, which stops the loop vectoriser (4x slower) */
    uint h[2 * ENV_W];
    float link = 0.0f;
#pragma unroll
    for (int c = 0; c < 2 * ENV_W; ++c) {
        h[c] = envmap_half_bits((c < ENV_C ? v[c] : right) + 0.0f * link);
        link = (float)h[c];
    }
#pragma unroll
    for (int k = 0; k < ENV_W; ++k)
        dst[k * pplane + d] = h[2 * k] | (h[2 * k + 1] << 16);
#endif
}

__kernel void envmap_pack_interior(__global const float *src, int n, __global uint *dst)
{
    int i = get_global_id(0), j = get_global_id(1), f = get_global_id(2);
    int np2 = n + 2, plane = 6 * n * n;
    int s = (f * n + j) * n + i;
    int d = (f * np2 + j + 1) * np2 + i + 1;
    float v[ENV_C];
#pragma unroll
    for (int c = 0; c < ENV_C; ++c)
        v[c] = src[c * plane + s];
    int sr = i + 1 < n ? s + 1 : s;                /* column N - 1: fixed by the ring pass */
    envmap_pack_store(dst, 6 * np2 * np2, d, v, src[(ENV_C - 1) * plane + sr]);
}

__kernel void envmap_pack_ring(__global const float *src, int n, __global const int *ent,
                               __global uint *dst)
{
    __global const int *q = ent + 8 * get_global_id(0);
    int np2 = n + 2, plane = 6 * n * n, flags = q[7];
    float v[ENV_C];
#pragma unroll
    for (int c = 0; c < ENV_C; ++c) {
        __global const float *p = src + c * plane;
        v[c] = (flags & 1) ? (p[q[1]] + p[q[2]] + p[q[3]]) / 3.0f : p[q[1]];
    }
    __global const float *p = src + (ENV_C - 1) * plane;
    float right = (flags & 2) ? (p[q[4]] + p[q[5]] + p[q[6]]) / 3.0f : p[q[4]];
    envmap_pack_store(dst, 6 * np2 * np2, q[0], v, right);
}

/* 8-bit sRGB encoding of linear float values, bit for bit the host's rule (cltex/envmap.py
 * save: linear_to_srgb in float64, then round to nearest of 255 levels, clipped), which
 * is a non-decreasing step function of the float (cltex/envmap_device.py srgb8_tables):
 * t[k], k = 1..255, is the least float whose code is k (t[0] unused, t[256] = +inf), and
 * lo[b] the code of the least float of bucket b, the floats of [0, 1] whose bits >> 13
 * are b (2^13 floats, a relative width of 2^-10: under 0.12 of a code step, so no bucket
 * holds more than one threshold). The code of x is lo[b], plus one from the threshold
 * t[lo[b] + 1] on; 0 for x <= 0 and NaN, 255 from 1 on (bucket 0x3F800000 >> 13 is 1.0).
 * src holds c planes of count values (planar (C, H, W); c = 1 for values in any order),
 * dst the codes interleaved, (count, c): an (H, W, C) image. Global size count. */
__kernel void envmap_encode_srgb8(__global const float *src, int count, int c,
                                  __global const float *t, __global const uchar *lo,
                                  __global uchar *dst)
{
    int p = get_global_id(0);
    for (int k = 0; k < c; ++k) {
        float x = src[k * count + p];
        int b = min(as_int(x), 0x3F800000) >> 13;
        int q = lo[max(b, 0)];
        q += x >= t[q + 1] ? 1 : 0;                /* q = 255: t[256] only for +inf */
        dst[p * c + k] = x > 0.0f ? min(q, 255) : 0;
    }
}

/* Directions for the lookups: rows (M, 3) float32 as the caller gave them, copied to the
 * planar (3, M) layout the kernels read, and checked on their bits (integer tests, so a
 * device that flushes subnormals to zero sees what the host sees): a row whose largest
 * |component| is under 2^-60 (a zero row, a subnormal one), over 2^60, or not finite sets
 * *flag. The host then redoes the batch on its own path (cltex/envmap_device.py
 * _fill_planar: the rescaling by a power of two, or the error) before any lookup reads
 * it. Global size M. */
__kernel void envmap_pack_directions(__global const float *rows, int m, __global float *planar,
                                     __global int *flag)
{
    int p = get_global_id(0);
    float x = rows[3 * p], y = rows[3 * p + 1], z = rows[3 * p + 2];
    planar[p] = x;
    planar[m + p] = y;
    planar[2 * m + p] = z;
    uint big = max(as_uint(x) & 0x7fffffffu, max(as_uint(y) & 0x7fffffffu, as_uint(z) & 0x7fffffffu));
    /* 2^-60: biased exponent 67; 2^60: 187 (larger values have more bits set) */
    if (big < (67u << 23) || big > (187u << 23))
        *flag = 1;
}

/* A cube from six interleaved faces in one pass (cltex/envmap_pack.py faces_on_device):
 * faces is (6, N, N, C) float32 as the caller gave it; texel (i, j) of face f goes to the
 * planar (C, 6, N, N) host data of the new EnvMap. A value that is not finite (exponent
 * bits all ones) sets *flag: the host then discards the data and refuses the faces as it
 * always did. The padded cube is made later, and only for the lookups that read it
 * (envmap_pack_interior and envmap_pack_ring). Global size N x N x 6. */
__kernel void envmap_pack_faces(__global const float *faces, int n, __global float *planar,
                                __global int *flag)
{
    int i = get_global_id(0), j = get_global_id(1), f = get_global_id(2);
    int plane = 6 * n * n;
    int s = (f * n + j) * n + i;
    uint bad = 0;
#pragma unroll
    for (int c = 0; c < ENV_C; ++c) {
        float v = faces[s * ENV_C + c];
        planar[c * plane + s] = v;
        bad |= (as_uint(v) & 0x7f800000u) == 0x7f800000u;
    }
    if (bad)
        *flag = 1;
}
