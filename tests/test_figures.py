"""`a2g-isac figures`: figure files, CSV/PNG outputs, infeasible points, cache, Dask = process pool."""

import csv

import pytest

from planner.errors import A2GError
from planner.figures.cli import FIGURES_DIR, run_figures
from planner.figures.run import PointCache, run_points
from planner.figures.spec import figure_files, load_figure
from planner.schemes import SCHEMES
from sim.cli import main

BENCH = ["fhf", "single_uav"]  # fast schemes; the optimised ones are exercised by the benchmark script

PAPER_FIGURES = {"trajectories_case1", "trajectories_case2", "sensing_slots_case1", "slot_rates_case1",
                 "asr_vs_targets", "asr_vs_sensing_slots", "sum_rate_vs_duration", "asr_vs_phi", "asr_vs_gamma",
                 "asr_vs_pa", "asr_vs_pj", "asr_vs_antennas"}


# figures of our own (docs/results.md, "Beyond the paper")
BEYOND_PAPER = {"asr_vs_accel", "asr_vs_eve_radius", "asr_vs_eves", "trajectories_case1_ula3d",
                "trajectories_case2_ula3d"}


def test_twelve_figure_files_load_and_expand():
    files = figure_files(FIGURES_DIR)
    assert set(files) == PAPER_FIGURES | BEYOND_PAPER
    for name, path in files.items():
        spec = load_figure(path, known_schemes=None)
        for quick in (False, True):
            pts = spec.points(quick=quick)
            assert pts and all(p.scheme in spec.schemes for p in pts)


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_quick_subset_outputs_infeasible_gaps_and_cache(tmp_path, capsys):
    out = tmp_path / "figs"
    names = ["asr_vs_targets", "slot_rates_case1"]
    written, stats = run_figures(names, out, jobs=2, quick=True, schemes=BENCH, quiet=True, log=None)
    assert sorted(p.name for p in written) == sorted(f"{n}.{e}" for n in names for e in ("csv", "png"))
    assert stats.computed > 0 and stats.cache_hits == 0
    rows = _rows(out / "asr_vs_targets.csv")
    assert len(rows) == 2 * 2 * 2  # 2 series x 2 quick K values x 2 schemes
    infeasible = [r for r in rows if r["feasible"] == "false"]
    # Gamma = 0 dBm is above the largest gain (18) reachable positions allow: every such point infeasible
    assert {r["series"] for r in infeasible} == {"Gamma = 0 dBm"}
    assert all("largest" in r["reason"] and r["asr_bps_hz"] == "" for r in infeasible)
    feasible = [r for r in rows if r["feasible"] == "true"]
    assert all(float(r["asr_bps_hz"]) > 0 for r in feasible)
    assert (out / "asr_vs_targets.png").read_bytes()[:4] == b"\x89PNG"
    # a rerun recomputes nothing, and says so
    assert main(["figures", *names, "--out", str(out), "--quick", "--scheme", "fhf", "--scheme", "single_uav",
                 "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert f"{stats.points} points: {stats.points} cache hits, 0 computed" in printed


def test_dask_local_cluster_matches_process_pool(tmp_path):
    """Two optimised (fhf_bf) points on one Dask worker with two threads: exactly the numbers of the
    process pool (a plan is a function of its mission only, whatever the process solved before)."""
    distributed = pytest.importorskip("distributed")
    spec = load_figure(FIGURES_DIR / "asr_vs_pa.yaml")
    pts = [p for p in spec.points(quick=True, schemes=("fhf_bf",)) if p.series == "M = 2"][:2]
    assert len(pts) == 2
    pool, _ = run_points(pts, PointCache(tmp_path / "pool"), jobs=2, quiet=True)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=True, dashboard_address=None) as cl:
        dask, st = run_points(pts, PointCache(tmp_path / "dask"), scheduler=cl.scheduler_address, quiet=True)
    assert st.computed == 2
    for a, b in zip(pool, dask):
        assert a["feasible"] and b["feasible"]
        assert b["asr_bps_hz"] == a["asr_bps_hz"]
        assert b["sum_rate_bps_hz"] == a["sum_rate_bps_hz"]


def test_proposed_points_that_differ_only_in_sensing_run_as_one_group_costliest_first():
    """A Gamma sweep: each series' `proposed` points share one SC design, so they are one group (one
    worker runs Algorithm 1 once for them); other schemes' points are groups of one; the groups start
    costliest first."""
    from planner.figures.run import _COST_PER_SLOT, _groups

    spec = load_figure(FIGURES_DIR / "asr_vs_gamma.yaml")
    pts = [p for p in spec.points(schemes=("proposed", "fhf")) if p.invalid is None]  # expanded, not planned
    args = {str(i): (p.scenario, p.scheme, p.keep_plan, p.invalid, p.design) for i, p in enumerate(pts)}
    groups = _groups(args)
    assert sorted(k for g in groups for k in g) == sorted(args)
    by_key = {str(i): p for i, p in enumerate(pts)}
    proposed = [g for g in groups if by_key[g[0]].scheme == "proposed"]
    assert len(proposed) == len(spec.series) and _COST_PER_SLOT["proposed"] > 1
    for g in proposed:
        series = {by_key[k].series for k in g}
        assert len(series) == 1 and len(g) == sum(p.scheme == "proposed" and p.series in series for p in pts) > 3
        assert len({by_key[k].x for k in g}) == len(g)  # every Gamma of the series
    assert groups[:len(proposed)] == proposed  # the costly groups first
    assert all(len(g) == 1 and by_key[g[0]].scheme == "fhf" for g in groups[len(proposed):])


@pytest.mark.parametrize("text,msg", [
    ("name: f\nbase: ../case1.yaml\nschemes: [fhf]\ncolour: red\n", "colour"),
    ("name: f\nbase: ../case1.yaml\nschemes: [fhf]\nkind: pie\n", "kind"),
    ("name: f\nbase: ../nope.yaml\nschemes: [fhf]\nkind: trajectories\n", "base"),
    ("name: f\nbase: ../case1.yaml\nschemes: [warp]\nkind: trajectories\n", "schemes"),
    ("name: f\nbase: ../case1.yaml\nschemes: [fhf]\nx: {key: radio.antennas, values: []}\n", "x.values"),
])
def test_bad_figure_files(tmp_path, text, msg):
    d = tmp_path / "figures"
    d.mkdir()
    (tmp_path / "case1.yaml").write_text((FIGURES_DIR.parent / "case1.yaml").read_text())
    (d / "f.yaml").write_text(text)
    with pytest.raises(A2GError, match=msg):
        load_figure(d / "f.yaml", known_schemes=SCHEMES)


def test_cli_user_errors(tmp_path, capsys):
    assert main(["figures", "no_such_figure", "--out", str(tmp_path)]) == 2
    assert "NAME: got 'no_such_figure'" in capsys.readouterr().err
    assert main(["figures", "asr_vs_pa", "--out", str(tmp_path), "--jobs", "0"]) == 2
    assert main(["figures", "asr_vs_pa", "--out", str(tmp_path), "--scheme", "warp"]) == 2


def test_accel_sweep_has_an_ideal_reference_line_and_infeasible_low_limits():
    spec = load_figure(FIGURES_DIR / "asr_vs_accel.yaml")
    pts = [p for p in spec.points() if p.scheme == "fhf"]
    ideal = [p for p in pts if p.series == "ideal kinematics"]
    assert ideal and all("a_max_mps2" not in p.scenario["uav"] for p in ideal)  # series wins over x: null = absent
    low = [p for p in pts if p.series != "ideal kinematics" and p.x <= 3]
    assert low and all(p.invalid and p.invalid.startswith("case1-flyable.yaml: timing.t_s") for p in low)
    assert all("/" not in p.invalid.split(":")[0] for p in low)  # the file by name, no machine path



def test_the_figure_files_are_package_data_and_every_package_is_listed():
    """`a2g-isac figures` finds its files in an installed package: missions/ ships as a2g_isac_missions."""
    import tomllib
    from pathlib import Path

    from planner.figures.cli import FIGURES_DIR

    root = Path(__file__).resolve().parents[1]
    cfg = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    found = {".".join(p.parent.relative_to(root).parts) for top in ("planner", "mavlink_bridge", "sim")
             for p in (root / top).rglob("__init__.py")}
    assert found <= listed, f"packages missing from pyproject.toml: {sorted(found - listed)}"
    assert cfg["package-dir"]["a2g_isac_missions"] == "missions"
    assert {p.name for p in FIGURES_DIR.glob("*.yaml")} == {p.name for p in (root / "missions" / "figures").glob("*.yaml")}


def test_eve_figures_expand_robust_and_nominal_series_and_the_eve_count():
    """asr_vs_eves: x = the first n Eves; each series says whether its plans see the disks (robust) or
    only the paper's point (nominal); the worst case is the metric and has its own CSV column."""
    spec = load_figure(FIGURES_DIR / "asr_vs_eves.yaml")
    pts = spec.points(quick=True, schemes=("fhf",))
    assert spec.metric == "worst_case_asr" and {p.design for p in pts} == {"robust", "nominal"}
    n_eves = {p.x: len(p.scenario["ground"].get("eves_m") or []) + 1 for p in pts}
    assert n_eves == {1: 1, 3: 3}
    radius = load_figure(FIGURES_DIR / "asr_vs_eve_radius.yaml").points(schemes=("fhf",))
    assert {p.x for p in radius if p.invalid} == {20, 25, 30}  # the disk would reach Bob, 20 m from Eve
    assert all("does not reach Bob" in p.invalid for p in radius if p.invalid)


def test_an_eve_count_sweep_keeps_the_radii_of_the_first_n_eves(tmp_path):
    f = tmp_path / "eves.yaml"
    f.write_text(f"name: eves\nbase: {FIGURES_DIR.parent / 'case1.yaml'}\nschemes: [fhf]\n"
                 "overrides: {ground.eve_uncertainty_m: [5, 3, 1], ground.eves_m: [[85, 15], [5, 70]]}\n"
                 "x: {key: ground.n_eves, values: [1, 2, 3]}\nmetric: worst_case_asr\n")
    pts = load_figure(f).points()
    assert all(p.invalid is None for p in pts), [p.invalid for p in pts]
    assert [p.scenario["ground"]["eve_uncertainty_m"] for p in pts] == [[5], [5, 3], [5, 3, 1]]
