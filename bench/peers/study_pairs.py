"""cltex against each peer on the study's charts: matched pairs read from the CSVs that
``cltex study`` writes (same work, same run, same rounds), as a Markdown table.

    python bench/peers/study_pairs.py STUDY_DIR

Each row: the peer's variant, cltex's variant doing the same job, both times (the
median of the study's rounds, repeated case) and errors, and cltex's time / the peer's
(below 1: cltex is faster). Noise pairs compare errors relative to the RMS of each
function's own reference (the functions differ: see cltex/study_peers.py).
"""
import csv
import sys
from pathlib import Path

# (study, peer variant, cltex variant)
PAIRS = [
    ("noise", "FastNoiseLite 5 oct", "5 oct f32 p32"),
    ("noise", "FastNoiseSIMD 5 oct", "5 oct f32 p32"),
    ("noise", "FastNoiseSIMD 5 oct", "5 oct f32 hash p32"),
    ("noise", "FastNoiseLite 12 oct", "12 oct f32 band"),
    ("noise", "FastNoiseSIMD 12 oct", "12 oct f32 band"),
    ("bump", "NumPy central 512x256", "central 512x256 f32"),
    ("bump", "NumPy central 2048x1024", "central 2048x1024 f32"),
    ("envmap", "GL seamless 128", "seamless 128"),
    ("envmap", "GL nearest 64", "nearest 64"),
    ("envmap", "GL trilinear 512", "trilinear 512"),
    ("envmap", "GL trilinear 512", "trilinear bias -1 512"),
    ("envmap_latlong", "py360 bilinear 512", "bilinear 512"),
    ("envmap_latlong", "py360 bilinear 512", "seamless auto-k 512"),
    ("envmap_latlong", "py360 bilinear 128", "seamless 128"),
    ("envmap_latlong", "GL seamless 512", "seamless 512"),
    ("envmap_latlong", "GL seamless 128", "seamless 128"),
]


def read(path):
    with open(path, newline="") as fh:
        return {r["variant"]: r for r in csv.DictReader(fh)}


def main(folder):
    out = ["| chart | peer variant | time | error | cltex variant | time | error | cltex time / peer's |",
           "|---|---|---:|---:|---|---:|---:|---:|"]
    cache = {}
    for study, peer, mine in PAIRS:
        path = Path(folder) / f"study_{study}.csv"
        if not path.exists():
            continue
        rows = cache.setdefault(study, read(path))
        if peer not in rows or mine not in rows:
            out.append(f"| {study} | {peer} | (not measured) | | {mine} | | | |")
            continue
        p, c = rows[peer], rows[mine]
        tp, tc = float(p["time_s"]), float(c["time_s"])
        out.append(f"| {study} | {peer} | {tp * 1e3:.3g} ms | {float(p['error']):.3g} | {mine} | "
                   f"{tc * 1e3:.3g} ms | {float(c['error']):.3g} | {tc / tp:.2f} |")
    print("\n".join(out))


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "study")
