/* mikktspace.h: reading and baking tangent-space normals on MikkTSpace frames, float32
 * (the float64 reference is cltex/mikktspace.py: frames_at, to_world, from_world).
 *
 * A mesh's corner table (cltex.mikktspace.corner_frames as float32): per face f and corner
 * k, 7 floats at tab[(3 f + k) 7 ..]: vertex normal xyz, MikkTSpace tangent xyz, sign.
 * At barycentrics b the frame is the unnormalised interpolation vT = sum b_k T_k,
 * vN = sum b_k N_k, s = sign(sum b_k s_k), vB = s (vN x vT) (MikkTSpace's pixel-shader
 * rule): a value c reads as normalize(c.x vT + c.y vB + c.z vN); the baker writes the exact
 * inverse normalize(M^-1 n), M = [vT vB vN] (Cramer's rule; (0, 0, 1) where M is singular).
 */
#ifndef CLTEX_MIKKTSPACE_H
#define CLTEX_MIKKTSPACE_H

typedef struct { float3 t; float s; float3 n; } cltex_mikk_frame;

inline cltex_mikk_frame cltex_mikk_frame_at(__global const float *tab, int f, float3 b)
{
    __global const float *c = tab + (size_t)f * 21;
    float w[3] = {b.x, b.y, b.z};
    float3 t = (float3)(0.0f), n = (float3)(0.0f);
    float s = 0.0f;
    for (int k = 0; k < 3; k++) {
        __global const float *q = c + 7 * k;
        n += w[k] * (float3)(q[0], q[1], q[2]);
        t += w[k] * (float3)(q[3], q[4], q[5]);
        s += w[k] * q[6];
    }
    cltex_mikk_frame fr;
    fr.t = t;
    fr.s = s < 0.0f ? -1.0f : 1.0f;
    fr.n = n;
    return fr;
}

inline float3 cltex_mikk_to_world(float3 c, cltex_mikk_frame fr)
{
    float3 b = fr.s * cross(fr.n, fr.t);
    float3 v = c.x * fr.t + c.y * b + c.z * fr.n;
    float l = length(v);
    return l > 1e-30f ? v / l : fr.n;
}

inline float3 cltex_mikk_from_world(float3 n, cltex_mikk_frame fr)
{
    float3 b = fr.s * cross(fr.n, fr.t);
    /* M = [t b n] (columns); M^-1 n by Cramer: c_i = det(M with column i = n) / det M */
    float det = dot(fr.t, cross(b, fr.n));
    if (!(fabs(det) > 1e-12f))
        return (float3)(0.0f, 0.0f, 1.0f);
    float3 c = (float3)(dot(n, cross(b, fr.n)), dot(fr.t, cross(n, fr.n)),
                        dot(fr.t, cross(b, n))) / det;
    float l = length(c);
    return l > 1e-30f ? c / l : (float3)(0.0f, 0.0f, 1.0f);
}

#endif
