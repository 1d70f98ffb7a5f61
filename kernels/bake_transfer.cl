/* bake_transfer.cl: the per-texel end of a high-to-low bake (cltex/bake_transfer.py): the
 * high-poly surface's normal at each texel's ray hit, expressed in the low-poly target's
 * MikkTSpace frame or in its object space, as normal-map RGB.
 *
 * The host casts the rays (cltex.raycast) and hands over, per texel i < n:
 *   hface[i], hbary[3 i ..]  the high face hit (-1: the ray found nothing) and barycentrics
 *   lface[i], lbary[3 i ..]  the low face the texel lies on and its barycentrics
 * tables: hnrm (F_h x 3 corners x 3) the high mesh's vertex normals per corner; ltab
 * (F_l x 21) the low mesh's MikkTSpace corner frames (mikktspace.h). Every face index is
 * checked against its table's size (a bad one reads as a miss), so no input reads outside
 * a buffer.
 *
 *   space 0 (tangent): c = cltex_mikk_from_world(n_h, frame of the low texel)
 *   space 1 (object) : c = normalize(W n_h), W (row-major 3 x 3) world -> object normals
 *   RGB = (swz(c) + 1) / 2, swz(c)_k = sgn_k c[axis_k] (Blender's normal_r/g/b swizzle)
 *   a miss: (0.5, 0.5, 1) in tangent space, 0 in object space; hitmask[i] = 0
 */
#include "mikktspace.h"

inline float3 cltex_normal_at(__global const float *tab, int f, float3 b)
{
    __global const float *c = tab + (size_t)f * 9;
    float3 n = b.x * (float3)(c[0], c[1], c[2]) + b.y * (float3)(c[3], c[4], c[5])
               + b.z * (float3)(c[6], c[7], c[8]);
    float l = length(n);
    return l > 1e-30f ? n / l : (float3)(0.0f, 0.0f, 1.0f);
}

__kernel void transfer_normal_rgb(int n,
                                  __global const int *hface, __global const float *hbary,
                                  __global const float *hnrm, int hfaces,
                                  __global const int *lface, __global const float *lbary,
                                  __global const float *ltab, int lfaces,
                                  int space, float w0, float w1, float w2, float w3, float w4,
                                  float w5, float w6, float w7, float w8,
                                  int ax0, int ax1, int ax2, float sg0, float sg1, float sg2,
                                  __global float *out)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    int fh = hface[i], fl = lface[i];
    float3 rgb = space == 0 ? (float3)(0.5f, 0.5f, 1.0f) : (float3)(0.0f);
    if (fh >= 0 && fh < hfaces && fl >= 0 && fl < lfaces) {
        float3 nh = cltex_normal_at(hnrm, fh, vload3(i, hbary));
        float3 c;
        if (space == 0) {
            c = cltex_mikk_from_world(nh, cltex_mikk_frame_at(ltab, fl, vload3(i, lbary)));
        } else {
            c = (float3)(w0 * nh.x + w1 * nh.y + w2 * nh.z, w3 * nh.x + w4 * nh.y + w5 * nh.z,
                         w6 * nh.x + w7 * nh.y + w8 * nh.z);
            float l = length(c);
            c = l > 1e-30f ? c / l : nh;
        }
        float v[3] = {c.x, c.y, c.z};
        int a0 = clamp(ax0, 0, 2), a1 = clamp(ax1, 0, 2), a2 = clamp(ax2, 0, 2);
        rgb = 0.5f * ((float3)(sg0 * v[a0], sg1 * v[a1], sg2 * v[a2]) + 1.0f);
    }
    vstore3(rgb, i, out);
}
