"""Unit conversions used across the project: dBm <-> W and power ratios in dB."""
from __future__ import annotations

import numpy as np

# Floor for logarithms of non-positive powers (a switched-off beam has gain 0 W).
_TINY = 1e-300


def dbm_to_w(dbm):
    """Power in W of a level in dBm (scalar or array)."""
    return 1e-3 * 10.0 ** (np.asarray(dbm, float) / 10.0) if np.ndim(dbm) else 1e-3 * 10.0 ** (float(dbm) / 10.0)


def w_to_dbm(w):
    """Level in dBm of a power in W (non-positive powers map to a very low level, not -inf)."""
    return 10.0 * np.log10(np.maximum(np.asarray(w, float), _TINY) * 1e3)


def db_to_linear(db):
    """Power ratio of a level in dB."""
    return 10.0 ** (np.asarray(db, float) / 10.0) if np.ndim(db) else 10.0 ** (float(db) / 10.0)


def ratio_db(num, den):
    """10 log10(num / den) with non-positive values floored (margins of a gain over a threshold)."""
    return 10.0 * np.log10(np.maximum(np.asarray(num, float), _TINY) / np.maximum(np.asarray(den, float), _TINY))
