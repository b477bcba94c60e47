"""Secrecy rates of candidate designs, straight from the model's functions.

:func:`planner.model.evaluate_slots` also computes the K sensing gains of every slot;
the optimiser's accept/reject tests only need the rates, so these helpers call the same
model functions (channel (7), sinr (14)-(15), secrecy_rate (16)-(17)) without the gains.
tests/test_optim_gradients.py checks them against ``evaluate_slots``.
"""

from __future__ import annotations

import numpy as np

from ..model import channel, eve_sinr, secrecy_rate, sinr

__all__ = ["slot_sinrs", "secrecy_rates", "raw_secrecy_rate", "asr"]


def slot_sinrs(sc, alice_m, jack_m, W_a, W_j, R_r=None):
    """(gamma_b, gamma_e) per slot for positions (n, 2) and covariances (n, M, M) in watts."""
    M, s, beta = sc.antennas, sc.spacing_wavelengths, sc.beta
    h_ab = channel(alice_m, sc.h_a_m, sc.bob_m, M, s, beta, axis=sc.alice_axis)
    h_jb = channel(jack_m, sc.h_j_m, sc.bob_m, M, s, beta, axis=sc.jack_axis)
    g_b = sinr(h_ab, W_a, sc.noise_bob_w, h_jb, W_j, sc.phi_jb, R_r, sc.phi_rb)
    return g_b, eve_sinr(sc, alice_m, W_a, R_r, jack_m, W_j)  # the strongest sampled Eve when robust


def secrecy_rates(sc, alice_m, jack_m, W_a, W_j, R_r=None) -> np.ndarray:
    """[log2(1 + gamma_b) - log2(1 + gamma_e)]^+ per slot, bps/Hz."""
    return secrecy_rate(*slot_sinrs(sc, alice_m, jack_m, W_a, W_j, R_r))


def raw_secrecy_rate(sc, alice_m, jack_m, W_a, W_j, R_r=None) -> np.ndarray:
    """log2(1 + gamma_b) - log2(1 + gamma_e) per slot, without [.]^+ (what SCA linearises)."""
    g_b, g_e = slot_sinrs(sc, alice_m, jack_m, W_a, W_j, R_r)
    return np.log2(1.0 + g_b) - np.log2(1.0 + g_e)


def asr(sc, alice_m, jack_m, W_a, W_j, R_r=None) -> float:
    """Mean secrecy rate over the given slots (the ASR when they are all N slots)."""
    return float(np.mean(secrecy_rates(sc, alice_m, jack_m, W_a, W_j, R_r)))
