"""Kernel-only A/B of the one-off cube -> lat-long's device work, alternating in one process
(2026-12-16, issue 12 item 3): a baseline tree's kernels from before the planar remap
(main at 4aa648e: envmap_pack_faces writing the planar data and the padded cube,
envmap_pack_ring, envmap_remap from the padded cube) against this tree's (envmap_pack_faces
writing the planar data only, envmap_remap_planar + envmap_remap_edges), 6 x 512^2 RGB
faces -> 2048 x 1024, 15 rounds; checks the two outputs are the same bits. Kernel-only:
no allocation, no Python, no result download.

    python bench/envmap_oneoff_ab.py BASELINE_TREE      (e.g. /work/main before the merge)
"""
import os
import sys
import time
from pathlib import Path

import numpy as np
import pyopencl as cl
import cltex.runtime as R
from cltex import envmap, device
from cltex.runtime import Runtime
import cltex.envmap_convert as C, cltex.envmap_pack as P
from cltex.envmap_tables import ring_entries
n, c, h = 512, 3, 1024; w = 2 * h; cnt = w * h; np2 = n + 2
RNG = np.random.default_rng(0)
faces = RNG.random((6, n, n, c), dtype=np.float32)
opts = (f"-DCLTEX_CHANNELS={c}", "-DCLTEX_STORAGE=0")
R.kernel_dir = lambda: Path(sys.argv[1]) / "kernels"; rm = Runtime()
km = dict(pack=rm.kernel("envmap_pack.cl", "envmap_pack_faces", opts), ring=rm.kernel("envmap_pack.cl", "envmap_pack_ring", opts))
R.kernel_dir = lambda: Path(__file__).resolve().parent.parent / "kernels"; rb = Runtime()
env = envmap.from_faces(faces)
ko = C.kernel_options(env, "seamless", np.float32)
for _ in range(3): envmap.to_latlong(env, h, runtime=rb)
sidx, wu, wv, edges, ne = C.remap_table(rb, n, "latlong", h, "y_up")
kb = dict(pack=rb.kernel("envmap_pack.cl", "envmap_pack_faces", opts), planar=rb.kernel("envmap.cl", "envmap_remap_planar", ko), edges=rb.kernel("envmap.cl", "envmap_remap_edges", ko))
# main's table: its padded-index remap on the same grid (the build kernel of main, run once)
R.kernel_dir = lambda: Path(sys.argv[1]) / "kernels"
km["remap"] = rm.kernel("envmap.cl", "envmap_remap", ko)
from cltex.envmap_tables import trig_tables
bld = rm.kernel("envmap.cl", "envmap_remap_build", ko + ("-DCLTEX_DST=1", "-DCLTEX_SUPER=1", "-DCLTEX_DST_IDENTITY"))
mt = [rm.empty(cnt * 4) for _ in range(3)]
lon, lat = trig_tables(rm, w, h, 1)
padded_m = P.padded_buffer(rm, c * 6 * np2 * np2)
planar_host = device.aligned_empty((c, 6, n, n))
pm = cl.Buffer(rm.context, cl.mem_flags.READ_WRITE | cl.mem_flags.USE_HOST_PTR, hostbuf=planar_host)
fm = device.host_buffer(rm, faces); flag_m = rm.empty(4)
outm = rm.empty(cnt * 12)
device.enqueue(rm, km["pack"], (fm, np.int32(n), pm, padded_m, flag_m), (n, n, 6), 128)
ent, count = ring_entries(rm, n, False)
device.enqueue(rm, km["ring"], (pm, np.int32(n), ent, padded_m), (count,))
device.enqueue(rm, bld, (padded_m, np.int32(n), np.int32(w), np.int32(h), *[np.float32(v) for v in np.eye(3).reshape(-1)], lon, lat, *mt, outm), (w, h, 1), 128)
rm.queue.finish()
fb = device.host_buffer(rb, faces); flag_b = rb.empty(4)
planar_b = device.aligned_empty((c, 6, n, n)); pb = cl.Buffer(rb.context, cl.mem_flags.READ_WRITE | cl.mem_flags.USE_HOST_PTR, hostbuf=planar_b)
outb = rb.empty(cnt * 12)
def baseline_oneoff():
    device.enqueue(rm, km["pack"], (fm, np.int32(n), pm, padded_m, flag_m), (n, n, 6), 128)
    device.enqueue(rm, km["ring"], (pm, np.int32(n), ent, padded_m), (count,))
    device.enqueue(rm, km["remap"], (padded_m, np.int32(n), *mt, np.int32(cnt), outm), (cnt,), 128)
    rm.queue.finish()
def baseline_kept():
    device.enqueue(rm, km["remap"], (padded_m, np.int32(n), *mt, np.int32(cnt), outm), (cnt,), 128); rm.queue.finish()
def this_kept():
    device.enqueue(rb, kb["planar"], (pb, np.int32(n), sidx, wu, wv, np.int32(cnt), outb), (cnt,), 128)
    device.enqueue(rb, kb["edges"], (pb, np.int32(n), edges, wu, wv, np.int32(cnt), outb), (ne,), 128)
    rb.queue.finish()
def this_oneoff():
    device.enqueue(rb, kb["pack"], (fb, np.int32(n), pb, flag_b), (n, n, 6), 128)
    this_kept()
fns = dict(baseline_oneoff=baseline_oneoff, this_oneoff=this_oneoff, baseline_kept=baseline_kept, this_kept=this_kept)
T = {k: [] for k in fns}
for f in fns.values(): f()
for _ in range(15):
    for k, f in fns.items():
        t = time.perf_counter(); f(); T[k].append(time.perf_counter() - t)
a = np.empty(cnt * 3, np.float32); b = np.empty(cnt * 3, np.float32)
cl.enqueue_copy(rm.queue, a, outm); cl.enqueue_copy(rb.queue, b, outb)
print("same output as the baseline:", np.array_equal(a, b), " load", os.getloadavg()[0])
for k, v in T.items(): print(f"{k:14s} kernel-only median {1e3*np.median(v):6.2f} ms  min {1e3*min(v):6.2f} ms")
