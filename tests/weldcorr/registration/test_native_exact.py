"""The ICP's faster code gives the same bits as the plain formulas it replaces.

Each rewritten piece (the kernels' weights and cost computed together, the Jacobian written in
place, the pairs gathered by index, their points and normals taken from the transformed set,
column sums by einsum, the step's length without ``np.linalg.norm``) is run beside a
straightforward reference (the formula as first written, kept here) on random data, and the
results must be equal bit for bit, not merely close.
"""

from __future__ import annotations

import numpy as np
import pytest

from weldcorr.config.registration import LocalConfig, SolverConfig
from weldcorr.neighbours import NearestIndex
from weldcorr.registration import kernels, native
from weldcorr.registration.geometry import (
    cross_rows,
    row_norms,
    skew,
    transform,
    twist_to_matrix,
)
from weldcorr.registration.native import _cost, _normal_equations, _residuals, cfg_cos

from .synthetic import CAMERA, bracket, scene_of, visible, yaw_about


def _same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("kind", ["tukey", "huber", "cauchy", "l2"])
def test_weights_and_cost_together_are_the_two_functions(kind):
    rng = np.random.default_rng(3)
    r = rng.normal(0.0, 0.01, 5000) * np.exp(rng.normal(0.0, 1.0, 5000))  # inside and beyond c
    r[:3] = (0.0, 0.005, -0.005)  # at the scale exactly
    w, total = kernels.weights_and_cost(kind, r, 0.005)
    assert _same(w, kernels.weights(kind, r, 0.005))
    assert total == kernels.cost(kind, r, 0.005) and isinstance(total, float)


def test_cross_rows_into_a_view_is_cross_rows():
    rng = np.random.default_rng(4)
    a, b = rng.normal(size=(700, 3)), rng.normal(size=(700, 3))
    J = np.full((700, 6), np.nan)
    cross_rows(a, b, out=J[:, :3])
    assert _same(np.ascontiguousarray(J[:, :3]), cross_rows(a, b))
    assert np.isnan(J[:, 3:]).all()  # the rest of the array untouched


def _normal_equations_reference(p, n, q, r_pl, e, kind, c, w_p2p):
    """The normal equations as first written (hstack, the weights computed here)."""
    w = kernels.weights(kind, r_pl, c)
    J = np.hstack([cross_rows(q, n), n])
    Jw = J * w[:, None]
    H = J.T @ Jw
    g = Jw.T @ r_pl
    if w_p2p > 0.0:
        wp = w_p2p * kernels.weights(kind, row_norms(e), c)
        pw = p * wp[:, None]
        sum_s = skew(pw.sum(axis=0))
        H[:3, :3] += np.eye(3) * float(np.einsum("ij,ij->", pw, p)) - pw.T @ p
        H[:3, 3:] += sum_s
        H[3:, :3] -= sum_s
        H[3:, 3:] += wp.sum() * np.eye(3)
        g[:3] += cross_rows(pw, e).sum(axis=0)
        g[3:] += (wp[:, None] * e).sum(axis=0)
    return H, g, int(np.count_nonzero(w))


