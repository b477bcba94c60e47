"""Real embedding of the complex SDR variables, and the normalised channels.

A Hermitian ``W = X + jY`` (M x M) is PSD iff ``[[X, -Y], [Y, X]]`` is.  The SDR
problems therefore carry one real PSD variable ``S`` (2M x 2M) per slot and read
``W`` from it as ``X = (S11 + S22) / 2``, ``Y = (S21 - S12) / 2``; any PSD ``S`` gives
a PSD ``W`` this way.  A linear functional ``Re tr(H W)`` of a Hermitian ``H`` is then
``sum(C * S)`` with ``C = [[Hr, -Hi], [Hi, Hr]] / 2`` (:func:`embed`), so every
per-slot coefficient is one row of an ``(n, 4 M^2)`` cvxpy Parameter, set with one
numpy assignment for all slots.

Normalised units (DESIGN "Units"): Alice's covariances are divided by P_a^max and
Jack's by P_j^max (so the power budgets read ``tr W <= 1``); the channel towards a
node is scaled by ``sqrt(P / sigma_q^2)`` (so the noise is 1); the sensing vectors by
``sqrt(P / (Gamma d^2))`` (so the sensing constraint reads ``>= 1``).  Raw gains near
1e-11 W would make Clarabel report "inaccurate"; these are between about 1e-2 and 1e5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..model import channel, distance_m, steering_vector

__all__ = ["embed", "embed_outer", "hermitian_from_embedding", "NormalisedSlots", "normalised_slots",
           "FreeEmbedding"]


def embed(H: np.ndarray) -> np.ndarray:
    """(n, M, M) Hermitian -> (n, 4 M^2) rows C with ``sum(C * S) = Re tr(H W)``."""
    H = np.asarray(H)
    Hr, Hi = H.real, H.imag
    top = np.concatenate([Hr, -Hi], axis=-1)
    bot = np.concatenate([Hi, Hr], axis=-1)
    C = 0.5 * np.concatenate([top, bot], axis=-2)
    return C.reshape(C.shape[:-2] + (-1,))


def embed_outer(g: np.ndarray) -> np.ndarray:
    """Rows for the rank-one ``H = g g^H`` of each slot, so ``sum(C * S) = g^H W g``."""
    g = np.asarray(g)
    return embed(g[..., :, None] * np.conj(g[..., None, :]))


def hermitian_from_embedding(S: np.ndarray) -> np.ndarray:
    """(n, 2M, 2M) real PSD blocks -> (n, M, M) Hermitian PSD ``W``."""
    S = np.asarray(S, dtype=float)
    m = S.shape[-1] // 2
    X = 0.5 * (S[..., :m, :m] + S[..., m:, m:])
    Y = 0.5 * (S[..., m:, :m] - S[..., :m, m:])
    W = X + 1j * Y
    return 0.5 * (W + np.conj(np.swapaxes(W, -1, -2)))


@dataclass(frozen=True)
class NormalisedSlots:
    """Normalised channels of a set of slots (arrays with a leading slot axis).

    ``g_ab`` etc.: (n, M) channels from Alice/Jack to Bob/Eve, scaled so that the noise
    is 1 and the UAV's power budget is 1.  ``s_a``/``s_j``: (n, Kc, M) sensing vectors
    of the constrained targets, scaled so that zeta / Gamma = sum s^H W s (empty Kc = 0
    outside SCS slots).
    """

    g_ab: np.ndarray
    g_ae: np.ndarray
    g_jb: np.ndarray
    g_je: np.ndarray
    phi_jb: float
    phi_je: float
    phi_rb: float
    phi_re: float
    s_a: np.ndarray
    s_j: np.ndarray
    # robust Eve (Scenario.robust_eve): the channels to every sampled Eve position, (n, S, M);
    # None for the paper's single known Eve (then only g_ae / g_je, at ground.eve_m, exist)
    g_ae_s: np.ndarray | None = None
    g_je_s: np.ndarray | None = None

    @property
    def n(self) -> int:
        return self.g_ab.shape[0]

    @property
    def robust(self) -> bool:
        return self.g_ae_s is not None


def normalised_slots(sc, alice_m, jack_m, targets=None) -> NormalisedSlots:
    """Channels (7) of slots at Alice/Jack positions (n, 2), in the normalised units above.

    ``targets``: (n,) target index per slot for the sensing vectors (``sc.sensing_constraint
    == "all"`` puts every target in each slot); None for SC slots.  With a robust Eve
    (:attr:`Scenario.robust_eve`) also the channels ``g_ae_s``/``g_je_s`` to every sample point of
    ``sc.eve_samples_m`` (``g_ae``/``g_je`` stay the nominal ``ground.eve_m``).
    """
    M, s, beta = sc.antennas, sc.spacing_wavelengths, sc.beta
    alice_m = np.asarray(alice_m, dtype=float)
    jack_m = np.asarray(jack_m, dtype=float)
    ka = np.sqrt(sc.p_a_max_w / np.array([sc.noise_bob_w, sc.noise_eve_w]))
    kj = np.sqrt(sc.p_j_max_w / np.array([sc.noise_bob_w, sc.noise_eve_w]))
    g_ab = channel(alice_m, sc.h_a_m, sc.bob_m, M, s, beta, axis=sc.alice_axis) * ka[0]
    g_ae = channel(alice_m, sc.h_a_m, sc.eve_m, M, s, beta, axis=sc.alice_axis) * ka[1]
    g_jb = channel(jack_m, sc.h_j_m, sc.bob_m, M, s, beta, axis=sc.jack_axis) * kj[0]
    g_je = channel(jack_m, sc.h_j_m, sc.eve_m, M, s, beta, axis=sc.jack_axis) * kj[1]
    n = len(alice_m)
    if targets is None:
        s_a = s_j = np.zeros((n, 0, M), dtype=complex)
    else:
        t = np.asarray(targets, dtype=int)
        ks = np.tile(np.arange(sc.n_targets), (n, 1)) if sc.sensing_constraint == "all" else t[:, None]
        g = sc.targets_m[ks]  # (n, Kc, 2)
        ua, uj = alice_m[:, None, :], jack_m[:, None, :]
        s_a = steering_vector(ua, sc.h_a_m, g, M, s, axis=sc.alice_axis) * np.sqrt(
            sc.p_a_max_w / (sc.gamma_w * distance_m(ua, sc.h_a_m, g) ** 2))[..., None]
        s_j = steering_vector(uj, sc.h_j_m, g, M, s, axis=sc.jack_axis) * np.sqrt(
            sc.p_j_max_w / (sc.gamma_w * distance_m(uj, sc.h_j_m, g) ** 2))[..., None]
    if not sc.robust_eve:
        return NormalisedSlots(g_ab, g_ae, g_jb, g_je, sc.phi_jb, sc.phi_je, sc.phi_rb, sc.phi_re, s_a, s_j)
    pts = sc.eve_samples_m  # (S, 2): the planners' Eve positions (planner.eve_region)
    g_ae_s = channel(alice_m[:, None, :], sc.h_a_m, pts, M, s, beta, axis=sc.alice_axis) * ka[1]
    g_je_s = channel(jack_m[:, None, :], sc.h_j_m, pts, M, s, beta, axis=sc.jack_axis) * kj[1]
    return NormalisedSlots(g_ab, g_ae, g_jb, g_je, sc.phi_jb, sc.phi_je, sc.phi_rb, sc.phi_re, s_a, s_j,
                           g_ae_s, g_je_s)


# --- Clarabel's coordinates for the direct formulation (planner.optim.beamforming) -------------------
# A real symmetric n x n S is the vector svec(S): its upper triangle by columns, off-diagonal entries
# times sqrt2 (Clarabel's PSDTriangleConeT layout), so <C, S> = svec(C) . svec(S).


@lru_cache(maxsize=None)
def _svec_index(n: int):
    """Rows, columns and scale of Clarabel's svec of an n x n symmetric matrix (upper triangle by columns)."""
    rows, cols = np.triu_indices(n)  # row-major upper triangle ...
    order = np.lexsort((rows, cols))  # ... re-ordered by columns
    rows, cols = rows[order], cols[order]
    return rows, cols, np.where(rows == cols, 1.0, math.sqrt(2))


