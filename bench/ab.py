"""Whole processes of two or more commands, paired as bench/whole_process.py pairs them
(interleaved rounds, each command once per round in alternating order, medians of wall
clock and of the child's user + system CPU): an A/B of one change, the tree before it
against the tree after, or a command against its peer.

    python bench/ab.py ROUNDS 'COMMAND A' 'COMMAND B' ['COMMAND C' ...]

The tree before a change, e.g.: ``git worktree add /tmp/before HEAD~1`` and, as command A,
``python -c "import sys; sys.path.insert(0, '/tmp/before'); sys.argv = ['cltex', 'render',
'-o', 'a.png']; import cli; cli.run()"`` (its cli and cltex first on sys.path, the kernels
beside them). Prints each command's medians and its ratio to A.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from whole_process import paired  # noqa: E402


def main() -> int:
    if len(sys.argv) < 4:
        raise SystemExit(__doc__)
    rounds = int(sys.argv[1])
    cmds = {chr(65 + i): c for i, c in enumerate(sys.argv[2:])}
    res = paired(cmds, rounds, Path.cwd(), warmup=1)
    base = res["A"][0]
    for k, (wall, cpu) in res.items():
        print(f"{k}: {wall:.3f} s (CPU {cpu:.3f})  {wall / base:.3f}x A   {cmds[k]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
