/* envmap_sky.cl: the procedural sky (cltex.envmap_maps.sky_radiance, its float64
 * reference) evaluated on the device at the texel centres of a cube of n x n faces, OpenGL
 * conventions (envmap_reference.FACE_TABLE): a zenith-to-horizon gradient above, a ground
 * colour below, blended over a soft horizon line, plus a sun disc with a one-degree edge.
 *
 * With u the unit texel direction (+Y up) and y = u_y: up = sqrt(max(y, 0)),
 * b = clamp(20 y + 1/2, 0, 1), rgb = ground + (horizon - ground + (zenith - horizon) up) b;
 * where u . s > cos_edge (s the unit sun), the angle a to the sun in degrees (from the
 * chord |u - s|: 2 asin(|u - s| / 2), accurate near the sun where acos is not) adds
 * clamp(edge - a, 0, 1) disc, edge = radius + 1/2 and disc the sun's radiance.
 * Output: (3, 6, n, n) float32 planes, global size (n, 6 n). No builtin calls outside the
 * disc's branch (PoCL's vectoriser, common.h).
 */
#include "common.h"

__kernel void envmap_sky(__global float *out, int n, float sx, float sy, float sz,
                         float zr, float zg, float zb, float hr, float hg, float hb,
                         float gr, float gg, float gb, float cos_edge, float edge,
                         float dr, float dg, float db)
{
    int col = get_global_id(0), row = get_global_id(1);
    int face = row / n, t = row - face * n;
    float cs = 2.0f * ((float)col + 0.5f) / (float)n - 1.0f;
    float ct = 2.0f * ((float)t + 0.5f) / (float)n - 1.0f;
    /* faces +X, -X, +Y, -Y, +Z, -Z: s along -Z, +Z, +X, +X, +X, -X; t along -Y, -Y, +Z, -Z, -Y, -Y */
    float x = face == 0 ? 1.0f : (face == 1 ? -1.0f : (face == 5 ? -cs : cs));
    float y = face == 2 ? 1.0f : (face == 3 ? -1.0f : -ct);
    float z = face == 0 ? -cs : (face == 1 ? cs : (face == 2 ? ct : (face == 3 ? -ct
            : (face == 4 ? 1.0f : -1.0f))));
    float inv = cltex_rsqrt(x * x + y * y + z * z);
    float ux = x * inv, uy = y * inv, uz = z * inv;
    float yp = uy > 0.0f ? uy : 0.0f;
    float up = yp * cltex_rsqrt(yp > 1e-30f ? yp : 1e-30f);        /* sqrt(yp), 0 at 0 */
    float b = 20.0f * uy + 0.5f;
    b = b < 0.0f ? 0.0f : (b > 1.0f ? 1.0f : b);
    float r = (up * (zr - hr) + (hr - gr)) * b + gr;
    float g = (up * (zg - hg) + (hg - gg)) * b + gg;
    float bl = (up * (zb - hb) + (hb - gb)) * b + gb;
    if (ux * sx + uy * sy + uz * sz > cos_edge) {                 /* near the sun only */
        float ex = ux - sx, ey = uy - sy, ez = uz - sz;
        float a = 2.0f * asin(0.5f * sqrt(ex * ex + ey * ey + ez * ez)) * 57.29577951308232f;
        float disc = edge - a;
        disc = disc < 0.0f ? 0.0f : (disc > 1.0f ? 1.0f : disc);
        r += disc * dr;
        g += disc * dg;
        bl += disc * db;
    }
    int plane = 6 * n * n, i = row * n + col;
    out[i] = r;
    out[plane + i] = g;
    out[2 * plane + i] = bl;
}
