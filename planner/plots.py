"""PNG plots of plans: trajectories with nodes and sensing slots, per-slot secrecy rates.

matplotlib with the non-interactive Agg backend (no screen needed).

Long missions (more than :data:`LONG_SLOTS` slots) are drawn decimated, so a plot takes
about a second whatever N is (N = 7,200 per-slot bars and ticks took a minute): per-slot
bars become a line (up to :data:`MAX_POINTS` slots) or a min/max envelope of the slots
(:func:`minmax_decimate`: each bin's lowest and highest value, in order, so peaks and dips
stay visible), reference curves are sampled at most :data:`MAX_POINTS` instants (speed and
acceleration: sampled finely, then enveloped), and slot, sensing and hover markers are
thinned to :data:`MAX_MARKERS` evenly spread ones.  Up to :data:`LONG_SLOTS` slots (every
shipped mission) the drawing is exactly what it always was.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["plot_trajectories", "plot_secrecy_rates", "minmax_decimate", "LONG_SLOTS", "MAX_POINTS", "MAX_MARKERS"]

_COLORS = plt.rcParams["axes.prop_cycle"].by_key()["color"]

LONG_SLOTS = 400  # above this many slots: decimated drawing
MAX_POINTS = 4000  # points of one drawn line in a long mission
MAX_MARKERS = 500  # markers of one marker series in a long mission
_MAX_SAMPLES = 64 * MAX_POINTS  # fine sampling of a reference before it is enveloped


def minmax_decimate(x, y, max_points: int = MAX_POINTS):
    """(x, y) reduced to at most ``max_points`` points: the samples cut into max_points / 2
    consecutive bins, and of each bin its lowest and highest sample, in their original order
    (so a line through them keeps every peak and dip a full-resolution line would show).
    Shorter inputs come back unchanged."""
    x, y = np.asarray(x), np.asarray(y, dtype=float)
    n = len(y)
    if n <= max_points:
        return x, y
    per = -(-n // (max_points // 2))  # samples per bin
    bins = -(-n // per)
    yp = np.concatenate([y, np.repeat(y[-1], bins * per - n)]).reshape(bins, per)
    i_lo, i_hi = np.argmin(yp, axis=1), np.argmax(yp, axis=1)
    first, second = np.minimum(i_lo, i_hi), np.maximum(i_lo, i_hi)
    base = np.arange(bins) * per
    idx = np.minimum(np.stack([base + first, base + second], axis=1).ravel(), n - 1)
    return x[idx], y[idx]


def _thin(idx, cap: int = MAX_MARKERS) -> np.ndarray:
    """At most ``cap`` of the indices ``idx``, evenly spread (all of them if there are fewer)."""
    idx = np.asarray(idx)
    if len(idx) <= cap:
        return idx
    return idx[np.unique(np.linspace(0, len(idx) - 1, cap).round().astype(int))]


def _is_long(sc) -> bool:
    return sc.n_slots > LONG_SLOTS


def plot_trajectories(plans, path: str | Path, title: str | None = None, dynamics: bool = True) -> Path:
    """Alice (solid) and Jack (dashed) tracks of each plan, Bob, Eve, targets; sensing slots circled.

    With ``dynamics``: two panels on the right with speed and acceleration over time, taken
    from each plan's continuous reference (:meth:`Plan.reference`) and the limits drawn in.
    """
    sc = plans[0].scenario
    if dynamics:
        fig = plt.figure(figsize=(12, 6))
        grid = fig.add_gridspec(2, 2, width_ratios=(1.25, 1))
        ax = fig.add_subplot(grid[:, 0])
        _plot_dynamics(plans, fig.add_subplot(grid[0, 1]), fig.add_subplot(grid[1, 1]))
    else:
        fig, ax = plt.subplots(figsize=(7, 6))
    (_plot_tracks_long if _is_long(sc) else _plot_tracks)(plans, ax)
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
    # fixed margins: tight_layout would render the whole figure once more just to measure it
    if dynamics:
        fig.subplots_adjust(left=0.06, right=0.985, bottom=0.08, top=0.95, wspace=0.18, hspace=0.12)
    else:
        fig.subplots_adjust(left=0.11, right=0.98, bottom=0.08, top=0.95)
    out = Path(path)
    fig.savefig(out, dpi=100, format="png")
    plt.close(fig)
    return out


def _plot_tracks(plans, ax) -> None:
    """The tracks of :func:`plot_trajectories`: each reference sampled 8 times per slot, every
    slot point marked, sensing slots circled."""
    sc = plans[0].scenario
    for i, p in enumerate(plans):
        c = _COLORS[i % len(_COLORS)]
        ref = p.reference("alice")
        dense = ref.sample(np.linspace(0.0, ref.duration_s, 8 * sc.n_slots + 1))[0]
        ax.plot(*dense[:, :2].T, "-", color=c, lw=1.2, label=f"{p.scheme}: Alice")
        ax.plot(*p.alice_m.T, ".", color=c, ms=4)
        if p.jack_m is not None:
            ref = p.reference("jack")
            dense = ref.sample(np.linspace(0.0, ref.duration_s, 8 * sc.n_slots + 1))[0]
            ax.plot(*dense[:, :2].T, "--", color=c, lw=1.0, label=f"{p.scheme}: Jack")
            ax.plot(*p.jack_m.T, "x", color=c, ms=3)
        sens = np.flatnonzero(p.targets >= 0) + 1
        if sens.size:
            ax.plot(*p.alice_m[sens].T, "o", mfc="none", mec=c, ms=9)


def _plot_tracks_long(plans, ax) -> None:
    """The track part of :func:`plot_trajectories` for a long mission: each reference sampled at
    :data:`MAX_POINTS` + 1 instants, slot and sensing markers thinned to :data:`MAX_MARKERS`."""
    sc = plans[0].scenario
    slots = _thin(np.arange(sc.n_slots + 1))
    for i, p in enumerate(plans):
        c = _COLORS[i % len(_COLORS)]
        for u, ls, lw, mk, ms in (("alice", "-", 1.2, ".", 4), ("jack", "--", 1.0, "x", 3)):
            if u == "jack" and p.jack_m is None:
                continue
            ref = p.reference(u)
            dense = ref.sample(np.linspace(0.0, ref.duration_s, min(8 * sc.n_slots, MAX_POINTS) + 1))[0]
            ax.plot(*dense[:, :2].T, ls, color=c, lw=lw, label=f"{p.scheme}: {u.capitalize()}")
            track = p.alice_m if u == "alice" else p.jack_m
            ax.plot(*track[slots].T, mk, color=c, ms=ms)
        sens = _thin(np.flatnonzero(p.targets >= 0) + 1)
        if sens.size:
            ax.plot(*p.alice_m[sens].T, "o", mfc="none", mec=c, ms=9)


def _plot_dynamics(plans, ax_v, ax_a) -> None:
    """Speed and acceleration magnitude of every UAV's reference over time (limits dashed)."""
    sc = plans[0].scenario
    if _is_long(sc):
        _plot_dynamics_long(plans, ax_v, ax_a)
        return
    t = np.linspace(0.0, sc.t_s, 16 * sc.n_slots + 1)
    for i, p in enumerate(plans):
        c = _COLORS[i % len(_COLORS)]
        for u, ls in zip(p.uavs, ("-", "--")):
            _, v, a = p.reference(u).sample(t)
            ax_v.plot(t, np.linalg.norm(v, axis=1), ls, color=c, lw=1.0, label=f"{p.scheme}: {u}")
            if p.reference(u).kind == "linear":  # velocity jumps: show the acceleration they imply
                legs = np.linalg.norm(np.diff(np.vstack([np.zeros((1, 2)), np.diff(p.reference(u).pos_m, axis=0),
                                                         np.zeros((1, 2))]) / sc.dt_s, axis=0), axis=1) / sc.dt_s
                ax_a.step(sc.slot_times_s, legs, ls, where="mid", color=c, lw=1.0)
            else:
                ax_a.plot(t, np.linalg.norm(a, axis=1), ls, color=c, lw=1.0)
    ax_v.axhline(sc.v_max_mps, color="k", ls=":", lw=0.8)
    if sc.a_max_mps2 is not None:
        ax_a.axhline(sc.a_max_mps2, color="k", ls=":", lw=0.8)
    ax_v.set_ylabel("speed [m/s]")
    ax_a.set_ylabel("|acceleration| [m/s^2]" + ("" if sc.has_dynamics_limits else " (jump/dt)"))
    ax_a.set_xlabel("time since t0 [s]")
    for a in (ax_v, ax_a):
        a.grid(True, alpha=0.3)
        a.set_ylim(bottom=0.0)
    ax_v.legend(fontsize=6, loc="best")


