/* perlin.h: Ken Perlin's Improved Noise (2002), value and analytic gradient.
 *
 * Lattice cell (X, Y, Z) in [0, 255], fraction (x, y, z) in [0, 1).
 *   fade(t)  = t^3 (t (6 t - 15) + 10),   fade'(t) = 30 t^2 (t - 1)^2
 *   hash(X, Y, Z) = p[p[p[X] + Y] + Z]     (p: 512 entries, a permutation twice)
 *   grad(h, x, y, z): h &= 15; u = h < 8 ? x : y;
 *                     v = h < 4 ? y : (h == 12 || h == 14 ? x : z);
 *                     (h & 1 ? -u : u) + (h & 2 ? -v : v)
 *   noise = trilinear blend of the 8 corner grads with weights fade(x), fade(y), fade(z).
 * The "+1" neighbour of each axis is passed in (X1, Y1, Z1) so that periodic noise can
 * wrap it; for plain noise X1 = (X0 + 1) & 255, which reproduces Perlin's A, AA, AB, ...
 * hashing exactly because p[i + 256] = p[i].
 * 2D noise is the 3D noise at z = 0 (Z0 = 0, fraction 0): fade(0) = 0 leaves only the
 * four z = 0 corners, so cltex_perlin2 evaluates those four and nothing else.
 */
#ifndef CLTEX_PERLIN_H
#define CLTEX_PERLIN_H

#include "common.h"

CLTEX_INLINE real cltex_fade(real t)
{
    return t * t * t * (t * (t * REAL_C(6.0) - REAL_C(15.0)) + REAL_C(10.0));
}

CLTEX_INLINE real cltex_dfade(real t)
{
    real s = t * (t - REAL_C(1.0));
    return REAL_C(30.0) * s * s;
}


/* CLTEX_LINK(a) = 0 * a: zero, but not foldable without fast-math (a could be inf or NaN).
 * Threading one corner's value into the next corner's input keeps PoCL's SLP pass, which
 * runs at clBuildProgram time on the single work-item, from pairing independent corners
 * into <2 x float> code: the work-item loop vectoriser, which runs later and is worth 3-5x
 * here, cannot widen instructions that already return vectors ("instruction return type
 * cannot be vectorized"; check with bench/vectorization.py).
 * With CLTEX_SERIAL_CORNERS (the host sets it for the octave counts where PoCL 3.0 /
 * LLVM 14 was measured to pair them anyway: 2D with 1-3 octaves, 3D with 1) the corner
 * hashes (CLTEX_HLINK) and grad's two selects (CLTEX_SERIAL) are chained too; that costs
 * about 25% at 8 octaves, so it is not the default. */
#define CLTEX_LINK(a) (REAL_C(0.0) * (a))
/* the same link, into an integer (a hash): (int)(0 * a) = 0 */
#define CLTEX_ILINK(a) ((int)(REAL_C(0.0) * (a)))
#ifdef CLTEX_SERIAL_CORNERS
#define CLTEX_HLINK(a) ((int)(REAL_C(0.0) * (a)))
#define CLTEX_SERIAL(expr, prev) ((expr) + REAL_C(0.0) * (prev))
#else
#define CLTEX_HLINK(a) 0
#define CLTEX_SERIAL(expr, prev) (expr)
#endif

/* Perlin's grad(), written with selects so that it vectorises. */
CLTEX_INLINE real cltex_grad(int h, real x, real y, real z)
{
    h &= 15;
    real u = h < 8 ? x : y;
    real v = CLTEX_SERIAL(h < 4 ? y : ((h == 12 || h == 14) ? x : z), u);
    /* the two signs are applied in different forms (select, multiply), so that LLVM's SLP
     * pass does not pair u and v into a <2 x float> (see CLTEX_LINK) */
    return ((h & 1) ? -u : u) + v * (real)(1 - (h & 2));
}