def _svec(S: np.ndarray) -> np.ndarray:
    rows, cols, scale = _svec_index(S.shape[-1])
    return S[..., rows, cols] * scale


def _smat(x: np.ndarray, n: int) -> np.ndarray:
    """Inverse of :func:`_svec`: (..., n (n + 1) / 2) -> (..., n, n) symmetric."""
    rows, cols, scale = _svec_index(n)
    v = x / scale
    S = np.zeros(x.shape[:-1] + (n, n))
    S[..., rows, cols] = v
    S[..., cols, rows] = v
    return S


def _real_block(H: np.ndarray) -> np.ndarray:
    """0.5 [[Hr, -Hi], [Hi, Hr]] of (..., r, r) Hermitian H: <this, S> = Re tr(H W) for W read from S."""
    Hr, Hi = H.real, H.imag
    return 0.5 * np.concatenate([np.concatenate([Hr, -Hi], -1), np.concatenate([Hi, Hr], -1)], -2)


class FreeEmbedding:
    """Coordinates of the cvxpy formulation: a free real PSD S (2r x 2r, Clarabel svec) per
    covariance, W read from it by :func:`hermitian_from_embedding` (any PSD S gives a PSD W)."""

    @staticmethod
    def size(r: int) -> int:
        return r * (2 * r + 1)

    @staticmethod
    def coef(H: np.ndarray) -> np.ndarray:
        return _svec(_real_block(np.asarray(H)))

    @staticmethod
    def psd_rows(r: int) -> np.ndarray:
        return np.eye(r * (2 * r + 1))

    @staticmethod
    def herm(x: np.ndarray, r: int) -> np.ndarray:
        return hermitian_from_embedding(_smat(np.asarray(x, float), 2 * r))