def _plot_dynamics_long(plans, ax_v, ax_a) -> None:
    """:func:`_plot_dynamics` for a long mission: the same curves, each a min/max envelope of a
    fine sampling (at most :data:`MAX_POINTS` points drawn per curve)."""
    sc = plans[0].scenario
    t = np.linspace(0.0, sc.t_s, min(16 * sc.n_slots, _MAX_SAMPLES) + 1)
    for i, p in enumerate(plans):
        c = _COLORS[i % len(_COLORS)]
        for u, ls in zip(p.uavs, ("-", "--")):
            ref = p.reference(u)
            _, v, a = ref.sample(t)
            ax_v.plot(*minmax_decimate(t, np.linalg.norm(v, axis=1)), ls, color=c, lw=1.0, label=f"{p.scheme}: {u}")
            if ref.kind == "linear":  # velocity jumps: show the acceleration they imply, one value per slot point
                legs = np.linalg.norm(np.diff(np.vstack([np.zeros((1, 2)), np.diff(ref.pos_m, axis=0),
                                                         np.zeros((1, 2))]) / sc.dt_s, axis=0), axis=1) / sc.dt_s
                ax_a.plot(*minmax_decimate(sc.slot_times_s, legs), ls, color=c, lw=1.0)
            else:
                ax_a.plot(*minmax_decimate(t, np.linalg.norm(a, axis=1)), ls, color=c, lw=1.0)
    ax_v.axhline(sc.v_max_mps, color="k", ls=":", lw=0.8)
    if sc.a_max_mps2 is not None:
        ax_a.axhline(sc.a_max_mps2, color="k", ls=":", lw=0.8)
    ax_v.set_ylabel("speed [m/s]")
    ax_a.set_ylabel("|acceleration| [m/s^2]" + ("" if sc.has_dynamics_limits else " (jump/dt)"))
    ax_a.set_xlabel("time since t0 [s] (min/max envelope)")
    for a in (ax_v, ax_a):
        a.grid(True, alpha=0.3)
        a.set_ylim(bottom=0.0)
    ax_v.legend(fontsize=6, loc="best")


