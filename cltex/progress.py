"""Progress on stderr for long runs (``cltex bake``, ``cltex study``): a tqdm bar when tqdm
is installed, else one line per finished step.

    bar = Progress(len(jobs), name="cltex bake", unit="job", prefix="cltex bake:")
    for job in jobs:
        ...
        bar.step(f"ok {job}")           # tqdm: the bar moves; else "cltex bake: [1/3] ok ..."
    bar.close()
"""

from __future__ import annotations

import sys

__all__ = ["Progress"]


class Progress:
    """Progress of ``total`` steps on stderr.

    total : int        the steps counted in the lines ``[i/total]``
    enabled : bool     False: silent (every method does nothing)
    name : str         the tqdm bar's description
    unit : str         the tqdm bar's unit
    prefix : str       what the lines start with (default: ``name``)
    extra : int        more tqdm steps than ``total`` (``tick``s: e.g. timing rounds)

    The bar is tqdm's when ``import tqdm`` works, else each ``step`` prints the line
    ``<prefix> [i/total] <text>`` and each ``note`` the line ``<prefix>: <text>``.
    """

    def __init__(self, total: int, *, enabled: bool = True, name: str = "",
                 unit: str = "step", prefix: str | None = None, extra: int = 0):
        self.total, self.enabled, self.done = total, enabled, 0
        self.prefix = name if prefix is None else prefix
        self.bar = None
        if enabled:
            try:
                from tqdm import tqdm
            except ImportError:
                tqdm = None
            if tqdm is not None:
                self.bar = tqdm(total=total + extra, desc=name, unit=unit, file=sys.stderr)

    def step(self, text: str, *, postfix: str | None = None, keep: bool = False) -> None:
        """One step done. Without tqdm: the line ``<prefix> [i/total] <text>``. With tqdm:
        the bar moves one step, showing ``postfix`` after it if given; ``keep`` also
        writes ``text`` above the bar (for what must stay on screen: failures, warnings)."""
        self.done += 1
        if not self.enabled:
            return
        if self.bar is not None:
            if postfix is not None:
                self.bar.set_postfix_str(postfix, refresh=False)
            if keep:
                self.bar.write(text, file=sys.stderr)
            self.bar.update(1)
        else:
            print(f"{self.prefix} [{self.done}/{self.total}] {text}", file=sys.stderr,
                  flush=True)

    def note(self, text: str) -> None:
        """A remark that counts no step: the bar's postfix, or the line ``<prefix>: <text>``."""
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.set_postfix_str(text)
        else:
            print(f"{self.prefix}: {text}", file=sys.stderr, flush=True)

    def tick(self) -> None:
        """One of the ``extra`` steps done: the tqdm bar moves; no line of its own."""
        if self.bar is not None:
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
