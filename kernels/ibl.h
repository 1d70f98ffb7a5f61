/* ibl.h: diffuse image-based lighting, the irradiance of nine SH coefficients.
 *
 * E(n) = sum_{l <= 2} A_l sum_m L_lm Y_lm(n) (Ramamoorthi and Hanrahan 2001, eq. 13) as a
 * polynomial in the unit normal n = (x, y, z), in the frame the coefficients were
 * projected in (cltex.ibl.sh_project's world frame, +Z up in cltex render):
 *
 *     E_ch(n) = sum_k c[3 k + ch] q_k,   ch = 0, 1, 2 (r, g, b),
 *     q = (1, x, y, z, x y, y z, x z, x^2 - y^2, z^2)            (cltex.ibl.SH9_LAYOUT)
 *
 * c: the 27 floats of cltex.ibl.sh9_constants(coefs, scale), monomial-major, already
 * multiplied by A_l, the SH normalisations and scale. The result is clamped at >= 0: near
 * a bright sun nine coefficients ring, and E goes negative on the side facing away from
 * it (the true E never does). n must be unit length (no normalisation here).
 * Scalar code, no builtins (PoCL's vectoriser, see common.h).
 */
#ifndef CLTEX_IBL_H
#define CLTEX_IBL_H
#include "common.h"

CLTEX_INLINE void cltex_sh9_irradiance(__constant const float *c, float nx, float ny, float nz,
                                       float *r, float *g, float *b)
{
    float q1 = nx * ny, q2 = ny * nz, q3 = nx * nz, q4 = nx * nx - ny * ny, q5 = nz * nz;
    float er = c[0] + c[3] * nx + c[6] * ny + c[9] * nz + c[12] * q1 + c[15] * q2
             + c[18] * q3 + c[21] * q4 + c[24] * q5;
    /* each channel after the previous (CLTEX_AFTER, color.h): SLP would pair the three
     * isomorphic sums into <3 x float> code the work-item vectoriser cannot widen */
    float eg = c[1] + CLTEX_AFTER(er) + c[4] * nx + c[7] * ny + c[10] * nz + c[13] * q1 + c[16] * q2
             + c[19] * q3 + c[22] * q4 + c[25] * q5;
    float eb = c[2] + CLTEX_AFTER(eg) + c[5] * nx + c[8] * ny + c[11] * nz + c[14] * q1 + c[17] * q2
             + c[20] * q3 + c[23] * q4 + c[26] * q5;
    *r = er > 0.0f ? er : 0.0f;
    *g = eg > 0.0f ? eg : 0.0f;
    *b = eb > 0.0f ? eb : 0.0f;
}

#endif
