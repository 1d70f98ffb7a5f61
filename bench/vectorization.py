"""Reports, for each noise kernel variant, whether PoCL's work-item loop vectoriser
vectorised it (LLVM's loop-vectorize remark), since one SLP-paired instruction or one
out-of-line builtin call silently costs 2.5-5x (see kernels/common.h).

    python bench/vectorization.py          # PoCL only; prints one line per variant
"""

import itertools
import os
import subprocess
import tempfile
import sys

SNIPPET = """
import numpy as np, cltex.noise as N
nz = N.Noise(pattern={pattern!r}, octaves={octaves}, lacunarity={lac}, period={period})
if {points}:
    N.noise_at(np.zeros((64, {dim}), np.float32), nz, gradient={grad})
else:
    N.noise_image(nz, 64, z={z}, band_limit=False, gradient={grad})
"""


def vectorized(**kw) -> str:
    # a fresh cltex program-binary cache too: a cached binary is not compiled, so it prints
    # no remarks (and would read as "NOT vectorized")
    kw["z"] = None if kw["dim"] == 2 else 0.5
    with tempfile.TemporaryDirectory(prefix="cltex-vec-") as cache:
        env = dict(os.environ, POCL_VECTORIZER_REMARKS="1", POCL_KERNEL_CACHE="0",
                   CLTEX_CACHE_DIR=cache)
        out = subprocess.run([sys.executable, "-c", SNIPPET.format(**kw)], env=env,
                             capture_output=True, text=True)
    text = out.stdout + out.stderr
    if out.returncode:
        return "error: " + text.strip().splitlines()[-1]
    if "vectorized loop" in text:
        return "vectorized"
    reason = [p for p in text.split("<unknown>") if "not vectorized:" in p]
    return "NOT vectorized" + (": " + reason[0].split("not vectorized:")[1].strip() if reason else "")


def main() -> int:
    bad = 0
    for pattern, dim, grad, points in itertools.product(
            ("fbm", "turbulence", "ridged", "marble", "wood"), (2, 3), (False, True), (False, True)):
        for extra in ({"lac": 2.0, "period": None}, {"lac": 2.0, "period": 4}, {"lac": 1.9, "period": None}):
            if extra != {"lac": 2.0, "period": None} and (pattern != "fbm" or grad or points):
                continue
            res = vectorized(pattern=pattern, dim=dim, grad=grad, points=points, octaves=8, **extra)
            bad += res != "vectorized"
            print(f"{pattern:10s} {dim}D {'grad ' if grad else 'value'} {'points' if points else 'grid  '} "
                  f"lac={extra['lac']} period={extra['period']}: {res}", flush=True)
    print(f"{bad} variant(s) not vectorized")
    return 0


if __name__ == "__main__":
    sys.exit(main())
