"""Unit conversions (pure functions, scalars or numpy arrays).

dBm -> W is 10**((x - 30)/10); dB -> ratio is 10**(x/10).
"""

from __future__ import annotations

import numpy as np

__all__ = ["dbm_to_w", "w_to_dbm", "db_to_ratio", "ratio_to_db"]


def dbm_to_w(x_dbm):
    """Power in dBm -> watts."""
    return 10.0 ** ((np.asarray(x_dbm, dtype=float) - 30.0) / 10.0)


def w_to_dbm(p_w):
    """Power in watts -> dBm (-inf for 0 W)."""
    with np.errstate(divide="ignore"):
        return 10.0 * np.log10(np.asarray(p_w, dtype=float)) + 30.0


def db_to_ratio(x_db):
    """Level in dB -> linear ratio."""
    return 10.0 ** (np.asarray(x_db, dtype=float) / 10.0)


def ratio_to_db(r):
    """Linear ratio -> dB (-inf for 0)."""
    with np.errstate(divide="ignore"):
        return 10.0 * np.log10(np.asarray(r, dtype=float))
