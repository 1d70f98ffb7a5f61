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
 *
 * Two lattices give h for a corner (X, Y, Z):
 *   perlin (default)  h = p[p[p[X] + Y] + Z], X, Y, Z in [0, 255]: Perlin's table, a
 *                     gather per lookup (14 per 3D corner set).
 *   hash (CLTEX_HASH) h = rev4(((seed ^ X Px ^ Y Py ^ Z Pz) * M) >> 28) in unsigned
 *                     32-bit arithmetic, X, Y, Z the cells mod 2^32 (the lattice repeats
 *                     every 2^32 cells, or with the period): no memory access at all.
 *                     Px, Py, Pz, M are FastNoise2's primes (501125321, 1136930381,
 *                     1720413743, 0x27d4eb2d); the top four bits of the product, which
 *                     depend on every bit of the cell, read from bit 31 down (rev4), pick
 *                     Perlin's gradient, so both lattices share its 12 directions.
 * Every function takes CLTEX_LATTICE_PARAMS (the table and the seed) and works on realv /
 * intv, so that one source gives the scalar kernels and the CLTEX_LANES-wide ones.
 */
#ifndef CLTEX_PERLIN_H
#define CLTEX_PERLIN_H

#include "common.h"

CLTEX_INLINE realv cltex_fade(realv t)
{
    return t * t * t * (t * (t * REAL_C(6.0) - REAL_C(15.0)) + REAL_C(10.0));
}

