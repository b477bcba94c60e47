"""The mission-file schema: every key, its unit, default, allowed range and meaning.

This table is the single source of truth for the loader (:mod:`planner.scenario`)
and for ``docs/scenario.md`` (generated from it by :func:`render_markdown`; a test
checks the committed file is current).

A field may be spelled in more than one unit (``p_a_max_dbm`` or ``p_a_max_w``,
``phi_jb_db`` or ``phi_jb``); exactly one spelling may appear in a file.  Each
spelling has its own range, checked in the unit the user wrote.
"""

from __future__ import annotations

from dataclasses import dataclass

from .safe_load import MAX_DEPTH, MAX_NODES, MAX_STRING_CHARS, MAX_YAML_BYTES
from .units import db_to_ratio, dbm_to_w

__all__ = ["Spelling", "Field", "FIELDS", "SECTIONS", "MAX_SLOTS", "MAX_LINE_CHARS", "MAX_EVES", "MAX_EVE_RADIUS_M",
           "render_markdown"]

# N = T / dt is at most this: an hour of the paper's 0.5 s slots.  Planning time grows linearly in N
# (`plan --scheme fhf` about 30 ms per slot on one core, mostly the certificate: about 4 minutes at the
# cap; the optimising schemes far more), and a plan file grows with N * M^2 (about 340 MB at the cap
# with M = 16).
MAX_SLOTS = 7200
# a "line" (the mission name): printed in progress lines and plot titles, so no control characters
# (an ESC would reach the terminal) and short
MAX_LINE_CHARS = 200
MAX_EVES = 8  # eavesdroppers in all (ground.eve_m and ground.eves_m)
MAX_EVE_RADIUS_M = 100.0  # ground.eve_uncertainty_m


@dataclass(frozen=True)
class Spelling:
    """One way of writing a field: its key, unit, range and conversion to SI."""

    key: str
    unit: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False  # True: value must be > lo
    to_si: object = None  # callable or None (identity)

    def allowed(self) -> str:
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        left = "(" if self.lo_open or self.lo is None else "["
        return f"a finite number in {left}{lo}, {hi}]" + (f" {self.unit}" if self.unit else "")


@dataclass(frozen=True)
class Field:
    """A scenario field: attribute name on Scenario, section, kind, default, doc."""

    attr: str
    section: str
    kind: str  # float | int | bool | str | line | choice | xy | xy_list | choice_list | int_or_null | geofence | radii
    #            | axis (a heading in degrees or "vertical")
    doc: str
    spellings: tuple[Spelling, ...] = ()
    default: object = None
    required: bool = False
    choices: tuple[str, ...] = ()
    int_range: tuple[int, int] | None = None
    optional: bool = False  # absent -> attribute ``default`` (or None), nothing filled into the normalised dict
    required_in_file: bool = False  # a mission file must give it; ``default`` serves dicts built in code

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(s.key for s in self.spellings) if self.spellings else (self.attr,)

    @property
    def primary(self) -> str:
        return self.keys[0]


def _f(attr, section, doc, *spellings, default=None, required=False, optional=False, required_in_file=False):
    return Field(attr, section, "float", doc, tuple(spellings), default, required, optional=optional,
                 required_in_file=required_in_file)


# why the origin has no default in a file: a mission cut short (or with its origin forgotten) would
# otherwise plan, upload and fly it somewhere else on Earth without a word
_IN_FILE = "Required in a mission file: where the mission flies has no default."


_LIMIT_SOURCES = ("Typical multirotor values (defaults of the autopilots' parameter definitions): PX4 "
                  "`MPC_ACC_HOR_MAX` = 5 m/s^2 (`MPC_ACC_HOR` = 3 m/s^2 in auto modes), `MPC_JERK_AUTO` = 4 m/s^3, "
                  "`MPC_JERK_MAX` = 8 m/s^3; ArduPilot Copter `WPNAV_ACCEL` = 250 cm/s^2, `WPNAV_JERK` = 1 m/s^3, "
                  "`PSC_JERK_XY` = 5 m/s^3. The shipped *-flyable missions use 5 m/s^2 and 10 m/s^3.")


