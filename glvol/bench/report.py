"""Benchmark records: timing helpers, JSON output, readable tables, plot files."""
from __future__ import annotations

import json
import os
import platform
import statistics
import sys
import time
from datetime import datetime, timezone
from pathlib import Path


def time_ms(fn, repeats: int, warmup: int = 1) -> dict:
    """Run ``fn`` (which must block until the GPU is done) and return median/min/max ms."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return {"median_ms": statistics.median(times), "min_ms": min(times), "max_ms": max(times), "runs": repeats}


def machine() -> dict:
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    return {"host": platform.node(), "cpus": os.cpu_count(), "python": platform.python_version(),
            "load_average": load, "time": datetime.now(timezone.utc).isoformat(timespec="seconds")}


def write_json(path, benchmark: str, records: list) -> Path:
    from ..io.files import atomic_output

    path = Path(path)
    text = json.dumps({"benchmark": benchmark, "machine": machine(), "records": records}, indent=2, default=_jsonable)
    with atomic_output(path) as tmp:
        tmp.write_text(text + "\n")
    return path


def _jsonable(x):
    try:
        return x.tolist()
    except AttributeError:
        return str(x)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) < 1000 else f"{v:,.0f}"
    return "" if v is None else str(v)


def format_table(records: list, columns: list) -> str:
    """Markdown table of ``columns`` (keys; a (key, header) pair renames) over ``records``."""
    cols = [(c, c) if isinstance(c, str) else c for c in columns]
    rows = [[_fmt(r.get(k)) for k, _ in cols] for r in records]
    widths = [max(len(h), *(len(row[i]) for row in rows)) if rows else len(h) for i, (_, h) in enumerate(cols)]
    line = lambda cells: "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths)) + " |"
    out = [line([h for _, h in cols]), "|" + "|".join("-" * (w + 2) for w in widths) + "|"]
    out += [line(r) for r in rows]
    return "\n".join(out)


def print_table(records: list, columns: list, title: str = "") -> None:
    if title:
        print(f"\n{title}  ({machine()['time']}, load {machine()['load_average']})\n")
    print(format_table(records, columns))


def pyplot(what: str):
    """``matplotlib.pyplot`` on the Agg backend (no display needed), or None when matplotlib is not
    installed: then one warning line says that no ``what`` plots are written."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print(f"glvol: warning: matplotlib is not installed (pip install 'glvol[bench]'); no {what} plots written",
              file=sys.stderr)
        return None
    return plt


def save_figure(fig, path) -> Path:
    """``fig`` as a PNG at ``path`` (its folder made), written atomically so that no half-written plot
    stands at ``path``, then closed; returns the path."""
    import matplotlib.pyplot as plt

    from ..io.files import atomic_output

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
    return path
