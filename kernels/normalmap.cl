/* normalmap.cl: tangent-space normal maps read on MikkTSpace frames (cltex/normalmap.py).
 *
 * Per item k: the face f = face[k] (clamped into [0, F)) of the mesh whose corner table
 * tab (cltex.mikktspace.corner_frames, float32, 21 floats a face: kernels/mikktspace.h)
 * is given, the perspective-correct barycentrics bary[3 k ..] and the uv uv[2 k ..] of
 * the point. The map: three planes (R, G, B) of th x tw texels holding (c + 1) / 2,
 * sampled bilinearly with repeat wrapping at uv (color.h: texel (r, c) at
 * u = (c + 1/2) / tw, v = 1 - (r + 1/2) / th; every tap clamped into the plane), then
 *     c = (sx (2 R - 1), sy (2 G - 1), 2 B - 1)
 * (sx = strength, sy = +-strength: -1 for a DirectX map, whose +G is -v) and
 *     n = normalize(c.x vT + c.y vB + c.z vN)       (cltex_mikk_to_world)
 * on the unnormalised interpolated frame (cltex_mikk_frame_at). Where bend != 0 and
 * n . V < 0 (V = view[3 k ..], the unit direction to the eye), n is bent to
 * normalize(n + (0.01 - n . V) V): the bump pass's face_viewer rule (bump.cl,
 * cltex_bump_normal), so that the renderer treats a mapped normal as a bumped one; view
 * holds 3 floats only (read at item 0) where bend == 0. Writes n to out[3 k ..].
 */
#define CLTEX_WRAP 0
#include "color.h"
#include "mikktspace.h"

__kernel void normalmap_perturb(__global const int *face, __global const float *bary,
                                __global const float *uv, __global const float *tab, int F,
                                __global const float *img, int tw, int th, float sx, float sy,
                                __global const float *view, int bend, __global float *out)
{
    int k = get_global_id(0);
    int f = face[k];
    f = f < 0 ? 0 : (f > F - 1 ? F - 1 : f);
    float3 b = (float3)(bary[3 * k], bary[3 * k + 1], bary[3 * k + 2]);
    cltex_mikk_frame fr = cltex_mikk_frame_at(tab, f, b);

    int o00, o01, o10, o11;
    float fx, fy;
    cltex_bilinear_taps(tw, th, uv[2 * k], uv[2 * k + 1], &o00, &o01, &o10, &o11, &fx, &fy);
    int plane = tw * th, last = plane - 1;
    /* the wrap keeps the taps in [0, plane) for |uv| < 2^24 / size; clamped whatever uv is */
    o00 = clamp(o00, 0, last); o01 = clamp(o01, 0, last);
    o10 = clamp(o10, 0, last); o11 = clamp(o11, 0, last);
    float r = cltex_bilinear_fetch(img, o00, o01, o10, o11, fx, fy, fy);
    float g = cltex_bilinear_fetch(img + plane, o00, o01, o10, o11, fx, fy, r);
    float bl = cltex_bilinear_fetch(img + 2 * plane, o00, o01, o10, o11, fx, fy, g);
    float3 c = (float3)(sx * (2.0f * r - 1.0f), sy * (2.0f * g - 1.0f), 2.0f * bl - 1.0f);
    float3 n = cltex_mikk_to_world(c, fr);
    int kv = bend ? k : 0;
    float3 V = (float3)(view[3 * kv], view[3 * kv + 1], view[3 * kv + 2]);
    float nv = dot(n, V);
    int bent = bend & (nv < 0.0f);
    n += (bent ? 0.01f - nv : 0.0f) * V;
    float l2 = dot(n, n);
    n *= (bent & (l2 > 0.0f)) ? rsqrt(l2) : 1.0f;
    out[3 * k] = n.x;
    out[3 * k + 1] = n.y;
    out[3 * k + 2] = n.z;
}
