"""PNG plots of plans: trajectories with nodes and sensing slots, per-slot secrecy rates.

matplotlib with the non-interactive Agg backend (no screen needed).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["plot_trajectories", "plot_secrecy_rates"]

_COLORS = plt.rcParams["axes.prop_cycle"].by_key()["color"]


def plot_trajectories(plans, path: str | Path, title: str | None = None) -> Path:
    """Alice (solid) and Jack (dashed) tracks of each plan, Bob, Eve, targets; sensing slots circled."""
    sc = plans[0].scenario
    fig, ax = plt.subplots(figsize=(7, 6))
    for i, p in enumerate(plans):
        c = _COLORS[i % len(_COLORS)]
        ax.plot(*p.alice_m.T, "-", color=c, marker=".", ms=4, label=f"{p.scheme}: Alice")
        if p.jack_m is not None:
            ax.plot(*p.jack_m.T, "--", color=c, marker="x", ms=3, label=f"{p.scheme}: Jack")
        sens = np.flatnonzero(p.targets >= 0) + 1
        if sens.size:
            ax.plot(*p.alice_m[sens].T, "o", mfc="none", mec=c, ms=9)
    ax.plot(*sc.bob_m, "^", color="tab:green", ms=11, label="Bob")
    ax.plot(*sc.eve_m, "v", color="tab:red", ms=11, label="Eve")
    if sc.n_targets:
        ax.plot(*sc.targets_m.T, "s", color="k", ms=7, label="targets")
        for k, g in enumerate(sc.targets_m):
            ax.annotate(f"g{k + 1}", g, textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax.plot([], [], "o", mfc="none", mec="gray", ms=9, label="sensing slot (Alice)")
    ax.set_xlabel("x (east) [m]")
    ax.set_ylabel("y (north) [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.set_title(title or f"{sc.name}: UAV trajectories")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=120, format="png")
    plt.close(fig)
    return out


def plot_secrecy_rates(plans, path: str | Path, title: str | None = None) -> Path:
    """Per-slot secrecy rate (16)-(17) of each plan; sensing slots marked with filled markers."""
    sc = plans[0].scenario
    n = np.arange(1, sc.n_slots + 1)
    width = 0.8 / len(plans)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for i, p in enumerate(plans):
        c = _COLORS[i % len(_COLORS)]
        r = p.metrics.secrecy_rate_bps_hz
        ax.bar(n - 0.4 + width * (i + 0.5), r, width=width, color=c, alpha=0.85,
               label=f"{p.scheme} (ASR {p.asr_bps_hz:.3f})")
        sens = p.targets >= 0
        ax.plot(n[sens] - 0.4 + width * (i + 0.5), r[sens], "v", color="k", ms=4)
    ax.plot([], [], "v", color="k", ms=4, label="sensing slot")
    ax.set_xlabel("slot n")
    ax.set_ylabel("secrecy rate [bps/Hz]")
    ax.set_xticks(n)
    ax.grid(True, axis="y", alpha=0.3)
    ax.set_title(title or f"{sc.name}: secrecy rate per slot")
    ax.legend(fontsize=8)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=120, format="png")
    plt.close(fig)
    return out
