"""Figure (sweep) files: what one figure of Section V runs, and the points it expands to.

A figure file (``missions/figures/*.yaml``) names its base mission, the kind of figure,
the swept parameter and values, fixed and per-series overrides, the metric and the
schemes; ``quick`` gives a coarse grid and short missions for smoke runs.  Keys:

``name``, ``title``, ``paper`` (which figure of the paper), ``kind`` (``sweep``,
``trajectories``, ``sensing_slots``, ``slot_rates``), ``base`` (mission path relative
to the figure file), ``overrides`` (``{"section.key": value}``), ``x`` (``key`` - one
override path or a list of paths set to the same value, or ``ground.n_targets`` for
"the first K targets of the base" - ``label`` and ``values``), ``series`` (list of
``{label, overrides}``; a series' overrides win over the swept key, so a series that
sets it, e.g. to null, is a flat reference line), ``metric`` (``asr`` or ``sum_rate``), ``schemes``, ``quick``
(``values``, ``overrides``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import yaml

from ..errors import A2GError, ScenarioError
from ..safe_load import InputError, load_yaml
from ..scenario import load_scenario

__all__ = ["FigureSpecError", "FigureSpec", "Point", "load_figure", "figure_files", "KINDS", "METRICS", "DESIGNS"]

KINDS = ("sweep", "trajectories", "sensing_slots", "slot_rates")
METRICS = {"asr": "ASR [bps/Hz]", "sum_rate": "sum secrecy rate over the slots [bps/Hz]",
           "worst_case_asr": "worst-case ASR over every Eve's disk [bps/Hz]"}
N_TARGETS_KEY = "ground.n_targets"
N_EVES_KEY = "ground.n_eves"  # x: the first n Eves, ground.eve_m and then the overrides' ground.eves_m
DESIGNS = ("robust", "nominal")  # a series' plans: for its scenario, or for the paper's single known Eve
_KEYS = {"name", "title", "paper", "kind", "base", "overrides", "x", "series", "metric", "schemes", "quick"}


class FigureSpecError(A2GError, ValueError):
    def __init__(self, source, path, value, allowed):
        super().__init__(f"{source}: {path}: got {value!r}; allowed: {allowed}")


@dataclass(frozen=True)
class Point:
    """One computation: a scheme on one fully resolved scenario."""

    figure: str
    series: str
    x: float | None
    scheme: str
    scenario: dict  # the normalised mission dict (what the point's hash covers), or the overrides if invalid
    keep_plan: bool  # plan-kind figures need the whole plan back
    invalid: str | None = None  # why the model rejects this point's scenario (reported as infeasible)
    design: str = "robust"  # "nominal": planned without the Eve keys, judged on the point's scenario


@dataclass(frozen=True)
class FigureSpec:
    name: str
    title: str
    paper: str
    kind: str
    base: Path
    overrides: dict
    x_keys: tuple[str, ...]
    x_label: str
    x_values: tuple
    series: tuple[tuple[str, dict], ...]
    metric: str
    schemes: tuple[str, ...]
    quick_values: tuple | None
    quick_overrides: dict
    source: str
    designs: tuple = ()  # per series: "robust" (default) or "nominal"

    def points(self, quick: bool = False, schemes: tuple[str, ...] | None = None) -> list[Point]:
        """Expand into points (scenarios are validated now; an invalid one is a user error)."""
        base = load_scenario(self.base)
        fixed = dict(self.overrides)
        if quick:
            fixed.update(self.quick_overrides)
        use = [s for s in self.schemes if schemes is None or s in schemes]
        out = []
        if self.kind != "sweep":
            sc = base.with_overrides(fixed)
            return [Point(self.name, "", None, s, sc.to_dict(), True) for s in use]
        values = self.quick_values if quick and self.quick_values is not None else self.x_values
        for si, (label, ov) in enumerate(self.series):
            design = self.designs[si] if si < len(self.designs) else "robust"
            for x in values:
                over = dict(fixed)
                if self.x_keys == (N_TARGETS_KEY,):
                    over["ground.targets_m"] = base.to_dict()["ground"]["targets_m"][: int(x)]
                elif self.x_keys == (N_EVES_KEY,):
                    extra = list(fixed.get("ground.eves_m") or [])[: max(int(x) - 1, 0)]
                    over["ground.eves_m"] = extra or None
                    radii = fixed.get("ground.eve_uncertainty_m")
                    if isinstance(radii, list):  # one radius per Eve: those of the first n Eves
                        over["ground.eve_uncertainty_m"] = radii[: 1 + len(extra)]
                else:
                    over.update({k: x for k in self.x_keys})
                over.update(ov)  # a series that sets the swept key itself is a reference line (e.g. "ideal")
                try:
                    sc = base.with_overrides(over)
                except A2GError as e:  # a sweep point the model rejects is infeasible, not a crash
                    out += [Point(self.name, label, x, s, over, False, _reason(e, self.base), design) for s in use]
                    continue
                out += [Point(self.name, label, x, s, sc.to_dict(), False, None, design) for s in use]
        return out


def _reason(e: A2GError, base: Path) -> str:
    """Why a point is infeasible, naming the base mission by file name (no machine paths in committed CSVs)."""
    if isinstance(e, ScenarioError):
        return f"{base.name}: {e.path}: got {e.value!r}; allowed: {e.allowed}"
    return str(e).replace(str(base), base.name)


def _need(src, d, key, kind, allowed):
    if key not in d:
        raise FigureSpecError(src, key, "<missing>", allowed)
    v = d[key]
    if not isinstance(v, kind):
        raise FigureSpecError(src, key, v, allowed)
    return v


def _overrides(src, path, v):
    if v is None:
        return {}
    if not isinstance(v, dict) or not all(isinstance(k, str) and "." in k for k in v):
        raise FigureSpecError(src, path, v, 'a mapping of "section.key" to values')
    return dict(v)


def load_figure(path: str | Path, known_schemes=None) -> FigureSpec:
    """Read and check one figure file (errors name the file, the key and what is allowed)."""
    p = Path(path)
    src = str(p)
    try:
        d = load_yaml(p, what="figure file")  # YAML 1.2 core schema with caps (planner.safe_load)
    except OSError:
        raise FigureSpecError(src, "<file>", src, "an existing figure YAML file") from None
    except InputError as e:
        raise FigureSpecError(src, e.path, e.value, e.allowed) from None
    except yaml.YAMLError:
        raise FigureSpecError(src, "<yaml>", "syntax error", "valid YAML") from None
    if not isinstance(d, dict):
        raise FigureSpecError(src, "<top level>", type(d).__name__, "a mapping")
    for k in d:
        if k not in _KEYS:
            raise FigureSpecError(src, k, d[k], "one of " + ", ".join(sorted(_KEYS)))
    name = _need(src, d, "name", str, "a figure name")
    kind = d.get("kind", "sweep")
    if kind not in KINDS:
        raise FigureSpecError(src, "kind", kind, "one of " + ", ".join(KINDS))
    base = p.parent / _need(src, d, "base", str, "a mission file path relative to the figure file")
    if not base.exists():
        raise FigureSpecError(src, "base", d["base"], "an existing mission file")
    schemes = _need(src, d, "schemes", list, "a non-empty list of scheme names")
    if not schemes or (known_schemes is not None and any(s not in known_schemes for s in schemes)):
        raise FigureSpecError(src, "schemes", schemes, "a non-empty list of " + ", ".join(known_schemes or []))
    quick = d.get("quick") or {}
    if not isinstance(quick, dict) or set(quick) - {"values", "overrides"}:
        raise FigureSpecError(src, "quick", quick, "a mapping with values and/or overrides")
    x_keys, x_label, x_values, series, metric, designs = (), "", (), (("", {}),), "asr", ()
    if kind == "sweep":
        x = _need(src, d, "x", dict, "a mapping with key, label, values")
        keys = x.get("key")
        keys = [keys] if isinstance(keys, str) else keys
        if not isinstance(keys, list) or not keys or not all(isinstance(k, str) and "." in k for k in keys):
            raise FigureSpecError(src, "x.key", x.get("key"), '"section.key", a list of them, or ground.n_targets')
        vals = x.get("values")
        if not isinstance(vals, list) or not vals or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            raise FigureSpecError(src, "x.values", vals, "a non-empty list of numbers")
        x_keys, x_label, x_values = tuple(keys), str(x.get("label", keys[0])), tuple(vals)
        ser = d.get("series") or [{"label": "", "overrides": {}}]
        if not isinstance(ser, list) or not all(isinstance(s, dict) for s in ser):
            raise FigureSpecError(src, "series", ser, "a list of {label, overrides}")
        series = tuple((str(s.get("label", "")), _overrides(src, f"series[{i}].overrides", s.get("overrides")))
                       for i, s in enumerate(ser))
        for i, s in enumerate(ser):
            if set(s) - {"label", "overrides", "design"} or s.get("design", "robust") not in DESIGNS:
                raise FigureSpecError(src, f"series[{i}]", s, "{label, overrides, design}; design one of "
                                      + ", ".join(DESIGNS))
        designs = tuple(str(s.get("design", "robust")) for s in ser)
        metric = d.get("metric", "asr")
        if metric not in METRICS:
            raise FigureSpecError(src, "metric", metric, "one of " + ", ".join(METRICS))
        qv = quick.get("values")
        if qv is not None and (not isinstance(qv, list) or not qv):
            raise FigureSpecError(src, "quick.values", qv, "a non-empty list of numbers")
    return FigureSpec(name, str(d.get("title", name)), str(d.get("paper", "")), kind, base,
                      _overrides(src, "overrides", d.get("overrides")), x_keys, x_label, x_values, series, metric,
                      tuple(schemes), tuple(quick["values"]) if quick.get("values") else None,
                      _overrides(src, "quick.overrides", quick.get("overrides")), src, designs)


def figure_files(directory: str | Path) -> dict[str, Path]:
    """name -> path of every figure file in ``directory`` (sorted by file name)."""
    return {p.stem: p for p in sorted(Path(directory).glob("*.yaml"))}