/* The gradient vector G_h with grad(h, d) = dot(G_h, d), as scalars. */
CLTEX_INLINE void cltex_grad_vec(int h, real *gx, real *gy, real *gz)
{
    h &= 15;
    real su = (h & 1) ? REAL_C(-1.0) : REAL_C(1.0);
    real sv = (h & 2) ? REAL_C(-1.0) : REAL_C(1.0);
    int vx = (h == 12 || h == 14);
    int vy = h < 4;
    *gx = (h < 8 ? su : REAL_C(0.0)) + (vx ? sv : REAL_C(0.0));
    *gy = (h < 8 ? REAL_C(0.0) : su) + (vy ? sv : REAL_C(0.0));
    *gz = (vx || vy) ? REAL_C(0.0) : sv;
}

#define CLTEX_LERP(t, a, b) ((a) + (t) * ((b) - (a)))


CLTEX_INLINE real cltex_perlin3(__constant const int *p, int X0, int X1, int Y0, int Y1,
                                int Z0, int Z1, real x, real y, real z)
{
    real u = cltex_fade(x), v = cltex_fade(y), w = cltex_fade(z);
    int AA = p[p[X0] + Y0], AB = p[p[X0] + Y1], BA = p[p[X1] + Y0], BB = p[p[X1] + Y1];
    real x1 = x - REAL_C(1.0), y1 = y - REAL_C(1.0), z1 = z - REAL_C(1.0);
    real n000 = cltex_grad(p[AA + Z0], x, y, z);
    real n100 = cltex_grad(p[BA + Z0] | CLTEX_HLINK(n000), x1 + CLTEX_LINK(n000), y, z);
    real n010 = cltex_grad(p[AB + Z0] | CLTEX_HLINK(n100), x + CLTEX_LINK(n100), y1, z);
    real n110 = cltex_grad(p[BB + Z0] | CLTEX_HLINK(n010), x1 + CLTEX_LINK(n010), y1, z);
    real n001 = cltex_grad(p[AA + Z1] | CLTEX_HLINK(n110), x + CLTEX_LINK(n110), y, z1);
    real n101 = cltex_grad(p[BA + Z1] | CLTEX_HLINK(n001), x1 + CLTEX_LINK(n001), y, z1);
    real n011 = cltex_grad(p[AB + Z1] | CLTEX_HLINK(n101), x + CLTEX_LINK(n101), y1, z1);
    real n111 = cltex_grad(p[BB + Z1] | CLTEX_HLINK(n011), x1 + CLTEX_LINK(n011), y1, z1);
    return CLTEX_LERP(w, CLTEX_LERP(v, CLTEX_LERP(u, n000, n100), CLTEX_LERP(u, n010, n110)),
                         CLTEX_LERP(v, CLTEX_LERP(u, n001, n101), CLTEX_LERP(u, n011, n111)));
}

CLTEX_INLINE real cltex_perlin2(__constant const int *p, int X0, int X1, int Y0, int Y1,
                                real x, real y)
{
    real u = cltex_fade(x), v = cltex_fade(y);
    int AA = p[p[X0] + Y0], AB = p[p[X0] + Y1], BA = p[p[X1] + Y0], BB = p[p[X1] + Y1];
    real x1 = x - REAL_C(1.0), y1 = y - REAL_C(1.0), z = REAL_C(0.0);
    real n00 = cltex_grad(p[AA], x, y, z);
    real n10 = cltex_grad(p[BA] | CLTEX_HLINK(n00), x1 + CLTEX_LINK(n00), y, z);
    real n01 = cltex_grad(p[AB] | CLTEX_HLINK(n10), x + CLTEX_LINK(n10), y1, z);
    real n11 = cltex_grad(p[BB] | CLTEX_HLINK(n01), x1 + CLTEX_LINK(n01), y1, z);
    return CLTEX_LERP(v, CLTEX_LERP(u, n00, n10), CLTEX_LERP(u, n01, n11));
}

