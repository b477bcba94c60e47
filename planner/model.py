"""The physics of the paper: the one model every part of the project calls.

Pure, vectorised functions (numpy arrays with a leading slot axis).  Units: metres,
watts, linear ratios; rates in bps/Hz.  Equation numbers are the paper's.

Conventions (DESIGN "Readings we fix"):
* channel amplitudes are ``h^H w`` (reading 4), so a beam covariance W enters as ``h^H W h``;
* beta is a ratio (reading 2); the sensing gain (18) carries no beta and is in watts (reading 3);
* a slot with no sensing has R_r = 0, so (15) reduces to (14) and one SINR function serves both.

Shapes: positions ``(..., 2)``; steering vectors and channels ``(..., M)``; beam
covariances ``(..., M, M)``.  ``N`` is the slot axis, ``K`` the target axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "distance_m",
    "VERTICAL_AXIS",
    "heading_axis",
    "cos_theta",
    "cos_theta_box",
    "box_distances_m",
    "steering_vector",
    "channel",
    "quad_form",
    "sinr",
    "eve_sinr",
    "secrecy_rate",
    "average_secrecy_rate",
    "sensing_gain",
    "sensing_gain_bound_w",
    "SlotMetrics",
    "evaluate_slots",
    "TrajectoryReport",
    "trajectory_report",
    "power_report",
    "constraint_violations",
]


def distance_m(u_m, h_m, node_m):
    """3-D distance d_mq = sqrt(|u_m - v_q|^2 + H_m^2) (7); broadcasts over leading axes."""
    off = np.asarray(u_m, dtype=float) - np.asarray(node_m, dtype=float)
    return np.sqrt(np.sum(off * off, axis=-1) + float(h_m) ** 2)


# The array axis of the oriented model ``ula3d`` (beyond the paper; radio.array_model): a unit ENU
# 3-vector (x east, y north, z up).  "vertical" is the axis pointing straight down, (0, 0, -1), element
# index growing towards the ground: then (v - p) . axis / d = H / d, the paper's (9) exactly.
VERTICAL_AXIS = (0.0, 0.0, -1.0)


def heading_axis(heading_deg) -> np.ndarray:
    """The unit ENU axis of a horizontal array whose axis heads ``heading_deg`` degrees clockwise from
    north (y): 0 -> (0, 1, 0) north, 90 -> (1, 0, 0) east; the string ``"vertical"`` -> VERTICAL_AXIS."""
    if isinstance(heading_deg, str):
        if heading_deg != "vertical":
            raise ValueError(f"array axis {heading_deg!r}: a heading in degrees or 'vertical'")
        return np.array(VERTICAL_AXIS)
    h = float(heading_deg) % 360.0
    exact = {0.0: (0.0, 1.0), 90.0: (1.0, 0.0), 180.0: (0.0, -1.0), 270.0: (-1.0, 0.0)}  # no 6e-17 residues
    if h in exact:
        return np.array(exact[h] + (0.0,))
    a = np.deg2rad(h)
    return np.array([np.sin(a), np.cos(a), 0.0])


def cos_theta(u_m, h_m, node_m, axis=None):
    """cos(theta) of the steering vector (8) from a UAV at horizontal ``u_m``, altitude ``h_m``, to a
    ground node at ``node_m``.

    ``axis`` None: the paper's (9), cos(theta) = H / d.  ``axis`` a unit ENU 3-vector (the oriented
    model ``ula3d``): cos(theta) = (v - p) . axis / d with p = (u, H) the UAV and v = (node, 0) the node,
    so VERTICAL_AXIS = (0, 0, -1) gives H / d again (exactly: the horizontal terms are 0).
    """
    d = distance_m(u_m, h_m, node_m)
    if axis is None:
        return float(h_m) / d
    ax = np.asarray(axis, dtype=float)
    off = np.asarray(node_m, dtype=float) - np.asarray(u_m, dtype=float)
    return (off[..., 0] * ax[0] + off[..., 1] * ax[1] - float(h_m) * ax[2]) / d


def box_distances_m(lo_m, hi_m, point_m, h_m):
    """(d_min, d_max) 3-D distances between a point ``point_m`` (..., 2) and horizontal boxes
    [lo_m, hi_m] (..., 2) an altitude difference ``h_m`` apart: the box's nearest and farthest corners
    or edges (what the interval bounds of the worst case and the certificate need)."""
    near = np.clip(point_m, lo_m, hi_m)
    far = np.where(np.abs(lo_m - point_m) > np.abs(hi_m - point_m), lo_m, hi_m)
    return (np.sqrt(np.sum((near - point_m) ** 2, -1) + h_m * h_m),
            np.sqrt(np.sum((far - point_m) ** 2, -1) + h_m * h_m))


def cos_theta_box(off_lo_m, off_hi_m, h_m, axis):
    """Rigorous (lo, hi) of the oriented array's cos(theta) (:func:`cos_theta`) over boxes of horizontal
    offsets ``node - uav`` in [off_lo_m, off_hi_m] (..., 2), at altitude difference ``h_m``.

    With r = (off, -H), cos(theta) = r . x / |r| has gradient (I - r r^T / |r|^2) x / |r| in r, of
    norm at most 1 / |r| <= 1 / d_lo on the box (d_lo: its least 3-D distance; the box is convex, so
    the segment from its centre to any point stays in it).  Hence cos(theta) lies within
    half-diagonal / d_lo of its value at the centre (clipped to [-1, 1]).  Serves boxes of node
    positions (UAV fixed) and of UAV positions (node fixed) alike.
    """
    lo, hi = np.asarray(off_lo_m, dtype=float), np.asarray(off_hi_m, dtype=float)
    h = float(h_m)
    ax = np.asarray(axis, dtype=float)
    c = 0.5 * (lo + hi)
    half = np.sqrt(np.sum((0.5 * (hi - lo)) ** 2, axis=-1))
    near = np.clip(0.0, lo, hi)
    d_lo = np.sqrt(np.sum(near * near, axis=-1) + h * h)
    cos_c = (c[..., 0] * ax[0] + c[..., 1] * ax[1] - h * ax[2]) / np.sqrt(np.sum(c * c, axis=-1) + h * h)
    spread = half / d_lo * (1 + 1e-12) + 1e-15  # and a little for rounding
    return np.clip(cos_c - spread, -1.0, 1.0), np.clip(cos_c + spread, -1.0, 1.0)


def steering_vector(u_m, h_m, node_m, antennas: int, spacing_wavelengths: float = 0.5, axis=None):
    """ULA steering vector a_mq (8) with cos(theta) = H_m / d_mq (9), or with the oriented array's
    cos(theta) = (v - p) . axis / d when ``axis`` is given (:func:`cos_theta`).

    Element ``i`` (0-based) has phase ``2 pi (d/lambda) i cos(theta)``.  Straight above a
    node at d/lambda = 0.5 this is ``[1, -1, 1, -1, ...]``.
    """
    cos_t = cos_theta(u_m, h_m, node_m, axis)
    idx = np.arange(antennas)
    return np.exp(1j * 2.0 * np.pi * spacing_wavelengths * cos_t[..., None] * idx)


def channel(u_m, h_m, node_m, antennas: int, spacing_wavelengths: float, beta: float, axis=None):
    """LoS channel h_mq = a_mq sqrt(beta / d_mq^2) (7), shape (..., M); ``axis``: see :func:`steering_vector`."""
    d = distance_m(u_m, h_m, node_m)
    return (steering_vector(u_m, h_m, node_m, antennas, spacing_wavelengths, axis)
            * np.sqrt(beta / d**2)[..., None])


def quad_form(h, W):
    """Real quadratic form h^H W h over the trailing axes (W Hermitian)."""
    return np.real(np.einsum("...i,...ij,...j->...", np.conj(h), W, h))


def sinr(h_a, W_a, noise_w, h_j=None, W_j=None, phi_j=0.0, R_r=None, phi_r=0.0):
    """Received SINR at a ground node, (14) and (15).

    ``h_a``/``h_j`` are the channels from Alice/Jack to the node, ``W_a = w_a w_a^H`` the
    information beam, ``W_j = w_j w_j^H`` the AN beam and ``R_r`` the sensing covariance.
    Jack's term is dropped when ``h_j`` is None (single-UAV); ``R_r = None`` means no
    sensing signal (an SC slot).
    """
    signal = quad_form(h_a, W_a)
    interference = np.asarray(noise_w, dtype=float) + 0.0 * signal
    if R_r is not None:
        interference = interference + phi_r * quad_form(h_a, R_r)
    if h_j is not None and W_j is not None:
        interference = interference + phi_j * quad_form(h_j, W_j)
    return signal / interference


def secrecy_rate(sinr_bob, sinr_eve):
    """[log2(1 + gamma_b) - log2(1 + gamma_e)]^+ , (16)-(17), in bps/Hz."""
    return np.maximum(np.log2(1.0 + np.asarray(sinr_bob)) - np.log2(1.0 + np.asarray(sinr_eve)), 0.0)


def average_secrecy_rate(rates) -> float:
    """ASR: the mean of the per-slot secrecy rates (DESIGN reading 9)."""
    return float(np.mean(rates))


def sensing_gain(alice_m, h_a_m, targets_m, W_a, R_r, antennas, spacing_wavelengths,
                 jack_m=None, h_j_m=None, W_j=None, alice_axis=None, jack_axis=None):
    """Distance-normalised sum-beampattern gain zeta (18), shape (N, K), in watts.

    zeta_k = a_ak^H (W_a + R_r) a_ak / d_ak^2 + a_jk^H W_j a_jk / d_jk^2; Jack's term is
    dropped when ``jack_m`` is None.  ``alice_m``: (N, 2); ``targets_m``: (K, 2).
    ``alice_axis``/``jack_axis``: the arrays' axes (:func:`steering_vector`; None: the paper's).
    """
    alice_m = np.asarray(alice_m, dtype=float)
    g = np.asarray(targets_m, dtype=float).reshape(-1, 2)
    ua = alice_m[:, None, :]  # (N, 1, 2) against (K, 2)
    a_ak = steering_vector(ua, h_a_m, g, antennas, spacing_wavelengths, alice_axis)  # (N, K, M)
    cov = W_a if R_r is None else W_a + R_r
    zeta = np.real(np.einsum("nki,nij,nkj->nk", np.conj(a_ak), cov, a_ak)) / distance_m(ua, h_a_m, g) ** 2
    if jack_m is not None:
        uj = np.asarray(jack_m, dtype=float)[:, None, :]
        a_jk = steering_vector(uj, h_j_m, g, antennas, spacing_wavelengths, jack_axis)
        zeta = zeta + np.real(np.einsum("nki,nij,nkj->nk", np.conj(a_jk), W_j, a_jk)) / distance_m(uj, h_j_m, g) ** 2
    return zeta


def sensing_gain_bound_w(power_w, antennas: int, d_m):
    """The largest term of (18) one UAV can give a target at 3-D distance ``d_m`` with total
    power ``power_w``: a^H W a <= tr(W) ||a||^2 = P M (all power in a beam along a)."""
    return np.asarray(power_w, dtype=float) * antennas / np.asarray(d_m, dtype=float) ** 2


@dataclass(frozen=True)
class SlotMetrics:
    """Per-slot outcome of a trajectory and beams: arrays of shape (N,) or (N, K)."""

    sinr_bob: np.ndarray
    sinr_eve: np.ndarray
    secrecy_rate_bps_hz: np.ndarray
    sensing_gain_w: np.ndarray

    @property
    def asr_bps_hz(self) -> float:
        return average_secrecy_rate(self.secrecy_rate_bps_hz)


def evaluate_slots(sc, alice_m, W_a, R_r=None, jack_m=None, W_j=None) -> SlotMetrics:
    """SINRs (14)-(15), secrecy rates (16)-(17) and sensing gains (18) of slots n = 1..N.

    ``sc`` is a :class:`planner.scenario.Scenario`; ``alice_m``/``jack_m`` are the slot
    positions (N, 2) (without the start row u[0]); ``jack_m = None`` is the single-UAV
    case.  ``R_r = None`` means no sensing signal in any slot.
    """
    M, s, beta = sc.antennas, sc.spacing_wavelengths, sc.beta
    xa, xj = sc.alice_axis, sc.jack_axis
    h_ab = channel(alice_m, sc.h_a_m, sc.bob_m, M, s, beta, xa)
    if jack_m is not None:
        h_jb = channel(jack_m, sc.h_j_m, sc.bob_m, M, s, beta, xj)
    else:
        h_jb = None
    g_b = sinr(h_ab, W_a, sc.noise_bob_w, h_jb, W_j, sc.phi_jb, R_r, sc.phi_rb)
    g_e = eve_sinr(sc, alice_m, W_a, R_r, jack_m, W_j)
    zeta = sensing_gain(alice_m, sc.h_a_m, sc.targets_m, W_a, R_r, M, s,
                        jack_m, sc.h_j_m, W_j, xa, xj) if sc.n_targets else np.zeros((len(alice_m), 0))
    return SlotMetrics(g_b, g_e, secrecy_rate(g_b, g_e), zeta)


def eve_sinr(sc, alice_m, W_a, R_r=None, jack_m=None, W_j=None):
    """Eve's SINR (15) per slot: at ``ground.eve_m`` (the paper), or -- with several Eves or an
    uncertainty disk (:attr:`Scenario.robust_eve`) -- the largest over the planners' sample points
    of every Eve's disk (:func:`planner.eve_region.eve_sample_points`; the verified worst case over
    the whole disks is :func:`planner.eve_region.worst_leakage`)."""
    M, s, beta = sc.antennas, sc.spacing_wavelengths, sc.beta
    xa, xj = sc.alice_axis, sc.jack_axis
    if not sc.robust_eve:
        h_ae = channel(alice_m, sc.h_a_m, sc.eve_m, M, s, beta, xa)
        h_je = None if jack_m is None else channel(jack_m, sc.h_j_m, sc.eve_m, M, s, beta, xj)
        return sinr(h_ae, W_a, sc.noise_eve_w, h_je, W_j, sc.phi_je, R_r, sc.phi_re)
    pts = sc.eve_samples_m  # (S, 2)
    ua = np.asarray(alice_m, dtype=float)[:, None, :]
    h_ae = channel(ua, sc.h_a_m, pts, M, s, beta, xa)  # (n, S, M)
    sl = (slice(None), None)
    h_je = None if jack_m is None else channel(np.asarray(jack_m, dtype=float)[:, None, :], sc.h_j_m, pts, M, s, beta,
                                               xj)
    g = sinr(h_ae, W_a[sl], sc.noise_eve_w, h_je, None if W_j is None else W_j[sl], sc.phi_je,
             None if R_r is None else R_r[sl], sc.phi_re)
    return np.max(g, axis=1)


# --- constraints (1)-(3) and power budgets ----------------------------------------------------


@dataclass(frozen=True)
class TrajectoryReport:
    """Manoeuvre figures of a pair of tracks (n = 0..N rows)."""

    max_speed_alice_mps: float
    max_speed_jack_mps: float | None
    min_separation_m: float | None  # 3-D, over slots n = 1..N (3)
    start_error_alice_m: float
    end_error_alice_m: float
    start_error_jack_m: float | None
    end_error_jack_m: float | None


def trajectory_report(sc, alice_full_m, jack_full_m=None) -> TrajectoryReport:
    """Speeds (2), 3-D separation (3) and end-point errors (1) of tracks with rows n = 0..N."""
    a = np.asarray(alice_full_m, dtype=float)

    def vmax(u):
        return float(np.max(np.linalg.norm(np.diff(u, axis=0), axis=1)) / sc.dt_s) if len(u) > 1 else 0.0

    rep = dict(max_speed_alice_mps=vmax(a),
               start_error_alice_m=float(np.linalg.norm(a[0] - sc.alice_start_m)),
               end_error_alice_m=float(np.linalg.norm(a[-1] - sc.alice_end_m)),
               max_speed_jack_mps=None, min_separation_m=None, start_error_jack_m=None, end_error_jack_m=None)
    if jack_full_m is not None:
        j = np.asarray(jack_full_m, dtype=float)
        sep = np.sqrt(np.sum((a[1:] - j[1:]) ** 2, axis=1) + (sc.h_a_m - sc.h_j_m) ** 2)
        rep.update(max_speed_jack_mps=vmax(j), min_separation_m=float(np.min(sep)),
                   start_error_jack_m=float(np.linalg.norm(j[0] - sc.jack_start_m)),
                   end_error_jack_m=float(np.linalg.norm(j[-1] - sc.jack_end_m)))
    return TrajectoryReport(**rep)


def power_report(W_a, R_r=None, W_j=None) -> dict:
    """Largest per-slot transmit powers: tr(W_a) + tr(R_r) for Alice, tr(W_j) for Jack, in W."""
    pa = np.real(np.trace(W_a, axis1=-2, axis2=-1))
    if R_r is not None:
        pa = pa + np.real(np.trace(R_r, axis1=-2, axis2=-1))
    out = {"max_power_alice_w": float(np.max(pa))}
    if W_j is not None:
        out["max_power_jack_w"] = float(np.max(np.real(np.trace(W_j, axis1=-2, axis2=-1))))
    return out


def constraint_violations(sc, alice_full_m, W_a, R_r=None, jack_full_m=None, W_j=None,
                          rel_tol: float = 1e-6, abs_tol_m: float = 1e-6) -> list[str]:
    """Human-readable violations of (1)-(3) and the power budgets; empty if the plan is feasible."""
    out = []
    tr = trajectory_report(sc, alice_full_m, jack_full_m)
    vtol = sc.v_max_mps * (1 + rel_tol) + abs_tol_m / sc.dt_s
    if tr.max_speed_alice_mps > vtol:
        out.append(f"Alice max speed {tr.max_speed_alice_mps:.6g} m/s > V_max = {sc.v_max_mps:g} m/s")
    for who, s_err, e_err in (("Alice", tr.start_error_alice_m, tr.end_error_alice_m),
                              ("Jack", tr.start_error_jack_m, tr.end_error_jack_m)):
        if s_err is not None and s_err > abs_tol_m:
            out.append(f"{who} starts {s_err:.3g} m from its start point (1)")
        if e_err is not None and e_err > abs_tol_m:
            out.append(f"{who} ends {e_err:.3g} m from its end point (1)")
    if jack_full_m is not None:
        if tr.max_speed_jack_mps > vtol:
            out.append(f"Jack max speed {tr.max_speed_jack_mps:.6g} m/s > V_max = {sc.v_max_mps:g} m/s")
        if tr.min_separation_m < sc.d_min_m * (1 - rel_tol) - abs_tol_m:
            out.append(f"min 3-D separation {tr.min_separation_m:.6g} m < d_min = {sc.d_min_m:g} m (3)")
    pw = power_report(W_a, R_r, W_j)
    if pw["max_power_alice_w"] > sc.p_a_max_w * (1 + rel_tol):
        out.append(f"Alice power {pw['max_power_alice_w']:.6g} W > P_a^max = {sc.p_a_max_w:.6g} W")
    if "max_power_jack_w" in pw and pw["max_power_jack_w"] > sc.p_j_max_w * (1 + rel_tol):
        out.append(f"Jack power {pw['max_power_jack_w']:.6g} W > P_j^max = {sc.p_j_max_w:.6g} W")
    return out
