"""Robust kernels: weights and costs agree (w = rho'(r) / r) and reject far residuals."""

from __future__ import annotations

import numpy as np
import pytest

from weldcorr.registration import kernels


@pytest.mark.parametrize("kind", ["tukey", "huber", "cauchy", "l2"])
def test_weight_is_derivative_of_cost_over_residual(kind):
    c = 0.01
    for r in (0.001, 0.004, 0.009, 0.03):
        h = 1e-7
        slope = (kernels.cost(kind, np.array([r + h]), c)
                 - kernels.cost(kind, np.array([r - h]), c)) / (2 * h)
        assert kernels.weights(kind, np.array([r]), c)[0] == pytest.approx(slope / r, rel=1e-4,
                                                                          abs=1e-9)


def test_tukey_ignores_residuals_beyond_its_scale():
    w = kernels.weights("tukey", np.array([0.0, 0.02, -0.02]), 0.01)
    assert w.tolist() == [1.0, 0.0, 0.0]


def test_unknown_kernel_is_refused():
    with pytest.raises(ValueError, match="unknown"):
        kernels.weights("gauss", np.zeros(3), 1.0)