/* CLTEX_GRAD_CHAIN (noise.cl sets it where needed): chain the corners of cltex_perlin3_grad,
 * corner k's hash waiting for corner k - 1's value (CLTEX_ILINK). The eight corners are
 * independent isomorphic chains, and where a compare's operand tree reaches into them (LLVM's
 * SLP pass starts from compares and tries to pair the two operands of each binary operation
 * it meets on the way down, such as b1 - b0 or n[1] - n[0] of the blends), it pairs two of
 * them into <2 x float> code: see CLTEX_LINK. Only a full chain stops it: with corners that
 * merely share an ancestor (a tree of links) it still pairs the siblings. The chain makes
 * the gradient kernel about 35% slower (fBm 3D, 8 octaves), so it is only set where needed. */

/* Value and gradient d/d(x, y, z) (through *dx, *dy, *dz) of the 3D noise.
 * With T the trilinear blend of corner values n_ijk = G_ijk . d_ijk:
 *   dn/dx = T(G.x) + fade'(x) dT/du, and likewise for y (v) and z (w). */
CLTEX_INLINE real cltex_perlin3_grad(__constant const int *p, int X0, int X1, int Y0, int Y1,
                                     int Z0, int Z1, real x, real y, real z,
                                     real *dx, real *dy, real *dz)
{
    real u = cltex_fade(x), v = cltex_fade(y), w = cltex_fade(z);
    int AA = p[p[X0] + Y0], AB = p[p[X0] + Y1], BA = p[p[X1] + Y0], BB = p[p[X1] + Y1];
    real x1 = x - REAL_C(1.0), y1 = y - REAL_C(1.0), z1 = z - REAL_C(1.0);
    real gx[8], gy[8], gz[8], n[8];
    /* corner k = i + 2 j + 4 l for the corner (X_i, Y_j, Z_l) */
    int h[8] = { p[AA + Z0], p[BA + Z0], p[AB + Z0], p[BB + Z0],
                 p[AA + Z1], p[BA + Z1], p[AB + Z1], p[BB + Z1] };
#pragma unroll
    for (int k = 0; k < 8; ++k) {
#ifdef CLTEX_GRAD_CHAIN
        /* corner k's hash chained to corner k - 1's value (n[7] stands in for k = 0, where
         * the link is not taken): see CLTEX_GRAD_CHAIN above */
        cltex_grad_vec(h[k] | (k ? CLTEX_ILINK(n[(k + 7) & 7]) : 0), &gx[k], &gy[k], &gz[k]);
#else
        cltex_grad_vec(h[k], &gx[k], &gy[k], &gz[k]);
#endif
        n[k] = gx[k] * ((k & 1) ? x1 : x) + gy[k] * ((k & 2) ? y1 : y) + gz[k] * ((k & 4) ? z1 : z);
    }
    real a0 = CLTEX_LERP(u, n[0], n[1]), a1 = CLTEX_LERP(u, n[2], n[3]);
    real a2 = CLTEX_LERP(u, n[4], n[5]), a3 = CLTEX_LERP(u, n[6], n[7]);
    real b0 = CLTEX_LERP(v, a0, a1), b1 = CLTEX_LERP(v, a2, a3);
#define CLTEX_TRI(g) CLTEX_LERP(w, CLTEX_LERP(v, CLTEX_LERP(u, g[0], g[1]), CLTEX_LERP(u, g[2], g[3])), \
                                   CLTEX_LERP(v, CLTEX_LERP(u, g[4], g[5]), CLTEX_LERP(u, g[6], g[7])))
    real dTdu = CLTEX_LERP(w, CLTEX_LERP(v, n[1] - n[0], n[3] - n[2]),
                              CLTEX_LERP(v, n[5] - n[4], n[7] - n[6]));
    *dx = CLTEX_TRI(gx) + cltex_dfade(x) * dTdu;
    *dy = CLTEX_TRI(gy) + cltex_dfade(y) * CLTEX_LERP(w, a1 - a0, a3 - a2);
    *dz = CLTEX_TRI(gz) + cltex_dfade(z) * (b1 - b0);
#undef CLTEX_TRI
    return CLTEX_LERP(w, b0, b1);
}

#endif /* CLTEX_PERLIN_H */