def _dbm(key, lo_dbm, hi_dbm, lo_w, hi_w):
    base = key[: -len("_dbm")]
    return (
        Spelling(key, "dBm", lo_dbm, hi_dbm, to_si=lambda x: float(dbm_to_w(x))),
        Spelling(base + "_w", "W", lo_w, hi_w, lo_open=True),
    )


def _phi(key):
    return (
        Spelling(key + "_db", "dB", -200.0, 0.0, to_si=lambda x: float(db_to_ratio(x))),
        Spelling(key, "ratio", 0.0, 1.0),
    )


SECTIONS = {
    "": "Top level",
    "uav": "UAVs (Alice = source, Jack = jammer): altitudes, end points, manoeuvre limits (1)-(3)",
    "ground": "Ground nodes in local ENU metres around `origin`: Bob, Eve, the K sensing targets",
    "timing": "Mission duration and slot length",
    "radio": "Arrays, powers, noise, path loss and residual-SIC levels (Table I)",
    "sensing": "SCS phase: threshold, slots per target, weighting of (52)",
    "solver": "Optimiser settings (the paper leaves them open)",
    "origin": "Geodetic origin of the local ENU frame (home of both vehicles)",
    "mavlink": "Vehicle identities and mission-encoding options",
}

FIELDS: tuple[Field, ...] = (
    Field("name", "", "line", "Short mission name (used in file names, plot titles and progress lines).", required=True),
    Field("description", "", "str", "Free text.", default=""),
    # --- uav -----------------------------------------------------------------------
    _f("h_a_m", "uav", "Alice's fixed altitude H_a.", Spelling("h_a_m", "m", 0.0, 10000.0, lo_open=True), default=120.0),
    _f("h_j_m", "uav", "Jack's fixed altitude H_j.", Spelling("h_j_m", "m", 0.0, 10000.0, lo_open=True), default=100.0),
    Field("alice_start_m", "uav", "xy", "Alice's initial horizontal position u_a^I = u_a[0] (1).", default=[0.0, 0.0]),
    Field("alice_end_m", "uav", "xy", "Alice's final horizontal position u_a^F = u_a[N] (1).", default=[100.0, 0.0]),
    Field("jack_start_m", "uav", "xy", "Jack's initial horizontal position u_j^I = u_j[0] (1).", default=[0.0, 0.0]),
    Field("jack_end_m", "uav", "xy", "Jack's final horizontal position u_j^F = u_j[N] (1).", default=[100.0, 0.0]),
    _f("v_max_mps", "uav", "Maximum horizontal speed V_max; D_max = V_max * dt (2).",
       Spelling("v_max_mps", "m/s", 0.0, 200.0, lo_open=True), default=20.0),
    _f("d_min_m", "uav", "Minimum 3-D separation between the UAVs (3).", Spelling("d_min_m", "m", 0.0, 1000.0), default=20.0),
    _f("a_max_mps2", "uav", "Horizontal acceleration limit of both UAVs (beyond the paper). Absent: the paper's ideal "
       "kinematics (only V_max). Set: every plan is a C2 cubic spline through the slot points whose peak "
       "acceleration is at most this (docs/plan-format.md, 'reference'). " + _LIMIT_SOURCES,
       Spelling("a_max_mps2", "m/s^2", 0.0, 100.0, lo_open=True), optional=True),
    _f("j_max_mps3", "uav", "Horizontal jerk limit of both UAVs (beyond the paper; piecewise-constant jerk of the "
       "spline). Absent: no jerk limit. Setting it alone also makes plans splines (continuous acceleration).",
       Spelling("j_max_mps3", "m/s^3", 0.0, 1000.0, lo_open=True), optional=True),
    Field("alice_start_velocity_mps", "uav", "xy", "Alice's horizontal velocity at u_a[0] (only with a_max_mps2 or "
          "j_max_mps3; default: start from hover).", default=[0.0, 0.0], optional=True),
    Field("alice_end_velocity_mps", "uav", "xy", "Alice's horizontal velocity at u_a[N] (only with limits; default: "
          "end in hover).", default=[0.0, 0.0], optional=True),
    Field("jack_start_velocity_mps", "uav", "xy", "Jack's horizontal velocity at u_j[0] (only with limits).",
          default=[0.0, 0.0], optional=True),
    Field("jack_end_velocity_mps", "uav", "xy", "Jack's horizontal velocity at u_j[N] (only with limits).",
          default=[0.0, 0.0], optional=True),
    # --- ground --------------------------------------------------------------------
    Field("bob_m", "ground", "xy", "Bob's horizontal position v_b.", required=True),
    Field("eve_m", "ground", "xy", "Eve's horizontal position v_e.", required=True),
    Field("targets_m", "ground", "xy_list", "Sensing targets g_k, k = 1..K (list of [x, y]; may be empty).", required=True),
    Field("eves_m", "ground", "xy_list",
          "Further eavesdroppers beside `eve_m` (beyond the paper): the secrecy rate is against the strongest "
          f"of all (list of [x, y], at most {MAX_EVES - 1}). Absent: the paper's single Eve.", optional=True),
    Field("eve_uncertainty_m", "ground", "radii",
          "Radius r of the disk around each Eve where she may be (beyond the paper): one number for every Eve, "
          "or a list with one radius per Eve (`eve_m` first, then `eves_m`). Plans maximise the worst case over "
          "the disks. Absent or 0: Eve is exactly where `eve_m` says.", optional=True),
    Field("target_seed", "ground", "int_or_null",
          "Seed of the uniform draw that produced `targets_m` (record only; null if hand-placed).", default=None,
          int_range=(0, 2**32 - 1)),
    # --- timing --------------------------------------------------------------------
    _f("t_s", "timing", f"Mission duration T; N = T / dt must be an integer, at most {MAX_SLOTS}.", Spelling("t_s", "s", 0.0, 3600.0, lo_open=True), default=10.0),
    _f("dt_s", "timing", f"Slot length dt; at least T / {MAX_SLOTS} (N <= {MAX_SLOTS} slots).", Spelling("dt_s", "s", 0.0, 60.0, lo_open=True), default=0.5),
    # --- radio ---------------------------------------------------------------------
    Field("antennas", "radio", "int", "Elements M of each UAV's uniform linear array.", default=4, int_range=(1, 16)),
    _f("spacing_wavelengths", "radio", "Element spacing d/lambda of the arrays (8).",
       Spelling("spacing_wavelengths", "", 0.0, 10.0, lo_open=True), default=0.5),
    _f("p_a_max_w", "radio", "Alice's transmit power budget P_a^max.", *_dbm("p_a_max_dbm", -30.0, 60.0, 0.0, 1000.0), default=30.0),
    _f("p_j_max_w", "radio", "Jack's transmit power budget P_j^max.", *_dbm("p_j_max_dbm", -30.0, 60.0, 0.0, 1000.0), default=25.0),
    _f("noise_bob_w", "radio", "Noise power sigma_b^2 at Bob.", *_dbm("noise_bob_dbm", -200.0, 0.0, 0.0, 1.0), default=-80.0),
    _f("noise_eve_w", "radio", "Noise power sigma_e^2 at Eve.", *_dbm("noise_eve_dbm", -200.0, 0.0, 0.0, 1.0), default=-80.0),
    _f("beta", "radio", "Path loss beta at the reference distance 1 m (a ratio in dB; DESIGN reading 2).",
       Spelling("beta_db", "dB", -200.0, 0.0, to_si=lambda x: float(db_to_ratio(x))), Spelling("beta", "ratio", 0.0, 1.0, lo_open=True),
       default=-30.0),
    _f("phi_jb", "radio", "Residual AN level at Bob after SIC, phi_jb in [0, 1].", *_phi("phi_jb"), default=-20.0),
    _f("phi_rb", "radio", "Residual sensing-signal level at Bob after SIC, phi_rb.", *_phi("phi_rb"), default=-20.0),
    _f("phi_je", "radio", "Residual AN level at Eve, phi_je (Eve cannot cancel: 0 dB).", *_phi("phi_je"), default=0.0),
    _f("phi_re", "radio", "Residual sensing-signal level at Eve, phi_re.", *_phi("phi_re"), default=0.0),
    Field("array_model", "radio", "choice",
          "Steering model of both arrays (beyond the paper): `paper` -- cos(theta) = H / d (9), the array "
          "axis vertical; `ula3d` -- an oriented ULA, cos(theta) = (v - p) . axis / d with p the UAV's 3-D "
          "position, v the node's and the axis from `alice_array_axis_deg` / `jack_array_axis_deg` "
          "(a `vertical` axis points straight down and gives the paper's steering exactly). Absent: `paper`.",
          default="paper", choices=("paper", "ula3d"), optional=True),
    Field("alice_array_axis_deg", "radio", "axis",
          "Alice's array axis under `array_model: ula3d`: the horizontal heading of the axis in degrees "
          "clockwise from north (the y axis; 90 = east), or `vertical` (pointing down, element index growing "
          "towards the ground). Only with `array_model: ula3d`.", default="vertical", optional=True),
    Field("jack_array_axis_deg", "radio", "axis",
          "Jack's array axis under `array_model: ula3d` (as `alice_array_axis_deg`).", default="vertical",
          optional=True),
    # --- sensing -------------------------------------------------------------------
    _f("gamma_w", "sensing", "Threshold Gamma on the distance-normalised sum-beampattern gain (18), in watts "
       "(no beta; DESIGN reading 3).", *_dbm("gamma_dbm", -200.0, 60.0, 0.0, 1000.0), default=-20.0),
    Field("delta_ns", "sensing", "int", "Sensing slots per target Delta_Ns; N_s = K * Delta_Ns <= N (reading 6).",
          default=2, int_range=(0, 100000)),
    _f("tau", "sensing", "Weight tau of the weighted distance (52).", Spelling("tau", "", 0.0, 1.0), default=0.5),
    Field("sensing_constraint", "sensing", "choice",
          "Which targets the sensing constraint covers in a sensing slot: the one Algorithm 2 assigned "
          "(`assigned`, reading 7) or every target (`all`, literal (54b)).",
          spellings=(Spelling("constraint", ""),), default="assigned", choices=("assigned", "all")),
    # --- solver --------------------------------------------------------------------
    Field("initial_trajectories", "solver", "choice_list",
          "BCD initial trajectories to run; the best result is kept and all are reported.",
          default=["straight", "fhf"], choices=("straight", "fhf")),
    Field("bcd_max_iter", "solver", "int", "Iteration cap of Algorithm 1.", default=20, int_range=(1, 1000)),
    _f("bcd_tol", "solver", "Stop Algorithm 1 when the ASR improves by less than this (phi_0).",
       Spelling("bcd_tol_bps_hz", "bps/Hz", 0.0, 10.0, lo_open=True), default=1e-3),
    Field("sca_max_iter", "solver", "int", "Iteration cap of each SCA loop (t_1, t_2, t_3, t_4).", default=20, int_range=(1, 1000)),
    _f("sca_tol", "solver", "Stop an SCA loop when its objective improves by less than this (phi_1..phi_3).",
       Spelling("sca_tol_bps_hz", "bps/Hz", 0.0, 10.0, lo_open=True), default=1e-3),
    _f("rank_penalty", "solver", "Weight 1/iota of the rank-one penalty (29)/(60), in bps/Hz per normalised power unit.",
       Spelling("rank_penalty", "", 0.0, 1e6), default=1.0),
    _f("trust_radius_m", "solver", "Initial trust-region radius psi of (43)/(49).",
       Spelling("trust_radius_m", "m", 0.0, 10000.0, lo_open=True), default=10.0),
    _f("trust_shrink", "solver", "Shrink factor r_a = r_j of the trust region on a rejected step.",
       Spelling("trust_shrink", "", 0.0, 1.0, lo_open=True), default=0.5),
    Field("beam_warm_start", "solver", "choice",
          "Where the P6 SCA starts from the closed-form best responses of Alice (generalised eigenvector) and "
          "Jack (eigenvector family) instead of the incoming beams (beyond the paper): `fixed_paths` only in "
          "fhf_bf, whose paths are not optimised; `always` also before every BCD beam block; `never` "
          "(P6 always starts from the incoming beams, full-power MRT at the first BCD iteration).",
          default="fixed_paths", choices=("fixed_paths", "always", "never")),
    _f("certify_gap", "solver", "Target of the coupled mission bound (beyond the paper; planner.bound_mission): "
       "refine until (bound - best plan) / best plan is at most this, or the leaf budget (170,000 leaves) ends. "
       "Absent: the slot-decoupled mission bound only (cheap; docs/plan-format.md, 'Certificate').",
       Spelling("certify_gap", "", 0.0, 1.0, lo_open=True), optional=True),
    _f("certify_time_s", "solver", "Wall-clock budget of the coupled mission bound, checked at the end of each "
       "refinement round (beyond the paper). Set alone, it runs the coupled bound without a target. The plan "
       "file then records the time it took and that the bound depends on the machine.",
       Spelling("certify_time_s", "s", 0.0, 86400.0, lo_open=True), optional=True),
    # --- origin --------------------------------------------------------------------
    _f("origin_lat_deg", "origin", "Latitude of the local ENU origin (WGS-84). " + _IN_FILE,
       Spelling("lat_deg", "deg", -90.0, 90.0), default=36.6, required_in_file=True),
    _f("origin_lon_deg", "origin", "Longitude of the local ENU origin (WGS-84). " + _IN_FILE,
       Spelling("lon_deg", "deg", -180.0, 180.0), default=117.0, required_in_file=True),
    _f("origin_alt_m", "origin", "Ellipsoidal altitude of the origin; vehicle altitudes are relative to it. " + _IN_FILE,
       Spelling("alt_m", "m", -1000.0, 10000.0), default=50.0, required_in_file=True),
    # --- mavlink -------------------------------------------------------------------
    Field("alice_sysid", "mavlink", "int", "MAVLink system id of Alice.", default=1, int_range=(1, 254)),
    Field("jack_sysid", "mavlink", "int", "MAVLink system id of Jack.", default=2, int_range=(1, 254)),
    _f("acceptance_radius_m", "mavlink", "Acceptance radius of the fly-through waypoints (param2 of NAV_WAYPOINT).",
       Spelling("acceptance_radius_m", "m", 0.0, 100.0, lo_open=True), default=0.5),
    Field("home_at_seq0", "mavlink", "bool", "Put home at mission seq 0 (ArduPilot style) instead of the first waypoint (PX4 style).",
          default=False),
    Field("geofence", "mavlink", "geofence",
          "Inclusion geofence (beyond the paper): a convex `polygon_m` ([[x, y], ...], >= 3 vertices) and/or a "
          "`circle` ({center_m: [x, y], radius_m}), optional `min_alt_m`/`max_alt_m` (above home) and `margin_m` "
          "(default 2 m: how far inside the planners stay). Every scheme keeps its slot points inside; `upload` "
          "sends it as the fence (mission_type FENCE) and the altitude limits as FENCE_ALT_MIN/MAX; the pre-flight "
          "gate refuses plans that leave it. Absent: no fence (docs/mavlink.md, 'Geofence').", optional=True),
    _f("max_home_distance_m", "mavlink", "Pre-flight gate: the largest horizontal distance of any plan point from the "
       "home each vehicle reports (like PX4's GF_MAX_HOR_DIST); a plan beyond it is refused before anything is sent.",
       Spelling("max_home_distance_m", "m", 0.0, 1e6, lo_open=True), default=1000.0, optional=True),
)


