"""Progress of a batch: a tqdm bar on a terminal, plain periodic lines elsewhere, nothing when quiet.

One reporter for every long batch (``glvol drr dataset``, ``glvol bench registration`` on Dask, ``glvol
bench scale``). :meth:`Progress.failure` prints a failed task as it happens (not with "quiet");
the commands print their failures again in their summary, which ``--quiet`` does not silence.
"""
from __future__ import annotations

import sys
import time

from .. import validation

#: Modes of :class:`Progress`: "auto" = "bar" when the stream is a terminal, else "lines".
MODES = ("auto", "bar", "lines", "quiet")
#: Seconds between two plain progress lines (mode "lines").
LINE_INTERVAL_S = 10.0


class Progress:
    """Count finished tasks of a batch and show it.

    Parameters
    ----------
    total : int
        Tasks of the batch (those to run, not those skipped as done).
    description : str
        Shown before the count, e.g. ``"glvol drr dataset"``.
    mode : {"auto", "bar", "lines", "quiet"}
        "bar": a tqdm bar; "lines": one plain line every ``interval_s`` seconds and at the end;
        "quiet": nothing; "auto": "bar" when ``stream`` is a terminal, else "lines".
    stream : file, optional
        Default ``sys.stderr``.
    interval_s : float, s
        Seconds between plain lines.
    unit : str
        What a task is, in the lines ("shards", "registrations").
    """

    def __init__(self, total: int, description: str, mode: str = "auto", stream=None, interval_s: float = LINE_INTERVAL_S,
                 unit: str = "tasks"):
        self.total = validation.integer(total, "Progress total", lo=0)
        self.mode = validation.choice(mode, "progress mode", MODES)
        self.stream = sys.stderr if stream is None else stream
        if self.mode == "auto":
            self.mode = "bar" if getattr(self.stream, "isatty", lambda: False)() else "lines"
        self.description, self.unit = description, unit
        self.interval_s = validation.number(interval_s, "Progress interval_s", lo=0.0)
        self.done = self.failed = 0
        self.t0 = self._last_line = time.perf_counter()
        self._bar = None
        if self.mode == "bar":
            from tqdm import tqdm

            self._bar = tqdm(total=self.total, desc=description, unit=f" {unit}", file=self.stream, leave=True,
                             dynamic_ncols=True)

    def update(self, n: int = 1, failed: bool = False) -> None:
        """``n`` more tasks finished (``failed``: they failed)."""
        self.done += n
        self.failed += n if failed else 0
        if self._bar is not None:
            self._bar.update(n)
            if self.failed:
                self._bar.set_postfix(failed=self.failed, refresh=False)
        elif self.mode == "lines":
            now = time.perf_counter()
            if now - self._last_line >= self.interval_s or self.done >= self.total:
                self._line(now)

    def failure(self, text: str) -> None:
        """Report one failed task (a line of its own, above the bar)."""
        self.write(text)

    def write(self, text: str) -> None:
        """A line of its own (above the bar; nothing when quiet)."""
        if self.mode == "quiet":
            return
        if self._bar is not None:
            self._bar.write(text, file=self.stream)
        else:
            print(text, file=self.stream, flush=True)

    def _line(self, now: float) -> None:
        self._last_line = now
        elapsed = now - self.t0
        rate = self.done / elapsed if elapsed > 0 else float("nan")
        left = (self.total - self.done) / rate if rate > 0 else float("nan")
        share = 100.0 * self.done / self.total if self.total else 100.0
        failed = f", {self.failed} failed" if self.failed else ""
        eta = f", about {left:.0f} s left" if self.done < self.total and left == left else ""
        print(f"{self.description}: {self.done}/{self.total} {self.unit} ({share:.0f} %){failed}, {elapsed:.0f} s, "
              f"{rate:.2f} {self.unit}/s{eta}", file=self.stream, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        elif self.mode == "lines" and self.done < self.total:  # stopped early: say where
            self._line(time.perf_counter())

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
