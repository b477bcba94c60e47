"""Mission files -> a validated, immutable :class:`Scenario` in SI units.

The keys, units, defaults and ranges live in :mod:`planner.scenario_schema`; this
module reads YAML, checks every field against that table, runs the checks that span
fields (integer slot count, N_s <= N, reachable end points, a sensing threshold the
geometry can meet) and converts to SI.  Bad input raises :class:`ScenarioError`
naming the key path, the value and what is allowed.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from .errors import ScenarioError, one_line
from .safe_load import MAX_YAML_BYTES, InputError, parse_yaml, read_text, yaml_error_where
from .scenario_schema import FIELDS, MAX_EVE_RADIUS_M, MAX_EVES, MAX_LINE_CHARS, MAX_SLOTS, SECTIONS, Field
from .units import w_to_dbm

__all__ = ["Scenario", "load_scenario", "scenario_from_dict"]

_XY_LIMIT_M = 1.0e5


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated mission in SI units (watts, metres, seconds, linear ratios).

    Positions are horizontal local-ENU numpy arrays of shape (2,); ``targets_m`` is
    (K, 2).  ``raw`` is the normalised mission dict (defaults filled in, the user's
    spellings kept): :meth:`to_dict` returns a copy and reloading it gives the same
    scenario.
    """

    name: str
    description: str
    h_a_m: float
    h_j_m: float
    alice_start_m: np.ndarray
    alice_end_m: np.ndarray
    jack_start_m: np.ndarray
    jack_end_m: np.ndarray
    v_max_mps: float
    d_min_m: float
    a_max_mps2: float | None
    j_max_mps3: float | None
    alice_start_velocity_mps: np.ndarray
    alice_end_velocity_mps: np.ndarray
    jack_start_velocity_mps: np.ndarray
    jack_end_velocity_mps: np.ndarray
    bob_m: np.ndarray
    eve_m: np.ndarray
    targets_m: np.ndarray
    eves_m: np.ndarray | None  # further Eves (E - 1, 2), None: the paper's single Eve
    eve_uncertainty_m: object  # None, a radius, or (E,) radii
    target_seed: int | None
    t_s: float
    dt_s: float
    antennas: int
    spacing_wavelengths: float
    p_a_max_w: float
    p_j_max_w: float
    noise_bob_w: float
    noise_eve_w: float
    beta: float
    phi_jb: float
    phi_rb: float
    phi_je: float
    phi_re: float
    array_model: str  # "paper" (9) or "ula3d" (oriented arrays, beyond the paper)
    alice_array_axis_deg: object  # heading in degrees or "vertical" (ula3d only)
    jack_array_axis_deg: object
    gamma_w: float
    delta_ns: int
    tau: float
    sensing_constraint: str
    initial_trajectories: tuple[str, ...]
    bcd_max_iter: int
    bcd_tol: float
    sca_max_iter: int
    sca_tol: float
    rank_penalty: float
    trust_radius_m: float
    trust_shrink: float
    beam_warm_start: str
    certify_gap: float | None  # None: the slot-decoupled mission bound only
    certify_time_s: float | None
    origin_lat_deg: float
    origin_lon_deg: float
    origin_alt_m: float
    alice_sysid: int
    jack_sysid: int
    acceptance_radius_m: float
    home_at_seq0: bool
    geofence: object  # planner.geofence.Geofence or None
    max_home_distance_m: float
    raw: dict
    source: str | None = None

    # --- derived quantities -----------------------------------------------------------
    @property
    def n_slots(self) -> int:
        """N = T / dt (validated to be an integer)."""
        return int(round(self.t_s / self.dt_s))

    @property
    def n_targets(self) -> int:
        """K."""
        return int(self.targets_m.shape[0])

    @property
    def n_sensing(self) -> int:
        """N_s = K * Delta_Ns (DESIGN reading 6)."""
        return self.n_targets * self.delta_ns

    @property
    def d_max_m(self) -> float:
        """D_max = V_max * dt, the largest displacement per slot (2)."""
        return self.v_max_mps * self.dt_s

    @property
    def all_eves_m(self) -> np.ndarray:
        """(E, 2) every eavesdropper's nominal position: ``eve_m`` first, then ``eves_m``."""
        if self.eves_m is None:
            return self.eve_m[None, :]
        return np.vstack([self.eve_m[None, :], self.eves_m])

    @property
    def eve_radii_m(self) -> np.ndarray:
        """(E,) radius of each Eve's uncertainty disk (0: exactly at her position)."""
        r = self.eve_uncertainty_m
        e = len(self.all_eves_m)
        return np.zeros(e) if r is None else np.broadcast_to(np.asarray(r, dtype=float), (e,)).copy()

    @property
    def eve_samples_m(self) -> np.ndarray:
        """(S, 2) the Eve positions the planners design against (:func:`planner.eve_region.eve_sample_points`)."""
        from .eve_region import eve_sample_points

        return eve_sample_points(self.all_eves_m, self.eve_radii_m)

    @property
    def robust_eve(self) -> bool:
        """True when the secrecy rate is a worst case: several Eves or an uncertainty disk (beyond the paper)."""
        return self.eves_m is not None and len(self.eves_m) > 0 or bool(np.any(self.eve_radii_m > 0))

    @property
    def certify(self) -> bool:
        """The coupled mission bound is asked for (``solver.certify_gap`` or ``solver.certify_time_s``)."""
        return self.certify_gap is not None or self.certify_time_s is not None

    @property
    def has_dynamics_limits(self) -> bool:
        """True when an acceleration or jerk limit is set: plans are then C2 splines (planner.dynamics)."""
        return self.a_max_mps2 is not None or self.j_max_mps3 is not None

    @property
    def alice_axis(self) -> np.ndarray | None:
        """Alice's array axis as a unit ENU 3-vector under ``radio.array_model: ula3d``; None: the paper's
        model (cos(theta) = H / d).  What :func:`planner.model.channel` takes as ``axis``."""
        return self.array_axes()[0]

    @property
    def jack_axis(self) -> np.ndarray | None:
        """Jack's array axis (see :attr:`alice_axis`)."""
        return self.array_axes()[1]

    def array_axes(self) -> tuple:
        """(Alice's, Jack's) unit ENU axis 3-vectors, or (None, None) for the paper's model."""
        if self.array_model != "ula3d":
            return None, None
        from .model import heading_axis

        return heading_axis(self.alice_array_axis_deg), heading_axis(self.jack_array_axis_deg)

    @property
    def slot_times_s(self) -> np.ndarray:
        """t_n = n * dt for n = 0..N (n = 0 is the start, not a transmission slot)."""
        return np.arange(self.n_slots + 1) * self.dt_s

    def to_dict(self) -> dict:
        """The normalised mission dict (a deep copy, safe to edit)."""
        return copy.deepcopy(self.raw)

    def with_overrides(self, overrides: dict) -> "Scenario":
        """A new, re-validated scenario with ``{"section.key": value}`` overrides applied.

        A key may name another spelling of a field (``radio.p_a_max_w`` replaces
        ``radio.p_a_max_dbm``); ``None`` for an optional key removes it.
        """
        d = self.to_dict()
        for path, value in overrides.items():
            sec, _, key = path.rpartition(".")
            target = d.setdefault(sec, {}) if sec else d
            if not isinstance(target, dict):
                raise ScenarioError(path, value, f"a key inside the section {sec!r}")
            field = _FIELD_BY_KEY.get((sec, key))
            if field is not None:
                for k in field.keys:
                    target.pop(k, None)
                if value is None and field.optional:
                    continue  # null removes an optional key (e.g. back to the paper's ideal kinematics)
            target[key] = value
        return scenario_from_dict(d, source=self.source)

    def __repr__(self) -> str:
        return (
            f"Scenario({self.name!r}: N={self.n_slots} slots of {self.dt_s:g} s, M={self.antennas}, "
            f"K={self.n_targets}, P_a={float(w_to_dbm(self.p_a_max_w)):.1f} dBm, "
            f"P_j={float(w_to_dbm(self.p_j_max_w)):.1f} dBm, Gamma={float(w_to_dbm(self.gamma_w)):.1f} dBm)"
        )