CLTEX_INLINE realv cltex_dfade(realv t)
{
    realv s = t * (t - REAL_C(1.0));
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
#if CLTEX_LANES == 1
#define CLTEX_LINK(a) (REAL_C(0.0) * (a))
/* the same link, into an integer (a hash): (int)(0 * a) = 0 */
#define CLTEX_ILINK(a) ((int)(REAL_C(0.0) * (a)))
#else
/* explicit lanes need no vectoriser, so nothing to keep apart */
#define CLTEX_LINK(a) REAL_C(0.0)
#define CLTEX_ILINK(a) 0
#endif
#if defined(CLTEX_SERIAL_CORNERS) && CLTEX_LANES == 1
#define CLTEX_HLINK(a) ((int)(REAL_C(0.0) * (a)))
#define CLTEX_SERIAL(expr, prev) ((expr) + REAL_C(0.0) * (prev))
#else
#define CLTEX_HLINK(a) 0
#define CLTEX_SERIAL(expr, prev) (expr)
#endif

#define CLTEX_LATTICE_PARAMS __constant const int *p, int seed
#define CLTEX_LATTICE_ARGS p, seed
#ifdef CLTEX_HASH
#define CLTEX_PRIME_X 501125321
#define CLTEX_PRIME_Y 1136930381
#define CLTEX_PRIME_Z 1720413743
/* a corner's hash from the seed-xored, primed coordinates: h is its top nibble, which
 * cltex_grad reads in place (bit 31 = h & 8, ..., bit 28 = h & 1) */
CLTEX_INLINE intv cltex_hash(intv v)
{
    return CLTEX_AS_INT(CLTEX_AS_UINT(v) * 0x27d4eb2du);
}
/* c * prime in wrapping (unsigned) arithmetic; CLTEX_PRIMED1 that of the next cell c1,
 * which is c + 1 (a multiply saved) except where a period wraps it */
#define CLTEX_PRIMED(c, prime) CLTEX_AS_INT(CLTEX_AS_UINT(c) * (uint)(prime))
#ifdef CLTEX_PERIODIC
#define CLTEX_PRIMED1(c, c1, prime) CLTEX_PRIMED(c1, prime)
#else
#define CLTEX_PRIMED1(c, c1, prime) CLTEX_AS_INT(CLTEX_AS_UINT(c) * (uint)(prime) + (uint)(prime))
#endif
#else
#if CLTEX_LANES == 1
#define CLTEX_GATHER(p, i) ((p)[i])
#else
/* one table lookup per lane: OpenCL C has no gather */
CLTEX_INLINE intv cltex_gather(__constant const int *p, intv i)
{
    intv r;
    r.s0 = p[i.s0]; r.s1 = p[i.s1]; r.s2 = p[i.s2]; r.s3 = p[i.s3];
#if CLTEX_LANES >= 8
    r.s4 = p[i.s4]; r.s5 = p[i.s5]; r.s6 = p[i.s6]; r.s7 = p[i.s7];
#endif
#if CLTEX_LANES == 16
    r.s8 = p[i.s8]; r.s9 = p[i.s9]; r.sa = p[i.sa]; r.sb = p[i.sb];
    r.sc = p[i.sc]; r.sd = p[i.sd]; r.se = p[i.se]; r.sf = p[i.sf];
#endif
    return r;
}
#define CLTEX_GATHER(p, i) cltex_gather(p, i)
#endif
#endif

/* Perlin's grad(), written with selects so that it vectorises. With the hash lattice, h
 * is the whole hash and the index is its top four bits read downwards (bit 31 is h & 1,
 * bit 30 h & 2, bit 29 h & 4, bit 28 h & 8), so that u's sign is a float's sign bit
 * already: the same tests on those bits. */
#ifdef CLTEX_HASH
#if CLTEX_LANES == 16 && defined(__AVX512F__) && defined(__clang__) && !defined(CLTEX_FP64)
/* On AVX-512, the gradient as three 16-entry tables indexed by the top nibble t (one
 * vpermps each, as FastNoise2 does on AVX-512): G[t] = Perlin's G_rev4(t). The dot with
 * the zero component adds an exact 0, so the value is the select form's. */
#define CLTEX_GRAD_TABLES
#ifdef CLTEX_HASH
#define CLTEX_GX ((realv)(1, 0, 1, 1, 1, 0, 1, -1, -1, 0, -1, 0, -1, 0, -1, 0))
#define CLTEX_GY ((realv)(1, 1, 0, 1, -1, 1, 0, 1, 1, -1, 0, -1, -1, -1, 0, -1))
#define CLTEX_GZ ((realv)(0, 1, 1, 0, 0, -1, -1, 0, 0, 1, 1, 1, 0, -1, -1, -1))
#define CLTEX_NIBBLE(h) CLTEX_AS_INT(CLTEX_AS_UINT(h) >> 28)
#else
/* Perlin's table: G[h & 15] in his order (vpermps reads the low four bits itself) */
#define CLTEX_GX ((realv)(1, -1, 1, -1, 1, -1, 1, -1, 0, 0, 0, 0, 1, 0, -1, 0))
#define CLTEX_GY ((realv)(1, 1, -1, -1, 0, 0, 0, 0, 1, -1, 1, -1, 1, -1, 1, -1))
#define CLTEX_GZ ((realv)(0, 0, 0, 0, 1, 1, -1, -1, 1, 1, -1, -1, 0, 1, 0, -1))
#define CLTEX_NIBBLE(h) (h)
#endif
#define CLTEX_PERMUTE(table, t) __builtin_ia32_permvarsf512(table, t)
#endif
#define CLTEX_H1 ((int)0x80000000u)   /* h & 1: the sign of u, already a float's sign bit */
#define CLTEX_H2 0x40000000             /* h & 2: the sign of v */
#define CLTEX_H4 0x20000000             /* h & 4 */
#define CLTEX_H8 0x10000000             /* h & 8: u = y */
CLTEX_INLINE realv cltex_grad(intv h, realv x, realv y, realv z)
{
#ifdef CLTEX_GRAD_TABLES
    intv t = CLTEX_NIBBLE(h);
    return CLTEX_PERMUTE(CLTEX_GX, t) * x + CLTEX_PERMUTE(CLTEX_GY, t) * y
         + CLTEX_PERMUTE(CLTEX_GZ, t) * z;
#else
    realv u = CLTEX_RCOND((h & CLTEX_H8) == 0) ? x : y;                        /* h < 8 */
    realv v = CLTEX_RCOND((h & (CLTEX_H8 | CLTEX_H4)) == 0) ? y                 /* h < 4 */
            : (CLTEX_RCOND((h & (CLTEX_H8 | CLTEX_H4 | CLTEX_H1)) == (CLTEX_H8 | CLTEX_H4))
               ? x : z);                                                     /* 12, 14 */
    /* bit tests and masks, not shifts: LLVM folds a shift of the hash's product into
     * another multiply */
#ifdef CLTEX_FP64
    return (CLTEX_RCOND((h & CLTEX_H1) != 0) ? -u : u) + (CLTEX_RCOND((h & CLTEX_H2) != 0) ? -v : v);
#else
    return CLTEX_AS_REAL(CLTEX_AS_BITS(u) ^ (h & CLTEX_H1))
         + (CLTEX_RCOND((h & CLTEX_H2) != 0) ? -v : v);
#endif
#endif
}
#else
CLTEX_INLINE realv cltex_grad(intv h, realv x, realv y, realv z)
{
    h &= 15;
    realv u = CLTEX_RCOND(h < 8) ? x : y;
    realv v = CLTEX_SERIAL(CLTEX_RCOND(h < 4) ? y : (CLTEX_RCOND((h & 13) == 12) ? x : z), u);
#if CLTEX_LANES == 1
    /* the two signs are applied in different forms (select, multiply), so that LLVM's SLP
     * pass does not pair u and v into a <2 x float> (see CLTEX_LINK) */
    return ((h & 1) ? -u : u) + v * (real)(1 - (h & 2));
#else
    /* the signs as sign-bit flips: bit 0 to bit 31, bit 1 to bit 31 */
    intv s1 = CLTEX_AS_INT(CLTEX_AS_UINT(h) << 31), s2 = CLTEX_AS_INT(CLTEX_AS_UINT(h & 2) << 30);
    return CLTEX_AS_REAL(CLTEX_AS_BITS(u) ^ s1) + CLTEX_AS_REAL(CLTEX_AS_BITS(v) ^ s2);
#endif
}
#endif

/* The gradient vector G_h with grad(h, d) = dot(G_h, d), as scalars. */
CLTEX_INLINE void cltex_grad_vec(intv h, realv *gx, realv *gy, realv *gz)
{
#ifdef CLTEX_GRAD_TABLES
    intv t = CLTEX_NIBBLE(h);
    *gx = CLTEX_PERMUTE(CLTEX_GX, t);
    *gy = CLTEX_PERMUTE(CLTEX_GY, t);
    *gz = CLTEX_PERMUTE(CLTEX_GZ, t);
#else
#ifdef CLTEX_HASH
    /* the index: the top nibble read downwards (see cltex_grad) */
    h = ((h >> 31) & 1) | ((h >> 29) & 2) | ((h >> 27) & 4) | ((h >> 25) & 8);
#else
    h &= 15;
#endif
    realv su = CLTEX_RCOND((h & 1) != 0) ? CLTEX_RV(REAL_C(-1.0)) : CLTEX_RV(REAL_C(1.0));
    realv sv = CLTEX_RCOND((h & 2) != 0) ? CLTEX_RV(REAL_C(-1.0)) : CLTEX_RV(REAL_C(1.0));
    intv vx = h == 12 || h == 14;
    intv vy = h < 4;
    realv zero = CLTEX_RV(REAL_C(0.0));
    *gx = (CLTEX_RCOND(h < 8) ? su : zero) + (CLTEX_RCOND(vx) ? sv : zero);
    *gy = (CLTEX_RCOND(h < 8) ? zero : su) + (CLTEX_RCOND(vy) ? sv : zero);
    *gz = CLTEX_RCOND(vx || vy) ? zero : sv;
#endif
}

#define CLTEX_LERP(t, a, b) ((a) + (t) * ((b) - (a)))

/* The corner hashes: CLTEX_CORNERS_XY sets AA, BA, AB, BB from the x and y cells (A = X0,
 * B = X1 along x; the second letter Y0 or Y1), CLTEX_CORNER(ab, Z) gives corner (ab, Z)'s h. */
#ifdef CLTEX_HASH
#define CLTEX_CORNERS_XY                                                         \
    intv xp0 = CLTEX_PRIMED(X0, CLTEX_PRIME_X) ^ seed;                           \
    intv xp1 = CLTEX_PRIMED1(X0, X1, CLTEX_PRIME_X) ^ seed;                      \
    intv yp0 = CLTEX_PRIMED(Y0, CLTEX_PRIME_Y);                                  \
    intv yp1 = CLTEX_PRIMED1(Y0, Y1, CLTEX_PRIME_Y);                             \
    intv AA = xp0 ^ yp0, AB = xp0 ^ yp1, BA = xp1 ^ yp0, BB = xp1 ^ yp1;
#define CLTEX_CORNERS_Z intv zp0 = CLTEX_PRIMED(Z0, CLTEX_PRIME_Z);              \
    intv zp1 = CLTEX_PRIMED1(Z0, Z1, CLTEX_PRIME_Z);
#define CLTEX_CORNER(ab, zc) cltex_hash((ab) ^ zp##zc)
#define CLTEX_CORNER2(ab) cltex_hash(ab)
#else
#define CLTEX_CORNERS_XY                                                         \
    intv A = CLTEX_GATHER(p, X0), B = CLTEX_GATHER(p, X1);                       \
    intv AA = CLTEX_GATHER(p, A + Y0), AB = CLTEX_GATHER(p, A + Y1);             \
    intv BA = CLTEX_GATHER(p, B + Y0), BB = CLTEX_GATHER(p, B + Y1);
#define CLTEX_CORNERS_Z intv zp0 = Z0, zp1 = Z1;
#define CLTEX_CORNER(ab, zc) CLTEX_GATHER(p, (ab) + zp##zc)
#define CLTEX_CORNER2(ab) CLTEX_GATHER(p, ab)
#endif

CLTEX_INLINE realv cltex_perlin3(CLTEX_LATTICE_PARAMS, intv X0, intv X1, intv Y0, intv Y1,
                                 intv Z0, intv Z1, realv x, realv y, realv z)
{
    realv u = cltex_fade(x), v = cltex_fade(y), w = cltex_fade(z);
    CLTEX_CORNERS_XY
    CLTEX_CORNERS_Z
    realv x1 = x - REAL_C(1.0), y1 = y - REAL_C(1.0), z1 = z - REAL_C(1.0);
    realv n000 = cltex_grad(CLTEX_CORNER(AA, 0), x, y, z);
    realv n100 = cltex_grad(CLTEX_CORNER(BA, 0) | CLTEX_HLINK(n000), x1 + CLTEX_LINK(n000), y, z);
    realv n010 = cltex_grad(CLTEX_CORNER(AB, 0) | CLTEX_HLINK(n100), x + CLTEX_LINK(n100), y1, z);
    realv n110 = cltex_grad(CLTEX_CORNER(BB, 0) | CLTEX_HLINK(n010), x1 + CLTEX_LINK(n010), y1, z);
    realv n001 = cltex_grad(CLTEX_CORNER(AA, 1) | CLTEX_HLINK(n110), x + CLTEX_LINK(n110), y, z1);
    realv n101 = cltex_grad(CLTEX_CORNER(BA, 1) | CLTEX_HLINK(n001), x1 + CLTEX_LINK(n001), y, z1);
    realv n011 = cltex_grad(CLTEX_CORNER(AB, 1) | CLTEX_HLINK(n101), x + CLTEX_LINK(n101), y1, z1);
    realv n111 = cltex_grad(CLTEX_CORNER(BB, 1) | CLTEX_HLINK(n011), x1 + CLTEX_LINK(n011), y1, z1);
    return CLTEX_LERP(w, CLTEX_LERP(v, CLTEX_LERP(u, n000, n100), CLTEX_LERP(u, n010, n110)),
                         CLTEX_LERP(v, CLTEX_LERP(u, n001, n101), CLTEX_LERP(u, n011, n111)));
}

CLTEX_INLINE realv cltex_perlin2(CLTEX_LATTICE_PARAMS, intv X0, intv X1, intv Y0, intv Y1,
                                 realv x, realv y)
{
    realv u = cltex_fade(x), v = cltex_fade(y);
    CLTEX_CORNERS_XY
    realv x1 = x - REAL_C(1.0), y1 = y - REAL_C(1.0), z = CLTEX_RV(REAL_C(0.0));
    realv n00 = cltex_grad(CLTEX_CORNER2(AA), x, y, z);
    realv n10 = cltex_grad(CLTEX_CORNER2(BA) | CLTEX_HLINK(n00), x1 + CLTEX_LINK(n00), y, z);
    realv n01 = cltex_grad(CLTEX_CORNER2(AB) | CLTEX_HLINK(n10), x + CLTEX_LINK(n10), y1, z);
    realv n11 = cltex_grad(CLTEX_CORNER2(BB) | CLTEX_HLINK(n01), x1 + CLTEX_LINK(n01), y1, z);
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
CLTEX_INLINE realv cltex_perlin3_grad(CLTEX_LATTICE_PARAMS, intv X0, intv X1, intv Y0, intv Y1,
                                      intv Z0, intv Z1, realv x, realv y, realv z,
                                      realv *dx, realv *dy, realv *dz)
{
    realv u = cltex_fade(x), v = cltex_fade(y), w = cltex_fade(z);
    CLTEX_CORNERS_XY
    CLTEX_CORNERS_Z
    realv x1 = x - REAL_C(1.0), y1 = y - REAL_C(1.0), z1 = z - REAL_C(1.0);
    realv gx[8], gy[8], gz[8], n[8];
    /* corner k = i + 2 j + 4 l for the corner (X_i, Y_j, Z_l) */
    intv h[8] = { CLTEX_CORNER(AA, 0), CLTEX_CORNER(BA, 0), CLTEX_CORNER(AB, 0), CLTEX_CORNER(BB, 0),
                  CLTEX_CORNER(AA, 1), CLTEX_CORNER(BA, 1), CLTEX_CORNER(AB, 1), CLTEX_CORNER(BB, 1) };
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
    realv a0 = CLTEX_LERP(u, n[0], n[1]), a1 = CLTEX_LERP(u, n[2], n[3]);
    realv a2 = CLTEX_LERP(u, n[4], n[5]), a3 = CLTEX_LERP(u, n[6], n[7]);
    realv b0 = CLTEX_LERP(v, a0, a1), b1 = CLTEX_LERP(v, a2, a3);
#define CLTEX_TRI(g) CLTEX_LERP(w, CLTEX_LERP(v, CLTEX_LERP(u, g[0], g[1]), CLTEX_LERP(u, g[2], g[3])), \
                                   CLTEX_LERP(v, CLTEX_LERP(u, g[4], g[5]), CLTEX_LERP(u, g[6], g[7])))
    realv dTdu = CLTEX_LERP(w, CLTEX_LERP(v, n[1] - n[0], n[3] - n[2]),
                               CLTEX_LERP(v, n[5] - n[4], n[7] - n[6]));
    *dx = CLTEX_TRI(gx) + cltex_dfade(x) * dTdu;
    *dy = CLTEX_TRI(gy) + cltex_dfade(y) * CLTEX_LERP(w, a1 - a0, a3 - a2);
    *dz = CLTEX_TRI(gz) + cltex_dfade(z) * (b1 - b0);
#undef CLTEX_TRI
    return CLTEX_LERP(w, b0, b1);
}

#endif /* CLTEX_PERLIN_H */
