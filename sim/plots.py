"""PNG plots of a flight: planned vs flown tracks, planned vs flown per-slot secrecy rates (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["plot_flown_tracks", "plot_flown_rates"]


def plot_flown_tracks(plan, report, tracks: dict, path, source: str = "telemetry") -> Path:
    sc = plan.scenario
    fig, ax = plt.subplots(figsize=(7, 6))
    for uav, planned, flown_slots, c in (("alice", plan.alice_m, report.alice_slots_enu_m, "tab:blue"),
                                         ("jack", plan.jack_m, report.jack_slots_enu_m, "tab:orange")):
        if planned is None:
            continue
        ax.plot(*planned.T, "-", color=c, lw=2.5, alpha=0.35, label=f"{uav}: planned")
        tr = tracks.get(uav)
        if tr is not None and len(tr):
            sel = (tr.t_s >= report.t0_s - 1e-9)
            ax.plot(tr.enu_m[sel, 0], tr.enu_m[sel, 1], "--", color=c, lw=1, label=f"{uav}: flown ({source})")
        if flown_slots is not None:
            ax.plot(flown_slots[:, 0], flown_slots[:, 1], "x", color=c, ms=5, label=f"{uav}: flown at slot times")
    ax.plot(*sc.bob_m, "^", color="tab:green", ms=11, label="Bob")
    ax.plot(*sc.eve_m, "v", color="tab:red", ms=11, label="Eve")
    if sc.n_targets:
        ax.plot(*sc.targets_m.T, "s", color="k", ms=6, label="targets")
    ax.set_xlabel("x (east) [m]")
    ax.set_ylabel("y (north) [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.set_title(f"{sc.name} / {plan.scheme}: planned vs flown ({'PASS' if report.passed else 'FAIL'})")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=120, format="png")
    plt.close(fig)
    return Path(path)


def plot_flown_rates(plan, report, path, other_cost: dict | None = None) -> Path:
    sc = plan.scenario
    n = np.arange(1, sc.n_slots + 1)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.bar(n - 0.2, report.planned_rates_bps_hz, width=0.4, color="tab:blue", alpha=0.8,
           label=f"planned (ASR {report.planned_asr_bps_hz:.3f})")
    ax.bar(n + 0.2, report.flown_rates_bps_hz, width=0.4, color="tab:green", alpha=0.8,
           label=f"flown (ASR {report.flown_asr_bps_hz:.3f})")
    if other_cost is not None and other_cost.get("available"):
        ax.plot(n, other_cost["flown_rates_bps_hz"], "o-", color="tab:red", ms=3, lw=1,
                label=f"{other_cost['control']} control, lockstep model (ASR {other_cost['flown_asr_bps_hz']:.3f})")
    sens = plan.targets >= 0
    ax.plot(n[sens], np.zeros(sens.sum()), "v", color="k", ms=5, label="sensing slot")
    ax.set_xlabel("slot n")
    ax.set_ylabel("secrecy rate [bps/Hz]")
    ax.set_xticks(n)
    ax.grid(True, axis="y", alpha=0.3)
    ax.set_title(f"{sc.name} / {plan.scheme}: secrecy rate per slot, planned vs flown")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120, format="png")
    plt.close(fig)
    return Path(path)