def plot_secrecy_rates(plans, path: str | Path, title: str | None = None) -> Path:
    """Per-slot secrecy rate (16)-(17) of each plan; sensing slots marked with filled markers."""
    sc = plans[0].scenario
    if _is_long(sc):
        return _plot_secrecy_rates_long(plans, path, title)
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
    fig.subplots_adjust(left=0.08, right=0.985, bottom=0.12, top=0.93)
    out = Path(path)
    fig.savefig(out, dpi=100, format="png")
    plt.close(fig)
    return out


def _plot_secrecy_rates_long(plans, path, title) -> Path:
    """:func:`plot_secrecy_rates` for a long mission: per plan a step line through the slots'
    rates (a min/max envelope above :data:`MAX_POINTS` slots) instead of N bars, sensing slots
    thinned to :data:`MAX_MARKERS` markers, and the axis' own ticks instead of one per slot."""
    sc = plans[0].scenario
    n = np.arange(1, sc.n_slots + 1)
    enveloped = sc.n_slots > MAX_POINTS
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for i, p in enumerate(plans):
        c = _COLORS[i % len(_COLORS)]
        r = p.metrics.secrecy_rate_bps_hz
        label = f"{p.scheme} (ASR {p.asr_bps_hz:.3f})"
        if enveloped:
            ax.plot(*minmax_decimate(n, r), "-", color=c, lw=0.8, alpha=0.85, label=label)
        else:
            ax.step(n, r, where="mid", color=c, lw=0.8, alpha=0.85, label=label)
        sens = _thin(np.flatnonzero(p.targets >= 0))
        ax.plot(n[sens], r[sens], "v", color="k", ms=4)
    ax.plot([], [], "v", color="k", ms=4, label="sensing slot")
    ax.set_xlabel("slot n" + (" (min/max envelope of the slots)" if enveloped else ""))
    ax.set_ylabel("secrecy rate [bps/Hz]")
    ax.set_xlim(0.5, sc.n_slots + 0.5)
    ax.grid(True, axis="y", alpha=0.3)
    ax.set_title(title or f"{sc.name}: secrecy rate per slot")
    ax.legend(fontsize=8)
    fig.subplots_adjust(left=0.08, right=0.985, bottom=0.12, top=0.93)
    out = Path(path)
    fig.savefig(out, dpi=100, format="png")
    plt.close(fig)
    return out