@pytest.mark.parametrize("w_p2p", [0.0, 0.1])
@pytest.mark.parametrize("n_pairs", [7, 1000, 4321])
def test_normal_equations_match_the_reference(w_p2p, n_pairs):
    rng = np.random.default_rng(n_pairs)
    P = rng.normal(0.0, 0.05, (n_pairs, 3))
    N = rng.normal(size=(n_pairs, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    q = P + rng.normal(0.0, 0.003, (n_pairs, 3))
    T = twist_to_matrix(np.array([0.01, -0.02, 0.005, 0.001, 0.002, -0.003]))
    p, n, r, e = _residuals(P, N, q, T, w_p2p)
    H_ref, g_ref, used_ref = _normal_equations_reference(p, n, q, r, e, "tukey", 0.005, w_p2p)
    H, g, used = _normal_equations(p, n, q, r, e, "tukey", 0.005, w_p2p)
    assert _same(H, H_ref) and _same(g, g_ref) and used == used_ref
    # with the weights handed in, as the ICP's loop does
    w, base = kernels.weights_and_cost("tukey", r, 0.005)
    wp = None
    if w_p2p > 0.0:
        w_e, cost_e = kernels.weights_and_cost("tukey", row_norms(e), 0.005)
        wp, base = w_p2p * w_e, base + w_p2p * cost_e
    H2, g2, used2 = _normal_equations(p, n, q, r, e, "tukey", 0.005, w_p2p, w, wp)
    assert _same(H2, H_ref) and _same(g2, g_ref) and used2 == used_ref
    assert base == _cost("tukey", 0.005, r, e, w_p2p)


def _run_level_reference(model, tree, T, level, cfg, solver, QN=None, viewpoint=None):
    """``native._run_level`` as first written: pairs by boolean mask, cost after the step."""
    P, N = model
    Q = tree.data
    kind, c, w_p2p = solver.kernel, level.kernel_scale_m, cfg.point_to_point_weight
    lam = solver.lm_initial_lambda
    max_cos = max(0.0, float(np.cos(np.radians(cfg.fit_max_incidence_deg))))
    for it in range(1, level.max_iterations + 1):
        p = transform(T, P)
        d, idx = tree.query(p, distance_upper_bound=level.max_correspondence_m)
        ok = np.isfinite(d)
        n_now = N @ T[:3, :3].T if viewpoint is not None or QN is not None else None
        if viewpoint is not None:
            ray = viewpoint - p
            ok &= np.einsum("ij,ij->i", n_now, ray) > max_cos * row_norms(ray)
        if QN is not None:
            cos = np.abs(np.einsum("ij,ij->i", n_now, QN[np.minimum(idx, len(Q) - 1)]))
            ok &= cos >= cfg_cos(solver)
        if np.count_nonzero(ok) < 6:
            return T, it, False
        Pk, Nk, q = P[ok], N[ok], Q[idx[ok]]
        p, n, r_pl, e = _residuals(Pk, Nk, q, T, w_p2p)
        H, g, used = _normal_equations_reference(p, n, q, r_pl, e, kind, c, w_p2p)
        if used < 6:
            return T, it, False
        base = _cost(kind, c, r_pl, e, w_p2p)
        diag = np.diag(np.diag(H)) + 1e-12 * np.eye(6)
        for _ in range(10):
            try:
                delta = -np.linalg.solve(H + lam * diag, g)
            except np.linalg.LinAlgError:
                lam = max(lam * 10.0, 1e-6)
                continue
            T_new = twist_to_matrix(delta) @ T
            _, _, r_new, e_new = _residuals(Pk, Nk, q, T_new, w_p2p)
            if _cost(kind, c, r_new, e_new, w_p2p) <= base:
                lam = max(lam / 3.0, 1e-9)
                break
            lam = max(lam * 5.0, 1e-6)
        else:
            return T, it, True
        T = T_new
        if (np.linalg.norm(delta[3:]) < solver.translation_epsilon_m
                and np.linalg.norm(delta[:3]) < solver.rotation_epsilon_rad):
            return T, it, True
    return T, level.max_iterations, False


@pytest.fixture(scope="module")
def bracket_problem():
    mesh = bracket()
    P, N = visible(mesh, 3000, seed=11)
    centre = P.mean(axis=0)
    C = yaw_about(np.radians(4.0), centre, (0.006, -0.004, 0.001))
    Q = scene_of(mesh, C, seed=12, n=12000)
    return P - centre, N, Q - centre, CAMERA - centre


@pytest.mark.parametrize("level_index", [0, 1, 2])
@pytest.mark.parametrize("with_view", [False, True])
def test_run_level_matches_the_reference(bracket_problem, level_index, with_view):
    P0, N0, Q0, view = bracket_problem
    cfg, solver = LocalConfig(), SolverConfig()
    level = cfg.schedule[level_index]
    P, N = native.voxel_downsample(P0, level.voxel_m, N0)
    Q, _ = native.voxel_downsample(Q0, level.voxel_m)
    tree = NearestIndex(Q)
    QN = native.scene_normals(Q, solver.normal_radius_m) if level_index else None
    vp = view if with_view else None
    got = native._run_level((P, N), tree, np.eye(4), level, cfg, solver, QN, vp)
    ref = _run_level_reference((P, N), tree, np.eye(4), level, cfg, solver, QN, vp)
    assert got[0].tobytes() == ref[0].tobytes() and got[1:] == ref[1:]
    assert got[1] > 1  # the level iterated: the comparison covers the LM steps



def test_vector_norm_is_numpys_norm():
    from weldcorr.registration.geometry import vector_norm

    rng = np.random.default_rng(8)
    for v in rng.normal(0.0, 1.0, (2000, 3)) * np.exp(rng.normal(0.0, 8.0, (2000, 1))):
        assert vector_norm(v) == float(np.linalg.norm(v))
    for v in (np.zeros(3), np.array([3.0, 4.0]), np.float32([1.1, 2.2, 3.3]),
              np.arange(6.0).reshape(2, 3)):  # other dtypes and shapes: numpy's own
        assert vector_norm(v) == float(np.linalg.norm(v))


@pytest.mark.parametrize("n_rows", [7, 1000, 4321])
def test_column_sums_by_einsum_are_the_row_by_row_sums(n_rows):
    # _normal_equations sums (N, 3) columns with einsum; .sum(axis=0) adds the rows in order
    rng = np.random.default_rng(n_rows)
    x = rng.normal(size=(n_rows, 3)) * np.exp(rng.normal(0.0, 3.0, (n_rows, 3)))
    assert _same(np.einsum("ij->j", x), x.sum(axis=0))


def test_rows_of_a_transform_are_the_transform_of_the_rows():
    # _run_level takes the pairs' points and normals from the transformed set
    rng = np.random.default_rng(9)
    for _ in range(50):
        n = int(rng.integers(6, 20000))
        P = rng.normal(0.0, 0.1, (n, 3))
        T = twist_to_matrix(rng.normal(0.0, 0.3, 6))
        sel = np.flatnonzero(rng.random(n) < rng.random())
        assert _same(transform(T, P).take(sel, axis=0), transform(T, P.take(sel, axis=0)))
        assert _same((P @ T[:3, :3].T).take(sel, axis=0), P.take(sel, axis=0) @ T[:3, :3].T)


def test_rotation_from_vector_is_the_rodrigues_formula_as_written():
    from weldcorr.registration.geometry import rotation_from_vector

    rng = np.random.default_rng(10)
    for omega in list(rng.normal(0.0, 0.5, (500, 3))) + [np.zeros(3), np.full(3, 1e-14)]:
        theta = float(np.linalg.norm(omega))
        if theta < 1e-12:
            ref = np.eye(3) + skew(omega)
        else:
            k = skew(omega / theta)
            ref = np.eye(3) + np.sin(theta) * k + (1.0 - np.cos(theta)) * (k @ k)
        assert _same(rotation_from_vector(omega), ref)
