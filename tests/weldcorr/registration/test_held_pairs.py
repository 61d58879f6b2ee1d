"""The absolute floor on a held direction (``rays.min_held_pairs``): a direction held by k pairs'
worth among many counts as held for k >= N and not for k < N, whatever the relative
``min_information`` says."""

from __future__ import annotations

import numpy as np
import pytest

from weldcorr.config.registration import RaysConfig
from weldcorr.registration.geometry import radius_of_gyration
from weldcorr.registration.surface import held_projector, without_weak

PAIRS = 10_000
MIN_INFORMATION = 0.0003  # relative: 3 pairs' worth of 10,000


def _case(k: float, weak_axis: int = 3):
    """H (unscaled twist coordinates) of PAIRS unit-weight pairs whose information, with
    rotations scaled by the points' radius of gyration, is PAIRS per unit along five axes and k
    along ``weak_axis``; and the paired points."""
    P = np.random.default_rng(7).uniform(-0.1, 0.1, (PAIRS, 3))
    rg = radius_of_gyration(P)
    D_inv = np.diag([rg] * 3 + [1.0] * 3)
    lam = np.full(6, float(PAIRS))
    lam[weak_axis] = k
    return D_inv @ np.diag(lam) @ D_inv, P


def _held(k: float, n: float, axis: int = 3) -> bool:
    H, P = _case(k, axis)
    proj = held_projector(H, P, PAIRS, MIN_INFORMATION, n, PAIRS)
    e = np.eye(6)[axis]
    others = np.delete(np.eye(6), axis, axis=0)
    assert np.allclose(proj @ others.T, others.T)  # the well held directions stay held
    return bool(np.allclose(proj @ e, e))


@pytest.mark.parametrize("n", [10.0, 20.0, 30.0])
@pytest.mark.parametrize("axis", [1, 3])
def test_a_direction_is_held_from_n_pairs_worth(n, axis):
    assert _held(n, n, axis)
    assert _held(n + 5, n, axis)
    assert not _held(n - 1, n, axis)
    assert not _held(0.5 * n, n, axis)


def test_without_the_floor_the_relative_threshold_alone_decides():
    assert _held(6.0, 0.0)  # 6 pairs' worth pass 0.0003 of 10,000 (3)
    assert not _held(2.0, 0.0)
    assert not _held(2.0, 30.0)  # the floor only adds to the relative test


def test_the_pairs_count_defaults_to_the_points():
    H, P = _case(19.0)
    assert np.allclose(held_projector(H, P, PAIRS, MIN_INFORMATION, 20.0)[:, 3], 0.0)
    assert np.allclose(held_projector(H, P, PAIRS, MIN_INFORMATION, 19.0)[:, 3], np.eye(6)[3])


def test_the_step_gets_nothing_along_a_direction_below_the_floor():
    H, P = _case(15.0)
    g = np.ones(6)
    H2, g2 = without_weak(H, g, P, PAIRS, MIN_INFORMATION, 20.0, PAIRS)
    step = -np.linalg.solve(H2, g2)
    assert step[3] == pytest.approx(0.0, abs=1e-12)
    assert np.all(np.abs(np.delete(step, 3)) > 0)
    _, g_kept = without_weak(H, g, P, PAIRS, MIN_INFORMATION, 15.0, PAIRS)
    assert g_kept[3] == pytest.approx(1.0)


def test_the_floor_is_a_rays_setting():
    assert RaysConfig().min_held_pairs >= 0.0
    assert RaysConfig(min_held_pairs=20).min_held_pairs == 20.0
    with pytest.raises(ValueError):
        RaysConfig(min_held_pairs=-1)
