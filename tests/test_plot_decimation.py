"""planner.plots for long missions: bounded numbers of drawn points, bars and markers; short missions as before."""

import matplotlib.figure
import numpy as np
import pytest

from planner import plots
from planner.plots import LONG_SLOTS, MAX_MARKERS, MAX_POINTS, minmax_decimate


@pytest.fixture(scope="module")
def long_plans(case2):
    """case2 stretched to half an hour: N = 3,600 slots (the scenario's cap), FHF (hovers for most of it) and single-UAV."""
    from planner.schemes import get_scheme

    sc = case2.with_overrides({"timing.t_s": 1800})
    assert sc.n_slots == 3600
    return [get_scheme(s).plan(sc) for s in ("fhf", "single_uav")]


@pytest.fixture(scope="module")
def short_plans(case1):
    from planner.schemes import get_scheme

    return [get_scheme(s).plan(case1) for s in ("fhf", "single_uav")]


@pytest.fixture
def figures(monkeypatch):
    """The figures the plot functions would save (saving skipped: only the artists are counted)."""
    seen = []
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", lambda self, *a, **kw: seen.append(self))
    return seen


def _counts(fig) -> dict:
    lines = [ln for ax in fig.axes for ln in ax.lines]
    return {"longest_line": max(len(ln.get_xdata()) for ln in lines),
            "points": sum(len(ln.get_xdata()) for ln in lines),
            "patches": sum(len(ax.patches) for ax in fig.axes),
            "collection_points": sum(len(c.get_offsets()) for ax in fig.axes for c in ax.collections),
            "xticks": max(len(ax.get_xticks()) for ax in fig.axes)}


def test_long_mission_draws_a_bounded_number_of_points(long_plans, figures, tmp_path):
    plots.plot_trajectories(long_plans, tmp_path / "t.png")
    plots.plot_secrecy_rates(long_plans, tmp_path / "s.png")
    traj, rates = (_counts(f) for f in figures)
    n_lines = sum(len(ax.lines) for f in figures for ax in f.axes)
    for c in (traj, rates):
        assert c["longest_line"] <= MAX_POINTS + 1
        assert c["patches"] == 0 and c["collection_points"] == 0  # no per-slot bars
        assert c["xticks"] < 30  # not one tick per slot
    # a few thousand points per curve at most, whatever N is (3,600 slots; 16 N samples before)
    assert traj["points"] + rates["points"] <= n_lines * (MAX_POINTS + 1)
    assert rates["points"] <= 2 * (MAX_POINTS + MAX_MARKERS) + 10


def test_long_mission_plots_are_written(long_plans, tmp_path):
    for draw, name in ((plots.plot_trajectories, "t.png"), (plots.plot_secrecy_rates, "s.png")):
        out = draw(long_plans, tmp_path / name)
        assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_short_missions_keep_per_slot_bars_and_ticks(short_plans, figures, tmp_path):
    plots.plot_secrecy_rates(short_plans, tmp_path / "s.png")
    plots.plot_trajectories(short_plans, tmp_path / "t.png")
    rates, traj = (_counts(f) for f in figures)
    n = short_plans[0].scenario.n_slots
    assert n <= LONG_SLOTS
    assert rates["patches"] == n * len(short_plans) and rates["xticks"] == n  # one bar per slot and plan
    # every slot point marked and the reference sampled 8 (track) and 16 (dynamics) times per slot
    lengths = sorted({len(ln.get_xdata()) for ax in figures[1].axes for ln in ax.lines})
    assert {n + 1, 8 * n + 1, 16 * n + 1} <= set(lengths)


def test_minmax_decimation_keeps_extremes_in_order():
    rng = np.random.default_rng(3)
    x = np.arange(100_003)
    y = rng.normal(size=x.size)
    y[777], y[54_321] = 50.0, -50.0
    xd, yd = minmax_decimate(x, y, 1000)
    assert len(xd) <= 1000 and np.all(np.diff(xd) >= 0)
    assert yd.max() == 50.0 and yd.min() == -50.0 and 777 in xd and 54_321 in xd
    np.testing.assert_array_equal(y[xd], yd)  # only original samples
    # each bin's extremes survive: the envelope's max over any stretch equals the data's
    per = -(-x.size // 500)  # samples per bin: 1000 points are 500 (min, max) pairs
    bins = -(-x.size // per)
    for b in (0, 123, bins - 1):
        seg = slice(b * per, min((b + 1) * per, x.size))
        inside = (xd >= seg.start) & (xd < seg.stop)
        assert yd[inside].max() == y[seg].max() and yd[inside].min() == y[seg].min()
    short_x, short_y = minmax_decimate(x[:50], y[:50], 1000)
    assert short_x is not None and np.array_equal(short_y, y[:50])