def _fmt_default(f: Field) -> str:
    if f.required or f.required_in_file:
        return "required"
    d = f.default
    if isinstance(d, float):
        return f"`{d:g}`"
    if d is None:
        return "`null`"
    if isinstance(d, bool):
        return "`true`" if d else "`false`"
    if isinstance(d, str):
        return f"`{d}`" if d else '`""`'
    return f"`{d}`"


def _fmt_allowed(f: Field) -> str:
    if f.kind == "float":
        parts = [f"`{s.key}`: {s.allowed()}" for s in f.spellings]
        return "; or ".join(parts)
    if f.kind in ("int", "int_or_null"):
        lo, hi = f.int_range
        return f"integer in [{lo}, {hi}]" + (" or null" if f.kind == "int_or_null" else "")
    if f.kind == "choice":
        return "one of " + ", ".join(f"`{c}`" for c in f.choices)
    if f.kind == "choice_list":
        return "non-empty list of " + ", ".join(f"`{c}`" for c in f.choices)
    if f.kind == "xy":
        return "[x, y], finite, |x|,|y| <= 100 km"
    if f.kind == "xy_list":
        return "list of [x, y], finite, |x|,|y| <= 100 km"
    if f.kind == "radii":
        return f"a number in [0, {MAX_EVE_RADIUS_M:g}] m, or a list of such numbers (one per Eve)"
    if f.kind == "bool":
        return "true or false"
    if f.kind == "axis":
        return "a heading in [0, 360] deg, or `vertical`"
    if f.kind == "geofence":
        return "mapping: `polygon_m` and/or `circle`, optional `min_alt_m`, `max_alt_m`, `margin_m`"
    if f.kind == "line":
        return f"string of at most {MAX_LINE_CHARS} characters, no control characters"
    return "string"