_FIELD_BY_KEY: dict[tuple[str, str], Field] = {(f.section, k): f for f in FIELDS for k in f.keys}


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a mission YAML file (read by :mod:`planner.safe_load`: YAML 1.2 core schema, at most
    1 MiB, duplicate keys refused, ...)."""
    p = Path(path)
    src = str(p)
    try:
        text = read_text(p, MAX_YAML_BYTES, "mission file")
        data = parse_yaml(text)
    except FileNotFoundError:
        raise ScenarioError("<file>", src, "an existing mission YAML file") from None
    except OSError as e:
        raise ScenarioError("<file>", src, f"a readable file ({e.strerror})") from None
    except InputError as e:  # planner.safe_load: size, encoding, nesting, aliases, duplicate keys, numbers
        raise ScenarioError(e.path, e.value, e.allowed, source=src) from None
    except yaml.YAMLError as e:
        raise ScenarioError("<yaml>", f"syntax error at {yaml_error_where(e, text)}", "valid YAML", source=src) from None
    return scenario_from_dict(data, source=src, from_file=True)


def scenario_from_dict(data, source: str | None = None, check_reachability: bool = True,
                       from_file: bool = False) -> Scenario:
    """Validate a mission dict (as parsed from YAML) and build the :class:`Scenario`.

    ``check_reachability=False`` skips the one check that needs a solver (the end points
    under the dynamics limits): a plan file carries its own tracks, checked by
    ``Plan.violations()`` instead, and reading one should not cost a conic solve.
    ``from_file=True`` (:func:`load_scenario`) also requires the keys a mission file must
    give (``Field.required_in_file``: the origin), which dicts built in code may leave to
    their defaults.
    """
    try:
        return _build(data, source, check_reachability, from_file)
    except ScenarioError as e:
        if e.source is None and source is not None:
            raise ScenarioError(e.path, e.value, e.allowed, source=source) from None
        raise


# --- field parsing ------------------------------------------------------------------------


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _float(value) -> float:
    """float(value), NaN for an integer beyond the float range (out of range, never OverflowError)."""
    try:
        return float(value)
    except OverflowError:
        return math.nan


def _parse_float(path, value, spelling):
    if not _is_number(value) or not math.isfinite(_float(value)):
        raise ScenarioError(path, value, spelling.allowed())
    v = float(value)
    lo, hi = spelling.lo, spelling.hi
    if (lo is not None and (v < lo or (spelling.lo_open and v == lo))) or (hi is not None and v > hi):
        raise ScenarioError(path, value, spelling.allowed())
    return spelling.to_si(v) if spelling.to_si else v


def _parse_xy(path, value):
    allowed = "[x, y]: two finite numbers in metres, |x|, |y| <= 100 km"
    if not isinstance(value, (list, tuple)) or len(value) != 2 or not all(_is_number(c) for c in value):
        raise ScenarioError(path, value, allowed)
    xy = np.array([_float(c) for c in value])
    if not np.all(np.isfinite(xy)) or np.any(np.abs(xy) > _XY_LIMIT_M):
        raise ScenarioError(path, value, allowed)
    return xy


def _parse_field(f: Field, sec_dict: dict, path_prefix: str, from_file: bool = False):
    present = [k for k in f.keys if k in sec_dict]
    if len(present) > 1:
        raise ScenarioError(path_prefix + present[1], sec_dict[present[1]],
                            f"only one of {', '.join(f.keys)} (both {present[0]!r} and {present[1]!r} given)")
    if not present:
        if f.required or (from_file and f.required_in_file):
            raise ScenarioError(path_prefix + f.primary, "<missing>", f"a value ({f.doc})")
        if f.optional:  # absent stays absent (the paper's missions keep their normalised dict)
            return None if f.default is None else (np.array(f.default, dtype=float) if f.kind == "xy" else f.default)
        key, value = f.primary, copy.deepcopy(f.default)
        sec_dict[key] = value  # fill the default into the normalised dict
    else:
        key = present[0]
        value = sec_dict[key]
    path = path_prefix + key

    if f.kind == "float":
        spelling = next(s for s in f.spellings if s.key == key)
        return _parse_float(path, value, spelling)
    if f.kind in ("int", "int_or_null"):
        if value is None and f.kind == "int_or_null":
            return None
        lo, hi = f.int_range
        allowed = f"an integer in [{lo}, {hi}]" + (" or null" if f.kind == "int_or_null" else "")
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise ScenarioError(path, value, allowed)
        return int(value)
    if f.kind == "bool":
        if not isinstance(value, bool):
            raise ScenarioError(path, value, "true or false")
        return value
    if f.kind == "str":
        if not isinstance(value, str):
            raise ScenarioError(path, value, "a string")
        return value
    if f.kind == "line":
        if not isinstance(value, str):
            raise ScenarioError(path, value, "a string")
        if len(value) > MAX_LINE_CHARS or one_line(value, None) != value:
            raise ScenarioError(path, value, f"a string of at most {MAX_LINE_CHARS} characters without control "
                                "characters (one line)")
        return value
    if f.kind == "choice":
        if value not in f.choices:
            raise ScenarioError(path, value, "one of " + ", ".join(f.choices))
        return value
    if f.kind == "choice_list":
        if (not isinstance(value, list) or not value or any(v not in f.choices for v in value)
                or len(set(value)) != len(value)):
            raise ScenarioError(path, value, "a non-empty list without repeats of " + ", ".join(f.choices))
        return tuple(value)
    if f.kind == "xy":
        return _parse_xy(path, value)
    if f.kind == "axis":
        allowed = "a heading in [0, 360] degrees clockwise from north, or the string 'vertical'"
        if value == "vertical":
            return value
        if not _is_number(value) or not 0.0 <= _float(value) <= 360.0:
            raise ScenarioError(path, value, allowed)
        return float(value)
    if f.kind == "geofence":
        from .geofence import parse_geofence

        return parse_geofence(value, path)
    if f.kind == "radii":
        allowed = f"a number in [0, {MAX_EVE_RADIUS_M:g}] m, or a list of them with one radius per Eve"
        vals = value if isinstance(value, list) else [value]
        if (not vals or not all(_is_number(v) for v in vals)
                or not all(0.0 <= _float(v) <= MAX_EVE_RADIUS_M for v in vals)):
            raise ScenarioError(path, value, allowed)
        return float(value) if not isinstance(value, list) else np.array([float(v) for v in vals])
    if f.kind == "xy_list":
        if not isinstance(value, list):
            raise ScenarioError(path, value, "a list of [x, y] positions (possibly empty)")
        pts = [_parse_xy(f"{path}[{i}]", v) for i, v in enumerate(value)]
        return np.array(pts, dtype=float).reshape(len(pts), 2)
    raise AssertionError(f.kind)  # pragma: no cover


def _build(data, source, check_reachability: bool = True, from_file: bool = False) -> Scenario:
    if not isinstance(data, dict):
        raise ScenarioError("<top level>", type(data).__name__, "a mapping with the sections " + ", ".join(s for s in SECTIONS if s))
    d = copy.deepcopy(data)
    # unknown sections / keys
    for key, val in d.items():
        if key in SECTIONS and key:
            if not isinstance(val, dict):
                raise ScenarioError(key, val, f"a mapping of {key} keys")
            known = {k for f in FIELDS if f.section == key for k in f.keys}
            for sub in val:
                if sub not in known:
                    raise ScenarioError(f"{key}.{sub}", val[sub], "one of the keys " + ", ".join(sorted(known)))
        elif key not in {k for f in FIELDS if f.section == "" for k in f.keys}:
            raise ScenarioError(key, val, "one of the top-level keys " + ", ".join(
                sorted([k for k in SECTIONS if k] + [f.primary for f in FIELDS if f.section == ""])))
    values = {}
    for f in FIELDS:
        if f.section:
            sec = d.setdefault(f.section, {})
            values[f.attr] = _parse_field(f, sec, f.section + ".", from_file)
        else:
            values[f.attr] = _parse_field(f, d, "", from_file)
    sc = Scenario(**values, raw=d, source=source)
    _check_cross_fields(sc, check_reachability)
    return sc


# --- checks spanning several fields ---------------------------------------------------------


def _spelled(sc: Scenario, section: str, attr: str) -> str:
    f = next(f for f in FIELDS if f.attr == attr)
    sec = sc.raw.get(section, {})
    key = next((k for k in f.keys if k in sec), f.primary)
    return f"{section}.{key}"


def _check_dynamics(sc: Scenario, check_reachability: bool = True) -> None:
    """Boundary velocities need a limit and V_max; each end must be reachable under the limits (planner.dynamics)."""
    for who in ("alice", "jack"):
        for end in ("start", "end"):
            key = f"{who}_{end}_velocity_mps"
            v = getattr(sc, key)
            if key not in sc.raw.get("uav", {}):
                continue
            if not sc.has_dynamics_limits and np.any(v != 0):
                raise ScenarioError(f"uav.{key}", sc.raw["uav"][key], "[0, 0] unless uav.a_max_mps2 or uav.j_max_mps3 "
                                    "is set (the paper's ideal kinematics change velocity instantly)")
            if float(np.linalg.norm(v)) > sc.v_max_mps:
                raise ScenarioError(f"uav.{key}", sc.raw["uav"][key], f"a speed of at most uav.v_max_mps = {sc.v_max_mps:g} m/s")
    if not sc.has_dynamics_limits or not check_reachability:
        return
    from dataclasses import replace

    from .dynamics import limits_for, shortest_feasible_slots

    for who in ("alice", "jack"):
        lim = limits_for(sc, who)
        start, end = getattr(sc, f"{who}_start_m"), getattr(sc, f"{who}_end_m")
        n_ok = shortest_feasible_slots(sc.n_slots, sc.dt_s, lim, start, end)
        if n_ok is None:
            continue
        names = [f"v_max {sc.v_max_mps:g} m/s"]
        if lim.a_max_mps2 is not None:
            names.append(f"uav.a_max_mps2 = {lim.a_max_mps2:g} m/s^2")
        if lim.j_max_mps3 is not None:
            names.append(f"uav.j_max_mps3 = {lim.j_max_mps3:g} m/s^3")
        # which limit binds: drop the jerk limit, then make acceleration practically free (V_max / dt^2 * 1e3)
        free = replace(lim, a_max_mps2=1e3 * sc.v_max_mps / sc.dt_s, j_max_mps3=None)
        if shortest_feasible_slots(sc.n_slots, sc.dt_s, free, start, end) is not None:
            binding = "the speed limit with the boundary velocities"
        elif (lim.a_max_mps2 is not None and lim.j_max_mps3 is not None
              and shortest_feasible_slots(sc.n_slots, sc.dt_s, replace(lim, j_max_mps3=None), start, end) is None):
            binding = "the jerk limit"
        else:
            binding = "the acceleration limit" if lim.a_max_mps2 is not None else "the jerk limit"
        shortest = "no mission up to 4096 slots" if n_ok < 0 else f"T >= {n_ok * sc.dt_s:g} s ({n_ok} slots)"
        raise ScenarioError("timing.t_s", sc.raw["timing"]["t_s"],
                            f"{shortest}: uav.{who}_end_m is not reachable from uav.{who}_start_m in "
                            f"{sc.n_slots} slots under {', '.join(names)} and the boundary velocities "
                            f"({binding} binds)")


def _check_eves(sc: Scenario) -> None:
    """At most MAX_EVES Eves in all; a list of radii has one per Eve; no Eve's disk holds Bob."""
    e = len(sc.all_eves_m)
    if e > MAX_EVES:
        raise ScenarioError("ground.eves_m", sc.raw["ground"]["eves_m"],
                            f"at most {MAX_EVES - 1} further eavesdroppers ({MAX_EVES} with ground.eve_m)")
    r = sc.eve_uncertainty_m
    if isinstance(r, np.ndarray) and len(r) != e:
        raise ScenarioError("ground.eve_uncertainty_m", sc.raw["ground"]["eve_uncertainty_m"],
                            f"one number, or a list of {e} radii (one per Eve: ground.eve_m, then ground.eves_m)")
    d = np.linalg.norm(sc.all_eves_m - sc.bob_m, axis=1) - sc.eve_radii_m
    if np.any(d <= 0):
        i = int(np.argmin(d))
        raise ScenarioError("ground.eve_uncertainty_m" if sc.eve_radii_m[i] > 0 else "ground.eves_m",
                            float(sc.eve_radii_m[i]) if sc.eve_radii_m[i] > 0 else sc.all_eves_m[i].tolist(),
                            f"an Eve whose disk does not reach Bob at {sc.bob_m.tolist()} m (Eve {i + 1} would be at "
                            "Bob's place: no positive secrecy rate is possible there)")


