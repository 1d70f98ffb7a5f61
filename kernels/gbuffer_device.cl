/* gbuffer_device.cl: the G-buffer's upload into the planar device layout that bump.cl and
 * shade.cl read (cltex/gbuffer_device.py), and the list of pixels whose uv frame
 * degenerates. A small program of its own: it builds in a fraction of bump.cl's time.
 *
 * Build options: CLTEX_FP64 (double planes).
 */
#include "color.h"

/* The pixels bump_normals_fix must redo: hits whose frame is degenerate or within 1% of
 * the threshold (|det| <= 1.01e-3 scale, a superset of the kernels' own test, which the
 * fix kernels then make exactly). flag: one char per pixel. */
#if !defined(CLTEX_ENTRY) || defined(CLTEX_ENTRY_FLAGS)
__kernel void bump_fallback_flags(__global const real *g, int pad, int npix, __global char *flag)
{
    int i = get_global_id(0);
    g += pad;
    real nx = g[3 * npix + i], ny = g[4 * npix + i], nz = g[5 * npix + i];
    real ux = g[6 * npix + i], uy = g[7 * npix + i], uz = g[8 * npix + i];
    real vx = g[9 * npix + i], vy = g[10 * npix + i], vz = g[11 * npix + i];
    real ax = vy * nz - vz * ny, ay = vz * nx - vx * nz, az = vx * ny - vy * nx;
    real det = ux * ax + uy * ay + uz * az;
    real scale = ux * ux + uy * uy + uz * uz + vx * vx + vy * vy + vz * vz;
    flag[i] = (g[15 * npix + i] > REAL_C(0.5)) & !(cltex_abs(det) > REAL_C(1.01e-3) * scale);
}
#endif

/* Interleaved (npix, C) float32 to C planes of npix reals at dst + offset, one kernel per
 * channel count (deinterleave1, 2, 3: one program for all): the device G-buffer is packed
 * by these on first use (cltex.gbuffer_device.device_gbuffer), 5-10x faster than NumPy's
 * strided copies. */
#define CLTEX_DEINTERLEAVE(C)                                                              \
__kernel void deinterleave##C(__global const float *src, int npix, int offset,             \
                              __global real *dst)                                         \
{                                                                                         \
    int i = get_global_id(0);                                                             \
    dst += offset;                                                                        \
    _Pragma("unroll")                                                                     \
    for (int c = 0; c < C; ++c)                                                           \
        dst[c * npix + i] = (real)src[C * i + c];                                         \
}
#if !defined(CLTEX_ENTRY) || defined(CLTEX_ENTRY_DEINTERLEAVE)
CLTEX_DEINTERLEAVE(1)
CLTEX_DEINTERLEAVE(2)
CLTEX_DEINTERLEAVE(3)
#endif
