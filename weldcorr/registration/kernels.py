"""Robust kernels: cost rho(r) and IRLS weight w(r) = rho'(r) / r, for residuals r (metres)."""

from __future__ import annotations

import numpy as np


def weights(kind: str, r: np.ndarray, c: float) -> np.ndarray:
    """IRLS weights of residuals ``r`` for a kernel of scale ``c``."""
    a = np.abs(r)
    if kind == "tukey":
        return np.where(a < c, (1.0 - (a / c) ** 2) ** 2, 0.0)
    if kind == "huber":
        return np.where(a <= c, 1.0, c / np.maximum(a, 1e-300))
    if kind == "cauchy":
        return 1.0 / (1.0 + (a / c) ** 2)
    if kind == "l2":
        return np.ones_like(a)
    raise ValueError(f"unknown robust kernel {kind!r}")


def cost(kind: str, r: np.ndarray, c: float) -> float:
    """Total robust cost sum rho(r)."""
    a = np.abs(r)
    if kind == "tukey":
        rho = np.where(a < c, (c * c / 6.0) * (1.0 - (1.0 - (a / c) ** 2) ** 3), c * c / 6.0)
    elif kind == "huber":
        rho = np.where(a <= c, 0.5 * a * a, c * (a - 0.5 * c))
    elif kind == "cauchy":
        rho = 0.5 * c * c * np.log1p((a / c) ** 2)
    elif kind == "l2":
        rho = 0.5 * a * a
    else:
        raise ValueError(f"unknown robust kernel {kind!r}")
    return float(np.sum(rho))


def weights_and_cost(kind: str, r: np.ndarray, c: float) -> tuple[np.ndarray, float]:
    """``weights(kind, r, c)`` and ``cost(kind, r, c)`` together, bit for bit: Tukey's share
    their 1 - (r/c)^2; the other kernels are computed as the two functions do."""
    if kind != "tukey":
        return weights(kind, r, c), cost(kind, r, c)
    a = np.abs(r)
    inside = a < c
    t = 1.0 - (a / c) ** 2
    w = np.where(inside, t ** 2, 0.0)
    rho = np.where(inside, (c * c / 6.0) * (1.0 - t ** 3), c * c / 6.0)
    return w, float(np.sum(rho))