def _check_array_model(sc: Scenario) -> None:
    """Array axes are only meaningful for the oriented model: refuse them with the paper's (silently unused)."""
    if sc.array_model == "ula3d":
        return
    radio = sc.raw.get("radio", {})
    for key in ("alice_array_axis_deg", "jack_array_axis_deg"):
        if key in radio:
            raise ScenarioError(f"radio.{key}", radio[key], "no array axis unless radio.array_model is ula3d "
                                "(the paper's model has the axis vertical)")


def _check_cross_fields(sc: Scenario, check_reachability: bool = True) -> None:
    ratio = sc.t_s / sc.dt_s
    if not ratio <= MAX_SLOTS * (1 + 1e-9):  # also inf (dt = 5e-324)
        raise ScenarioError("timing.dt_s", sc.raw["timing"]["dt_s"],
                            f"at least timing.t_s / {MAX_SLOTS} = {sc.t_s / MAX_SLOTS:g} s: N = T/dt is at most "
                            f"{MAX_SLOTS} slots (here T/dt = {ratio:g}; docs/scenario.md)")
    if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
        raise ScenarioError("timing.t_s", sc.raw["timing"]["t_s"],
                            f"a whole multiple of timing.dt_s = {sc.dt_s:g} s (T/dt = {ratio:g} is not an integer >= 1)")
    _check_eves(sc)
    _check_array_model(sc)
    n = sc.n_slots
    if sc.n_sensing > n:
        raise ScenarioError("sensing.delta_ns", sc.delta_ns,
                            f"K * delta_ns <= N: K = {sc.n_targets} targets need {sc.n_sensing} sensing slots "
                            f"but the mission has N = {n}; delta_ns <= {n // max(sc.n_targets, 1)}")
    reach = n * sc.d_max_m
    for who in ("alice", "jack"):
        start, end = getattr(sc, f"{who}_start_m"), getattr(sc, f"{who}_end_m")
        dist = float(np.linalg.norm(end - start))
        if dist > reach * (1 + 1e-12):
            raise ScenarioError(f"uav.{who}_end_m", sc.raw["uav"][f"{who}_end_m"],
                                f"a point within N * v_max * dt = {reach:g} m of uav.{who}_start_m "
                                f"(it is {dist:.2f} m away)")
    _check_dynamics(sc, check_reachability)
    dh = sc.h_a_m - sc.h_j_m
    end_sep = math.sqrt(float(np.sum((sc.alice_end_m - sc.jack_end_m) ** 2)) + dh * dh)
    if end_sep < sc.d_min_m * (1 - 1e-12):
        raise ScenarioError(_spelled(sc, "uav", "d_min_m"), sc.raw["uav"]["d_min_m"],
                            f"at most the 3-D separation of the end points at slot N ({end_sep:.2f} m), "
                            "since constraint (3) must hold there")
    if sc.geofence is not None:
        _check_geofence(sc)
    if sc.alice_sysid == sc.jack_sysid:
        raise ScenarioError("mavlink.jack_sysid", sc.jack_sysid, f"a system id different from mavlink.alice_sysid = {sc.alice_sysid}")
    if sc.n_sensing > 0:
        from .model import distance_m, sensing_gain_bound_w
        from .trajectory import closest_reachable_points  # local: trajectory imports nothing from here

        best = np.zeros(sc.n_targets)
        m = sc.antennas
        for k, g in enumerate(sc.targets_m):
            pa = closest_reachable_points(sc.alice_start_m, sc.alice_end_m, g, n, sc.d_max_m)[1:]
            pj = closest_reachable_points(sc.jack_start_m, sc.jack_end_m, g, n, sc.d_max_m)[1:]
            ga = sensing_gain_bound_w(sc.p_a_max_w, m, distance_m(pa, sc.h_a_m, g))
            gj = sensing_gain_bound_w(sc.p_j_max_w, m, distance_m(pj, sc.h_j_m, g))
            best[k] = float(np.max(ga + gj))
        worst = int(np.argmin(best))
        if sc.gamma_w > best[worst] * (1 + 1e-9):
            raise ScenarioError(_spelled(sc, "sensing", "gamma_w"), sc.raw["sensing"].get("gamma_dbm", sc.raw["sensing"].get("gamma_w")),
                                f"at most {float(w_to_dbm(best[worst])):.2f} dBm ({best[worst]:.3e} W): the largest "
                                f"sum-beampattern gain (18) any reachable positions give target {worst} "
                                f"at {sc.targets_m[worst].tolist()} m with full power of both UAVs on it")


def _check_geofence(sc: Scenario) -> None:
    """Start and end points inside the fence by its margin; the fixed altitudes within its limits."""
    fence = sc.geofence
    raw = sc.raw["mavlink"]["geofence"]
    for who in ("alice", "jack"):
        for end in ("start", "end"):
            p = getattr(sc, f"{who}_{end}_m")
            out = float(fence.outside_m(p))
            if out > -fence.margin_m + 1e-9:
                where = f"{out:.2f} m outside it" if out > 0 else f"only {-out:.2f} m inside it"
                raise ScenarioError(f"uav.{who}_{end}_m", sc.raw["uav"][f"{who}_{end}_m"],
                                    f"a point at least mavlink.geofence.margin_m = {fence.margin_m:g} m inside the "
                                    f"geofence ({where})")
    for key, h in (("h_a_m", sc.h_a_m), ("h_j_m", sc.h_j_m)):
        why = fence.altitude_problem(h)
        if why:
            raise ScenarioError(f"uav.{key}", sc.raw["uav"][key], f"an altitude inside the geofence limits ({why}; "
                                f"mavlink.geofence = {raw!r})"[:300])
