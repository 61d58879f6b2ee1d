"""KUKA X Y Z A B C <-> matrix: check values of the protocol notes, round trips, gimbal lock."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from weldcorr.kuka import KukaPose, kuka_from_matrix, matrix_from_kuka

CHECK_R = np.array([
    [0.813797681, -0.440969611, 0.378522306],
    [0.469846310, 0.882564119, 0.018028311],
    [-0.342020143, 0.163175911, 0.925416578],
])


def _R(axis: str, deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return {
        "x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


def test_check_value_a30_b20_c10():
    T = matrix_from_kuka(0, 0, 0, 30, 20, 10)
    np.testing.assert_allclose(T[:3, :3], CHECK_R, atol=1e-9)
    pose = kuka_from_matrix(T)
    assert (pose.a_deg, pose.b_deg, pose.c_deg) == pytest.approx((30, 20, 10), abs=1e-9)


def test_rotation_is_intrinsic_zyx_product():
    T = matrix_from_kuka(0, 0, 0, -70, 35, 120)
    np.testing.assert_allclose(T[:3, :3], _R("z", -70) @ _R("y", 35) @ _R("x", 120), atol=1e-12)


def test_translation_in_mm_becomes_metres_and_back():
    T = matrix_from_kuka(100.0, -2.5, 0.25, 0, 0, 0)
    np.testing.assert_allclose(T[:3, 3], [0.1, -0.0025, 0.00025])
    assert kuka_from_matrix(T).as_dict() == pytest.approx(
        {"x": 100.0, "y": -2.5, "z": 0.25, "a": 0.0, "b": 0.0, "c": 0.0})


def test_frame_composition_matches_krl_geometric_operator():
    # {X 100, A 90} : {X 10} = {X 100, Y 10, A 90}; {X 10} : {X 100, A 90} = {X 110, A 90}
    a = matrix_from_kuka(100, 0, 0, 90, 0, 0)
    b = matrix_from_kuka(10, 0, 0, 0, 0, 0)
    ab = kuka_from_matrix(a @ b)
    assert (ab.x_mm, ab.y_mm, ab.z_mm, ab.a_deg) == pytest.approx((100, 10, 0, 90), abs=1e-9)
    ba = kuka_from_matrix(b @ a)
    assert (ba.x_mm, ba.y_mm, ba.a_deg) == pytest.approx((110, 0, 90), abs=1e-9)


def test_as_dict_keys_and_frozen():
    pose = KukaPose(1, 2, 3, 4, 5, 6)
    assert list(pose.as_dict()) == ["x", "y", "z", "a", "b", "c"]
    with pytest.raises(AttributeError):
        pose.x_mm = 0  # type: ignore[misc]


@pytest.mark.parametrize("b", [90.0, -90.0])
@pytest.mark.parametrize(("a", "c"), [(30.0, 10.0), (-120.0, 45.0), (0.0, -170.0)])
def test_gimbal_lock_reports_c_zero_and_same_rotation(a, b, c):
    T = matrix_from_kuka(5, 6, 7, a, b, c)
    pose = kuka_from_matrix(T)
    assert pose.b_deg == pytest.approx(b, abs=1e-9)
    assert pose.c_deg == 0.0
    # only A - C (B = +90) or A + C (B = -90) is defined
    expected_a = a - c if b > 0 else a + c
    assert math.remainder(pose.a_deg - expected_a, 360.0) == pytest.approx(0.0, abs=1e-7)
    back = matrix_from_kuka(pose.x_mm, pose.y_mm, pose.z_mm, pose.a_deg, pose.b_deg, pose.c_deg)
    np.testing.assert_allclose(back, T, atol=1e-9)


def test_rejects_non_finite_and_bad_shapes():
    with pytest.raises(ValueError):
        matrix_from_kuka(float("nan"), 0, 0, 0, 0, 0)
    with pytest.raises(ValueError):
        kuka_from_matrix(np.eye(3))
    bad = np.eye(4)
    bad[0, 3] = np.inf
    with pytest.raises(ValueError):
        kuka_from_matrix(bad)


angles = st.floats(-179.999, 179.999, allow_nan=False)
lengths = st.floats(-5000, 5000, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(lengths, lengths, lengths, angles, st.floats(-89.9, 89.9), angles)
def test_round_trip_pose_matrix_pose(x, y, z, a, b, c):
    pose = kuka_from_matrix(matrix_from_kuka(x, y, z, a, b, c))
    assert (pose.x_mm, pose.y_mm, pose.z_mm) == pytest.approx((x, y, z), abs=1e-9)
    assert (pose.a_deg, pose.b_deg, pose.c_deg) == pytest.approx((a, b, c), abs=1e-6)


@settings(max_examples=300, deadline=None)
@given(angles, st.floats(-90.0, 90.0), angles)
def test_round_trip_matrix_pose_matrix_everywhere_incl_near_lock(a, b, c):
    # near B = +-90 the angle triple is not unique: compare rotation matrices instead
    T = matrix_from_kuka(1, 2, 3, a, b, c)
    p = kuka_from_matrix(T)
    back = matrix_from_kuka(p.x_mm, p.y_mm, p.z_mm, p.a_deg, p.b_deg, p.c_deg)
    np.testing.assert_allclose(back, T, atol=1e-7)
    assert -90.0 <= p.b_deg <= 90.0
    assert -180.0 <= p.a_deg <= 180.0 and -180.0 <= p.c_deg <= 180.0
