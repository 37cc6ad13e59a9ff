"""Straightforward numpy implementation of the Prandtl–Ishlinskii models.

This is the executable specification that the Rust core is tested against and
the baseline of `bench/bench_pi.py`: a Python loop over samples, vectorised over
operators only.  It does no input validation (the model classes do that).
All formulas are those of `docs/force.md`.
"""

from __future__ import annotations

import numpy as np


def play_outputs(x, thresholds, initial_state=None):
    """Outputs of play operators, shape ``(len(x), len(thresholds))``.

    Parameters
    ----------
    x : array_like, shape (n,)
        Input samples.
    thresholds : array_like, shape (m,)
        Play thresholds ``r_i >= 0``.
    initial_state : array_like, shape (m,), optional
        Operator outputs before the first sample (zeros by default).

    Returns
    -------
    numpy.ndarray, shape (n, m)
        ``z[k, i] = max(x[k] - r[i], min(x[k] + r[i], z[k-1, i]))``.
    """
    x = np.asarray(x, dtype=float)
    r = np.asarray(thresholds, dtype=float)
    z = np.zeros_like(r) if initial_state is None else np.array(initial_state, dtype=float)
    out = np.empty((x.size, r.size))
    for k, xk in enumerate(x):
        z = np.maximum(xk - r, np.minimum(xk + r, z))
        out[k] = z
    return out


def pi_apply(x, thresholds, weights, initial_state=None, offset=0.0):
    """Prandtl–Ishlinskii output ``y = offset + sum_i w_i play_{r_i}(x)``.

    Returns
    -------
    y : numpy.ndarray, shape (n,)
    final_state : numpy.ndarray, shape (m,)
        Operator outputs after the last sample.
    """
    x = np.asarray(x, dtype=float)
    r = np.asarray(thresholds, dtype=float)
    w = np.asarray(weights, dtype=float)
    z = np.zeros_like(r) if initial_state is None else np.array(initial_state, dtype=float)
    y = np.empty(x.size)
    for k, xk in enumerate(x):
        z = np.maximum(xk - r, np.minimum(xk + r, z))
        y[k] = offset + w @ z
    return y, z


def pi_inverse_parameters(thresholds, weights):
    """Thresholds and weights of the inverse PI model.

    ``r'_i = sum_{j<=i} w_j (r_i - r_j)``, ``w'_0 = 1/w_0``,
    ``w'_i = -w_i / (W_i W_{i-1})`` with ``W_i = w_0 + ... + w_i``.
    """
    r = np.asarray(thresholds, dtype=float)
    w = np.asarray(weights, dtype=float)
    big_w = np.cumsum(w)
    r_inv = np.array([np.sum(w[: i + 1] * (r[i] - r[: i + 1])) for i in range(r.size)])
    w_inv = np.empty_like(w)
    w_inv[0] = 1.0 / w[0]
    w_inv[1:] = -w[1:] / (big_w[1:] * big_w[:-1])
    return r_inv, w_inv


def pi_inverse_state(weights, state, offset=0.0):
    """Initial state of the inverse consistent with the forward state ``z``.

    ``z'_k = y_prev + sum_{j<=k} w_j (z_k - z_j)`` with
    ``y_prev = offset + sum_i w_i z_i``.
    """
    w = np.asarray(weights, dtype=float)
    z = np.asarray(state, dtype=float)
    y_prev = offset + w @ z
    return y_prev + np.cumsum(w) * z - np.cumsum(w * z)


def pi_inverse_offset(weights, offset):
    """Offset of the inverse model, ``-offset / sum(w)``."""
    return -offset / float(np.sum(weights))


def deadzones_apply(u, thresholds, weights):
    """Memoryless dead-zone superposition ``sum_j g_j s_{d_j}(u)``."""
    u = np.asarray(u, dtype=float)
    y = np.zeros_like(u)
    for d, g in zip(thresholds, weights):
        if d > 0:
            y += g * np.maximum(u - d, 0.0)
        elif d < 0:
            y += g * np.minimum(u - d, 0.0)
        else:
            y += g * u
    return y


def deadzones_inverse(thresholds, weights):
    """Parameters of the inverse dead-zone superposition (same thresholds order)."""
    d = np.asarray(thresholds, dtype=float)
    g = np.asarray(weights, dtype=float)
    zero = int(np.flatnonzero(d == 0.0)[0])
    d_inv = np.asarray(deadzones_apply(d, d, g), dtype=float)
    g_inv = np.empty_like(g)
    g_inv[zero] = 1.0 / g[zero]
    for side in (range(zero + 1, d.size), range(zero - 1, -1, -1)):
        total = g[zero]
        for i in side:
            new = total + g[i]
            g_inv[i] = 1.0 / new - 1.0 / total
            total = new
    return d_inv, g_inv
