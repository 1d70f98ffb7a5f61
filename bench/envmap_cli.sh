#!/usr/bin/env bash
# Whole-process cube cross -> lat-long, cltex against py360convert + OpenCV (issue 12,
# item 3), paired in one hyperfine run so that the machine's load hits both alike:
#
#   [BASELINE=TREE] bash bench/envmap_cli.sh [PYTHON] [RUNS]
#
# PYTHON: an interpreter with cltex, py360convert and opencv installed (default: .venv's);
# the command under test is the `cltex` console script beside it. The input, a 2048 x 1536
# horizontal cross of 512^2 faces of the procedural sky, is made once in a temporary
# folder; both write a 2048 x 1024 PNG (cltex's --size is the lat-long's height).
# BASELINE=TREE adds a third command: the same conversion by another checkout's cli.py,
# cltex and kernels, from the same interpreter (e.g. BASELINE=/work/main).
# Prints hyperfine's summary and the medians (hyperfine's own line gives means).
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
py="${1:-$here/.venv/bin/python}"
py="$(cd "$(dirname "$py")" && pwd)/$(basename "$py")"     # absolute, links kept (a venv's)
runs="${2:-15}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
cd "$work"
"$py" -c "from cltex import envmap; envmap.save(envmap.procedural('sky', 512), 'sky_cross.png')"
extra=()
if [ -n "${BASELINE:-}" ]; then
    printf '%s\n' "import pathlib, sys" "sys.path.insert(0, '$BASELINE')" "import cltex.runtime" \
        "cltex.runtime.kernel_dir = lambda: pathlib.Path('$BASELINE') / 'kernels'" \
        "from cli import main" "sys.exit(main())" > baseline_cli.py
    extra=(-n baseline "$py baseline_cli.py envmap convert sky_cross.png base.png --to latlong --size 1024")
fi
hyperfine -N --warmup 2 -r "$runs" --export-json times.json "${extra[@]}" \
    -n cltex "$(dirname "$py")/cltex envmap convert sky_cross.png ll.png --to latlong --size 1024" \
    -n py360convert "$py $here/bench/peers/py360_convert.py sky_cross.png peer.png 1024"
"$py" - <<'EOF'
import json
r = {x["command"]: sorted(x["times"]) for x in json.load(open("times.json"))["results"]}
med = {k: v[len(v) // 2] if len(v) % 2 else (v[len(v) // 2 - 1] + v[len(v) // 2]) / 2 for k, v in r.items()}
print("medians: " + ", ".join(f"{k} {1e3 * m:.0f} ms" for k, m in med.items())
      + f"; cltex / py360convert {med['cltex'] / med['py360convert']:.2f}")
EOF
