"""cltex against each peer on the study's charts: matched pairs, as a Markdown table.

    python bench/peers/study_pairs.py                 # measure: the pairs only, 25 rounds
    python bench/peers/study_pairs.py --rounds 41
    python bench/peers/study_pairs.py --csv STUDY_DIR # read a `cltex study` run's CSVs

Measuring runs the study's own functions (``cltex.study_cases.STUDIES``: the same work,
references and timing protocol as ``cltex study``, full sizes) with only the variants
the pairs need and more rounds, so that the ratios hold on a loaded machine: every task
of a block is timed once per round, in turn; times are medians. Run it in the peers' venv
(/work/shared/peers/setup.sh) with this checkout first on PYTHONPATH.

Each row: the peer's variant, cltex's variant doing the same job, both times (the
median of the study's rounds, repeated case) and errors, and cltex's time / the peer's
(below 1: cltex is faster). Noise pairs compare errors relative to the RMS of each
function's own reference (the functions differ: see cltex/study_peers.py).
"""
import argparse
import csv
import dataclasses
import os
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


def measure(rounds: int, folder: Path) -> None:
    """Run the paired studies with only the pairs' sizes; write their CSVs into folder."""
    from cltex.progress import Progress
    from cltex.runtime import resolve
    from cltex.study_cases import STUDIES
    from cltex.study_charts import write_csv
    from cltex.study_results import FULL
    sizes = dataclasses.replace(FULL, repeats=rounds, noise_octaves=(5, 12),
                                bump_widths=(512, 2048), env_sizes=(64, 128, 512),
                                env_prefiltered_max=0)
    rt = resolve(None)
    bars = lambda label, total, extra=0: Progress(total, enabled=False, name=label)
    folder.mkdir(parents=True, exist_ok=True)
    for study in dict.fromkeys(p[0] for p in PAIRS):
        rows, chart = STUDIES[study](sizes, rt, bars)
        write_csv(folder / f"study_{study}.csv", rows, chart)
    print(f"{rounds} rounds; load average at the end: "
          + " ".join(f"{x:.2f}" for x in os.getloadavg()))


def main(folder):
    out = ["| chart | peer variant | time | error | cltex variant | time | error "
           "| cltex time / peer's |",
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
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--csv", type=Path, help="read this study folder instead of measuring")
    ap.add_argument("--rounds", type=int, default=25)
    ap.add_argument("--out", type=Path, default=Path("study_pairs"),
                    help="where measuring writes its CSVs (default study_pairs/)")
    a = ap.parse_args()
    if a.csv is None:
        print(f"load average at the start: " + " ".join(f"{x:.2f}" for x in os.getloadavg()))
        measure(a.rounds, a.out)
    main(a.csv or a.out)
