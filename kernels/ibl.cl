/* ibl.cl: SH9 irradiance per normal (kernels/ibl.h), for tests and cltex.ibl.sh9_evaluate.
 *
 * n: planar unit normals (3 planes of `count`), out: planar RGB (3 planes of `count`),
 * out = max(E(n), 0) of the 27 constants c (cltex.ibl.sh9_constants). Exact launches
 * over `count` work-items (cltex.device.enqueue), no bounds check.
 */
#include "ibl.h"

__kernel void ibl_sh9(__constant const float *c, __global const float *n, int count,
                      __global float *out)
{
    int i = get_global_id(0);
    float r, g, b;
    cltex_sh9_irradiance(c, n[i], n[count + i], n[2 * count + i], &r, &g, &b);
    out[i] = r;
    out[count + i] = g;
    out[2 * count + i] = b;
}