def render_markdown() -> str:
    """docs/scenario.md, generated from :data:`FIELDS`."""
    out = [
        "# Mission file (scenario) reference",
        "",
        "<!-- generated by `python -m planner.scenario_schema`; do not edit by hand -->",
        "",
        "A mission is a YAML file with the sections below. Every key is optional unless marked",
        "*required*; unknown keys are rejected. Positions are local ENU metres (x east, y north)",
        "around the geodetic `origin`. Where a field has two spellings (e.g. `p_a_max_dbm` or",
        "`p_a_max_w`), use one. Defaults are Table I of the paper (case 1 end points). The `origin`",
        "has no default in a file: a mission that does not say where it flies (or a file cut short",
        "before its `origin`) is refused instead of being flown at the defaults' place.",
        "",
        "Reading the file (`planner/safe_load.py`, the same for figure files and, with a larger size",
        f"cap, plan files): at most {MAX_YAML_BYTES >> 20} MiB of UTF-8; at most {MAX_DEPTH} nested mappings/lists;",
        f"at most {MAX_NODES:,} values after expanding aliases (`&a`/`*a` are allowed, an alias counts its",
        "whole value at every use; an alias inside its own anchor is refused); strings of at most",
        f"{MAX_STRING_CHARS:,} characters and no lone surrogate escapes; integers within +-1e308; a key given",
        "twice in one mapping is an error naming both lines. Values are read with the YAML 1.2 core",
        "schema: only `true`/`false` are booleans (`yes`, `no`, `on`, `off` are strings), `1:00` is a",
        "string, `0170` is 170, `0o17`/`0x1f` are octal/hex, `1e3` is a number, `1_000` a string; no",
        "timestamps, merge keys (`<<`) or other tags (`!!binary`, `!!set`, ...).",
        "",
        f"Checks across fields: `timing.t_s / timing.dt_s` is an integer N with 1 <= N <= {MAX_SLOTS} (an hour",
        "of 0.5 s slots; planning time grows linearly in N: `plan --scheme fhf` takes about 30 ms per slot,",
        "about 4 minutes at the cap, the optimising schemes far longer); `K * sensing.delta_ns <= N`;",
        "each UAV's end point is reachable, `|end - start| <= N * v_max_mps * dt_s`; the end points",
        "keep `d_min_m` (3) at slot N; with `a_max_mps2`/`j_max_mps3` set, each end point is reachable",
        "from its start under the speed, acceleration and jerk limits and the boundary velocities (the",
        "error names the limit and the shortest mission time that works); boundary velocities need a",
        "limit and must not exceed `v_max_mps`; `sensing.gamma_*` is not above the largest gain (18) any",
        "reachable positions allow (both UAVs at their closest reachable point to the target, full",
        "power on it); `mavlink.alice_sysid != mavlink.jack_sysid`. A violation is reported as one",
        "line naming the key path, the value and what is allowed (exit code 2).",
        "",
        "Unit conversions: dBm -> W is 10^((x-30)/10); dB -> ratio is 10^(x/10).",
        "",
    ]
    for sec, title in SECTIONS.items():
        out += [f"## `{sec}`" if sec else "## top level", "", title + ".", ""]
        out += ["| key | meaning | default | allowed |", "|---|---|---|---|"]
        for f in FIELDS:
            if f.section != sec:
                continue
            keys = " / ".join(f"`{k}`" for k in f.keys)
            default = _fmt_default(f)
            if f.kind == "float" and not f.required and not f.required_in_file and f.spellings and f.default is not None:
                default = f"`{f.primary}: {f.default:g}`"
            elif f.optional and f.default is None:
                default = "absent"
            out.append(f"| {keys} | {f.doc} | {default} | {_fmt_allowed(f)} |")
        out.append("")
    return "\n".join(out)


if __name__ == "__main__":  # pragma: no cover
    print(render_markdown())
