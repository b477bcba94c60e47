"""Gradient of the per-slot secrecy rate with respect to the UAV positions (beams fixed).

This is the linearisation of the trajectory subproblems: alpha and rho of (35)-(37)
for Alice and (45)-(47) for Jack.  With q_mq = a_mq^H W_m a_mq (the beampattern of
(36)), g_mq = q_mq / d_mq^2, S_q = beta g_aq and I_q = sigma_q^2 + phi_jq beta g_jq,

    R = log2(1 + S_b / I_b) - log2(1 + S_e / I_e)                                (33)
    dR/du_a = beta / ln2 [ dg_ab/du_a / (I_b + S_b) - dg_ae/du_a / (I_e + S_e) ]
    dR/du_j = beta / ln2 [ phi_jb dg_jb/du_j (1/(I_b + S_b) - 1/I_b)
                           - phi_je dg_je/du_j (1/(I_e + S_e) - 1/I_e) ]
    dq/du   = dq/dcos(theta) * dcos(theta)/du,  cos(theta) = H / d                   (9)
    dq/dcos = -4 pi (d/lambda) Im(a^H W D a),  D = diag(0..M-1)     (gamma of (38), up to the chain rule)
    dcos/du = -H (u - v) / d^3,  d(1/d^2)/du = -2 (u - v) / d^4

With an oriented array (``radio.array_model: ula3d``, beyond the paper) cos(theta) = (v - p) . x / d
for the unit axis x, p = (u, H), v = (v, 0), and

    dcos/du = -x_h / d - cos(theta) (u - v) / d^2     (x_h: the horizontal part of x)

which is -H (u - v) / d^3 again for the vertical x = (0, 0, -1).

which is the paper's (37) with the factor 2 of d(d^2)/du = 2 (u - v) that the printed
(37) leaves out of its distance terms (the finite-difference test in
tests/test_optim_gradients.py checks this form against the model).
"""

from __future__ import annotations

import math

import numpy as np

from ..model import channel, cos_theta, distance_m, sinr, steering_vector

__all__ = ["gain_and_gradient", "rate_and_gradients", "worst_sample_m"]


def worst_sample_m(sc, alice_m, jack_m, W_a, W_j) -> np.ndarray:
    """(n, 2) per slot, the sampled Eve position (``sc.eve_samples_m``) that leaks most for beams W (watts)."""
    M, s, beta = sc.antennas, sc.spacing_wavelengths, sc.beta
    pts = sc.eve_samples_m
    h_ae = channel(np.asarray(alice_m, float)[:, None, :], sc.h_a_m, pts, M, s, beta, axis=sc.alice_axis)  # (n, S, M)
    if jack_m is None or W_j is None:  # no Jack: Alice's leakage alone
        g = sinr(h_ae, W_a[:, None], sc.noise_eve_w)
        return pts[np.argmax(g, axis=1)]
    h_je = channel(np.asarray(jack_m, float)[:, None, :], sc.h_j_m, pts, M, s, beta, axis=sc.jack_axis)
    g = sinr(h_ae, W_a[:, None], sc.noise_eve_w, h_je, W_j[:, None], sc.phi_je)
    return pts[np.argmax(g, axis=1)]


def gain_and_gradient(u_m, h_m, node_m, W, antennas, spacing_wavelengths, axis=None):
    """g = a^H W a / d^2 (path loss without beta) and dg/du, shapes (n,) and (n, 2); ``axis``: the
    oriented array's (:func:`planner.model.cos_theta`; None: the paper's cos(theta) = H / d)."""
    u = np.asarray(u_m, dtype=float)
    off = u - np.asarray(node_m, dtype=float)
    d = distance_m(u, h_m, node_m)
    a = steering_vector(u, h_m, node_m, antennas, spacing_wavelengths, axis)
    Da = a * np.arange(antennas)
    q = np.real(np.einsum("ni,nij,nj->n", np.conj(a), W, a))
    dq_dc = -4.0 * math.pi * spacing_wavelengths * np.imag(np.einsum("ni,nij,nj->n", np.conj(a), W, Da))
    if axis is None:
        dc_du = -float(h_m) * off / d[:, None] ** 3
    else:  # cos = (v - p) . x / d: dcos/du = -x_h / d - cos (u - v) / d^2 (x_h: the axis' horizontal part)
        c = cos_theta(u, h_m, node_m, axis)
        dc_du = -np.asarray(axis, dtype=float)[:2] / d[:, None] - (c / d**2)[:, None] * off
    grad = (dq_dc / d**2)[:, None] * dc_du - 2.0 * (q / d**4)[:, None] * off
    return q / d**2, grad


def rate_and_gradients(sc, alice_m, jack_m, W_a, W_j):
    """Per-slot R (no [.]^+), dR/du_a and dR/du_j at positions (n, 2) for fixed beams W (n, M, M).

    With a robust Eve (:attr:`Scenario.robust_eve`) R is the sampled worst case (the model's) and the
    gradient is taken at each slot's worst sample point (:func:`worst_sample_m`): the gradient of the
    max where that sample is the unique maximiser (envelope theorem), a supergradient-like direction
    elsewhere; the trajectory blocks' accept test on the model's rate guards every step."""
    M, s, beta = sc.antennas, sc.spacing_wavelengths, sc.beta
    eve = worst_sample_m(sc, alice_m, jack_m, W_a, W_j) if sc.robust_eve else sc.eve_m
    g_ab, dg_ab = gain_and_gradient(alice_m, sc.h_a_m, sc.bob_m, W_a, M, s, sc.alice_axis)
    g_ae, dg_ae = gain_and_gradient(alice_m, sc.h_a_m, eve, W_a, M, s, sc.alice_axis)
    g_jb, dg_jb = gain_and_gradient(jack_m, sc.h_j_m, sc.bob_m, W_j, M, s, sc.jack_axis)
    g_je, dg_je = gain_and_gradient(jack_m, sc.h_j_m, eve, W_j, M, s, sc.jack_axis)
    S_b, S_e = beta * g_ab, beta * g_ae
    I_b = sc.noise_bob_w + sc.phi_jb * beta * g_jb
    I_e = sc.noise_eve_w + sc.phi_je * beta * g_je
    rate = (np.log(1 + S_b / I_b) - np.log(1 + S_e / I_e)) / math.log(2)
    k = beta / math.log(2)
    grad_a = k * (dg_ab / (I_b + S_b)[:, None] - dg_ae / (I_e + S_e)[:, None])
    grad_j = k * (sc.phi_jb * dg_jb * (1 / (I_b + S_b) - 1 / I_b)[:, None]
                  - sc.phi_je * dg_je * (1 / (I_e + S_e) - 1 / I_e)[:, None])
    return rate, grad_a, grad_j
