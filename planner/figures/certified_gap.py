"""The ``certified_gap`` figure: how the coupled mission bound's certified gap falls with time.

Drawn from the history file ``benchmarks/certified_gap.py`` writes (mission, leaves, time_s,
bound_bps_hz, certified_gap_percent per refinement round): one line per mission, the gap in percent
against seconds, with the 0.5 % target of the certification issue dashed.
"""

from __future__ import annotations

import csv
from pathlib import Path

__all__ = ["plot"]


def plot(history_csv, out_png) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series: dict[str, list] = {}
    with Path(history_csv).open() as f:
        for row in csv.DictReader(f):
            series.setdefault(row["mission"], []).append((float(row["time_s"]), float(row["certified_gap_percent"])))
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    for name, pts in series.items():
        t, g = zip(*pts)
        ax.plot(t, g, marker=".", label=name)
    ax.axhline(0.5, color="k", ls="--", lw=0.8, label="0.5 % target")
    ax.set_xlabel("time spent on the coupled bound [s]")
    ax.set_ylabel("certified gap (bound - fast) / fast [%]")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
