"""The render's hot kernels stay vectorised by PoCL's work-item loop vectoriser.

One out-of-line builtin (floor, clamp, mix, sqrt ...) or two isomorphic chains that LLVM's
SLP pass pairs into <2 x float> code silently stop the vectoriser (kernels/common.h), and a
kernel then runs 3-4x slower with the same results: shade and shadow_lookup had done so
unnoticed (37.8 and 32.3 ms of a 1024^2 render, 9.3 and 10.1 ms vectorised). Each program
is built with the options the render uses, in a child process with POCL_VECTORIZER_REMARKS
and no kernel cache; every work-item loop must report "vectorized loop".
"""

import os
import subprocess
import sys

import pytest

from cltex import raster_attributes, shade, shadow
from cltex.scene import ShadowSpec

CHILD = """
import sys
import pyopencl as cl
from cltex import runtime
rt = runtime.Runtime()
src = runtime.load_source(sys.argv[1])
prg = cl.Program(rt.context, src).build(options=list(sys.argv[2:]) + ["-I", str(runtime.kernel_dir())])
prg.get_info(cl.program_info.BINARIES)       # PoCL generates the work-group functions here
"""

CASES = {
    # the render's shading program: per-pixel albedo, SH9 ambient, one shadowed light
    "shade": ("shade.cl", shade.shade_options((shade.Light(),), 1, srgb=False, shadowed=1, sh=True)),
    "shadow_lookup pcf": ("shadow.cl", shadow.kernel_options(ShadowSpec(), cube=False)),
    "shadow_lookup hard": ("shadow.cl", shadow.kernel_options(ShadowSpec(filter="hard"), cube=False)),
    "shadow_lookup_gbuffer pcf": ("shadow.cl", shadow.kernel_options(ShadowSpec(), cube=False)
                                  + ("-DCLTEX_SHADOW_GBUFFER",)),
    # the render's glossy and mirror terms (reflect_add), and reflect_shade (glass, the API)
    "reflect_add": ("reflect.cl", ("-DCLTEX_SRC=0", "-DCLTEX_FILTER=2", "-DCLTEX_CHANNELS=3",
                                   "-DREFLECT_ADD", "-DREFLECT_TABLE")),
    "reflect_shade": ("reflect.cl", ("-DCLTEX_SRC=0", "-DCLTEX_FILTER=2", "-DCLTEX_CHANNELS=3")),
    "gbuffer_resolve": ("gbuffer.cl", raster_attributes._options(False)),
    "gbuffer_resolve width": ("gbuffer.cl", raster_attributes._options("width")),
    "gbuffer_resolve footprint": ("gbuffer.cl", raster_attributes._options(True)),
    "gbuffer_resolve width device": ("gbuffer.cl", raster_attributes._options("width") + ("-DGB_DEVICE",)),
}


def remarks(filename: str, options) -> list:
    env = dict(os.environ, POCL_VECTORIZER_REMARKS="1", POCL_KERNEL_CACHE="0")
    out = subprocess.run([sys.executable, "-c", CHILD, filename, *options], env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    text = out.stdout + out.stderr
    return [p.strip()[:120] for p in text.split("<unknown>:0:0: ")
            if p.startswith(("vectorized loop", "loop not vectorized:"))]


@pytest.mark.parametrize("case", sorted(CASES))
def test_render_kernels_vectorise(runtime, case):
    platform = runtime.device.platform.name
    if "Portable Computing Language" not in platform:
        pytest.skip(f"PoCL's vectoriser remarks only ({platform.strip()})")
    filename, options = CASES[case]
    got = remarks(filename, options)
    if not got:
        pytest.skip("this PoCL prints no vectoriser remarks")
    refused = [r for r in got if r.startswith("loop not vectorized:")]
    assert not refused and any(r.startswith("vectorized loop") for r in got), (case, got)
