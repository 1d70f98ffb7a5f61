/* bake.cl: the per-texel ends of cltex.bake's texture functions (cltex/bake_textures.py),
 * float32, so a bake's host work is gathers and copies only.
 *
 *   bake_tangent_rgb  world-space normals -> tangent-space RGB on the texel's frame
 *   bake_mikk_rgb     the same on the texel's MikkTSpace frame (what bakes write)
 *   bake_levels8      [0, 1] values (optionally linear, sRGB-encoded first) -> 8-bit levels
 *
 * The device G-buffer g is gbuffer_device.cl's planar layout (pad values, then planes
 * 0-2 position, 3-5 normal, 6-8 p_u, 9-11 p_v, 12-14 view_dir, 15 mask, 16-17 uv).
 */
#include "color.h"
#include "mikktspace.h"

/* Texel i: T = normalize(p_u - (p_u . N) N) (where that is ~0: the unit vector along
 * x, or y where |N.x| >= 0.9, made perpendicular to N), B = sigma N x T with
 * sigma = sign((p_u x p_v) . N), c = (n . T, s n . B, n . N), rgb = (c + 1) / 2 written
 * interleaved at out[3 i]; (0.5, 0.5, 1) where mask <= 0.5. n: 3 planes of npix.
 * The float64 NumPy reference is bake_textures.tangent_frame / tangent_space. */
__kernel void bake_tangent_rgb(__global const float *g, int pad, int npix,
                               __global const float *n, float s, __global float *out)
{
    int i = get_global_id(0);
    g += pad;
    float r = 0.5f, gg = 0.5f, b = 1.0f;
    if (g[15 * npix + i] > 0.5f) {
        float Nx = g[3 * npix + i], Ny = g[4 * npix + i], Nz = g[5 * npix + i];
        float ux = g[6 * npix + i], uy = g[7 * npix + i], uz = g[8 * npix + i];
        float vx = g[9 * npix + i], vy = g[10 * npix + i], vz = g[11 * npix + i];
        float d = ux * Nx + uy * Ny + uz * Nz;
        float tx = ux - d * Nx, ty = uy - d * Ny, tz = uz - d * Nz;
        float ln = sqrt(tx * tx + ty * ty + tz * tz);
        if (ln > 1e-12f) {
            tx /= ln; ty /= ln; tz /= ln;
        } else {
            int ax = fabs(Nx) < 0.9f;
            float ex = ax ? 1.0f : 0.0f, ey = ax ? 0.0f : 1.0f;
            float e = ex * Nx + ey * Ny;
            tx = ex - e * Nx; ty = ey - e * Ny; tz = -e * Nz;
            float la = sqrt(tx * tx + ty * ty + tz * tz);
            la = la > 1e-30f ? la : 1e-30f;
            tx /= la; ty /= la; tz /= la;
        }
        float cx = uy * vz - uz * vy, cy = uz * vx - ux * vz, cz = ux * vy - uy * vx;
        float sigma = (cx * Nx + cy * Ny + cz * Nz) < 0.0f ? -1.0f : 1.0f;
        float bx = sigma * (Ny * tz - Nz * ty), by = sigma * (Nz * tx - Nx * tz),
              bz = sigma * (Nx * ty - Ny * tx);
        float px = n[i], py = n[npix + i], pz = n[2 * npix + i];
        r = 0.5f * (px * tx + py * ty + pz * tz + 1.0f);
        gg = 0.5f * (s * (px * bx + py * by + pz * bz) + 1.0f);
        b = 0.5f * (px * Nx + py * Ny + pz * Nz + 1.0f);
    }
    out[3 * i] = r;
    out[3 * i + 1] = gg;
    out[3 * i + 2] = b;
}

/* Values v[i] (i < count) to 8-bit levels: rint(255 clip(f(v), 0, 1)), f the sRGB encode
 * (IEC 61966-2-1, color.h) where srgb != 0, else the identity: imageio.to_unorm of
 * color.linear_to_srgb, f in float32, the rounding exact (color.h cltex_unorm8). */
__kernel void bake_levels8(__global const float *v, int count, int srgb, __global uchar *out)
{
    int i = get_global_id(0);
    if (i >= count)
        return;
    float c = v[i];
    c = c < 0.0f ? 0.0f : (c > 1.0f ? 1.0f : c);    /* NaN stays NaN: -> 0 below */
    out[i] = cltex_unorm8(srgb ? cltex_linear_to_srgb(c) : c);
}

/* bake_mikk_rgb: as bake_tangent_rgb, on the texel's MikkTSpace frame instead
 * (mikktspace.h: c = cltex_mikk_from_world(n, frame at face[i], bary[3 i ..]), the exact
 * inverse of how glTF, Blender and cltex's renderer read a map), c.y times s (green);
 * (0.5, 0.5, 1) where mask <= 0.5 or the face is out of 0..faces-1. */
__kernel void bake_mikk_rgb(__global const float *g, int pad, int npix,
                            __global const float *n, __global const int *face,
                            __global const float *bary, __global const float *tab, int faces,
                            float s, __global float *out)
{
    int i = get_global_id(0);
    if (i >= npix)
        return;
    g += pad;
    float3 c = (float3)(0.0f, 0.0f, 1.0f);
    int f = face[i];
    if (g[15 * npix + i] > 0.5f && f >= 0 && f < faces) {
        float3 nn = (float3)(n[i], n[npix + i], n[2 * npix + i]);
        c = cltex_mikk_from_world(nn, cltex_mikk_frame_at(tab, f, vload3(i, bary)));
        c.y *= s;
    }
    vstore3(0.5f * (c + 1.0f), i, out);
}
