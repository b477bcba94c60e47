"""Figure outputs: ``<name>.csv`` (one row per point and scheme) and ``<name>.png``.

Infeasible sweep points are drawn as gaps (NaN breaks the line) with an "infeasible"
marker and annotation at the bottom of the axes; they are never plotted as an ASR of 0.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..outputs import atomic_write  # noqa: E402
from ..plan import Plan  # noqa: E402
from ..plots import plot_secrecy_rates, plot_trajectories  # noqa: E402
from .spec import METRICS, FigureSpec, Point  # noqa: E402

__all__ = ["write_figure"]

_COLORS = {"proposed": "tab:blue", "fast": "tab:purple", "fhf_bf": "tab:orange", "fhf": "tab:green", "single_uav": "tab:red"}
_STYLES = ["-", "--", ":", "-."]
_MARKERS = ["o", "s", "^", "D"]


def _fmt(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.6g}"
    return v


def write_figure(spec: FigureSpec, points: list[Point], results: list[dict], out_dir: Path) -> tuple[Path, Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path, png_path = out_dir / f"{spec.name}.csv", out_dir / f"{spec.name}.png"
    if spec.kind == "sweep":
        atomic_write(csv_path, lambda t: _sweep_csv(spec, points, results, t))
        atomic_write(png_path, lambda t: _sweep_png(spec, points, results, t))
    else:
        plans = [Plan.from_dict(r["plan"]) for r in results if r["feasible"]]
        infeasible = [(p.scheme, r["reason"]) for p, r in zip(points, results) if not r["feasible"]]
        atomic_write(csv_path, lambda t: _plan_csv(spec, plans, infeasible, t))
        atomic_write(png_path, lambda t: _plan_png(spec, plans, infeasible, t))
    return csv_path, png_path


def _sweep_csv(spec, points, results, path):
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        worst = spec.metric == "worst_case_asr"  # the column only where the figure shows it
        w.writerow(["figure", "series", "x_key", "x", "scheme", "asr_bps_hz", "sum_rate_bps_hz"]
                   + (["worst_case_asr_bps_hz", "design"] if worst else []) + ["feasible",
                   "reason", "runtime_s", "cached", "unsafe"])
        for p, r in zip(points, results):
            w.writerow([spec.name, p.series, "+".join(spec.x_keys), _fmt(p.x), p.scheme, _fmt(r["asr_bps_hz"]),
                        _fmt(r["sum_rate_bps_hz"])]
                       + ([_fmt(r.get("worst_case_asr_bps_hz")), p.design] if worst else [])
                       + [str(r["feasible"]).lower(), r["reason"],
                          f"{r['runtime_s']:.3f}", str(r.get("cached", False)).lower(), r.get("unsafe", "")])


def _sweep_png(spec, points, results, path):
    key = {"asr": "asr_bps_hz", "sum_rate": "sum_rate_bps_hz", "worst_case_asr": "worst_case_asr_bps_hz"}[spec.metric]
    fig, ax = plt.subplots(figsize=(7, 4.8))
    series = list(dict.fromkeys(p.series for p in points))
    schemes = list(dict.fromkeys(p.scheme for p in points))
    infeasible: dict[str, list] = {}  # scheme -> x values where it has no feasible plan
    unsafe_shown = False
    for si, label in enumerate(series):
        for scheme in schemes:
            rows = [(p.x, r) for p, r in zip(points, results) if p.series == label and p.scheme == scheme]
            xs = np.array([x for x, _ in rows], dtype=float)
            ys = np.array([r[key] if r["feasible"] else np.nan for _, r in rows], dtype=float)
            name = scheme if not label else f"{scheme}, {label}"
            ax.plot(xs, ys, _STYLES[si % len(_STYLES)], marker=_MARKERS[si % len(_MARKERS)], ms=4,
                    color=_COLORS.get(scheme), label=name)
            for x, r in rows:
                if not r["feasible"]:
                    infeasible.setdefault(name, []).append(x)
            bad = [(x, r[key]) for x, r in rows if r["feasible"] and r.get("unsafe")]
            if bad:  # kept as benchmark values, ringed: the pre-flight gate would refuse these plans
                ax.plot(*zip(*bad), "o", mfc="none", mec="red", ms=9, mew=1.2,
                        label=None if unsafe_shown else "unsafe plan (the gate refuses it)")
                unsafe_shown = True
    if infeasible:
        # gaps, not zeros: an x per infeasible point along the bottom, listed in a note
        ymin, ymax = ax.get_ylim()
        if not all(math.isfinite(v) for v in (ymin, ymax)) or ymin == ymax:
            ymin, ymax = 0.0, 1.0
        span = ymax - ymin
        band = ymin - 0.06 * span * (len(infeasible) + 1)
        ax.axhspan(band, ymin, color="0.93", zorder=0)  # the "infeasible" band, outside the data range
        ticks = [t for t in ax.get_yticks() if ymin <= t <= ymax]
        ax.set_ylim(band, ymax)
        ax.set_yticks(ticks)
        ax.text(0.005, (ymin - band) / (ymax - band) / 2, "infeasible", transform=ax.transAxes, fontsize=7,
                color="0.35", va="center", rotation=90)
        notes = []
        for i, (name, xs) in enumerate(infeasible.items()):
            y = ymin - 0.06 * span * (i + 1)
            ax.plot(xs, [y] * len(xs), "x", color=_COLORS.get(name.split(",")[0]), ms=7)
            notes.append(f"{name}: " + ", ".join(f"{x:g}" for x in xs))
        fig.set_figheight(fig.get_figheight() + 0.14 * (len(notes) + 1))
        fig.text(0.01, 0.005, "x in the grey band = infeasible (no plan meets the constraints; see the CSV for why): "
                 + "; ".join(notes), fontsize=6, ha="left", va="bottom", wrap=True)
    ax.set_xlabel(spec.x_label)
    ax.set_ylabel(METRICS[spec.metric])
    ax.set_title(spec.title, fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2 if len(series) > 1 else 1, loc="best")
    fig.tight_layout(rect=(0, 0.05 if infeasible else 0, 1, 1))
    fig.savefig(path, dpi=120, format="png")
    plt.close(fig)


def _plan_csv(spec, plans, infeasible, path):
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["figure", "scheme", "n", "t_s", "phase", "target", "alice_x_m", "alice_y_m", "jack_x_m",
                    "jack_y_m", "secrecy_rate_bps_hz", "feasible", "reason"])
        for p in plans:
            r = p.metrics.secrecy_rate_bps_hz
            for n in range(p.n_slots + 1):
                jack = p.jack_m[n] if p.jack_m is not None else (None, None)
                slot = n >= 1
                w.writerow([spec.name, p.scheme, n, _fmt(float(p.scenario.slot_times_s[n])),
                            p.phases[n - 1] if slot else "start",
                            int(p.targets[n - 1]) if slot and p.targets[n - 1] >= 0 else "",
                            _fmt(float(p.alice_m[n, 0])), _fmt(float(p.alice_m[n, 1])),
                            _fmt(None if jack[0] is None else float(jack[0])),
                            _fmt(None if jack[1] is None else float(jack[1])),
                            _fmt(float(r[n - 1])) if slot else "", "true", ""])
        for scheme, reason in infeasible:
            w.writerow([spec.name, scheme, "", "", "", "", "", "", "", "", "", "false", reason])


def _plan_png(spec, plans, infeasible, path):
    if not plans:
        fig, ax = plt.subplots(figsize=(6, 3))
        ax.axis("off")
        ax.text(0.5, 0.5, "no feasible plan:\n" + "\n".join(f"{s}: {r}" for s, r in infeasible),
                ha="center", va="center", fontsize=8, wrap=True)
        fig.savefig(path, dpi=120, format="png")
        plt.close(fig)
        return
    if spec.kind == "trajectories":
        plot_trajectories(plans, path, title=spec.title)
    elif spec.kind == "slot_rates":
        plot_secrecy_rates(plans, path, title=spec.title)
    else:
        _sensing_slots_png(spec, plans, path)


def _sensing_slots_png(spec, plans, path):
    K = plans[0].scenario.n_targets
    N = plans[0].n_slots
    fig, ax = plt.subplots(figsize=(8, 1.2 + 0.45 * K * len(plans) ** 0.5 + 1.5))
    offsets = np.linspace(-0.25, 0.25, len(plans)) if len(plans) > 1 else [0.0]
    for off, p in zip(offsets, plans):
        n = np.flatnonzero(p.targets >= 0)
        ax.plot(n + 1, p.targets[n] + 1 + off, "s", color=_COLORS.get(p.scheme), ms=7, label=p.scheme)
    ax.set_xticks(np.arange(1, N + 1))
    ax.set_yticks(np.arange(1, K + 1), [f"target {k}" for k in range(1, K + 1)])
    ax.set_xlim(0.5, N + 0.5)
    ax.set_ylim(0.4, K + 0.6)
    ax.set_xlabel("slot n")
    ax.set_title(spec.title, fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=120, format="png")
    plt.close(fig)
