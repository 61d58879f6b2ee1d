"""cad.placement: the Cramér-Rao bound of a part's pose from a simulated camera's pixels."""

from __future__ import annotations

import math

import numpy as np
import trimesh

from cad.camera import Intrinsics, NoiseModel, look_at
from cad.placement import PoseInformation, pose_information
from weldcorr.registration.uncertainty import from_covariance

K = Intrinsics(160, 120, 114.2, 114.2, 79.5, 59.5, 0.5, 4.5)


def _vertex_sd_mm(info: PoseInformation, vertices: np.ndarray) -> float:
    """The worst vertex's 1-sigma displacement under the bound (mm), as the bench maps it."""
    return from_covariance(info.covariance, info.centre_m, vertices).vertex_max_mm


def test_a_slab_seen_from_above_holds_height_and_tilt_only():
    """1 mm noise along the rays, 4 frames: the height's bound is (1 mm / 2) / sqrt(pixels)
    (cos of incidence is ~1), and sliding or turning in the slab's plane is free."""
    slab = trimesh.creation.box(extents=(0.4, 0.4, 0.01))
    slab.apply_translation((0.0, 0.0, -0.005))
    T = look_at(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    info = pose_information(slab, T, K, NoiseModel(sigma_c0_mm=1.0), frames=4)
    assert info.pixels > 1000
    cos = 1.0 / math.sqrt(1.0 + (0.2 / 1.0) ** 2 / 2)  # a typical pixel's cos, for the bound
    expected = 0.5 / math.sqrt(info.pixels)
    assert expected * cos**2 * 0.9 < info.translation_sd_mm[2] < expected * 1.05
    assert np.isinf(info.translation_sd_mm[:2]).all() and np.isinf(info.rotation_sd_deg[2])
    assert np.isfinite(info.rotation_sd_deg[:2]).all()
    assert math.isinf(_vertex_sd_mm(info, slab.vertices))


def test_more_frames_less_noise_and_a_face_turned_toward_the_camera_hold_more():
    box = trimesh.creation.box(extents=(0.2, 0.12, 0.1))
    box.apply_translation((0.0, 0.0, 0.05))
    T = look_at(np.array([-0.5, -0.4, 0.8]), np.array([0.0, 0.0, 0.05]))
    five = pose_information(box, T, K, NoiseModel.kinect_v2(), frames=5)
    twenty = pose_information(box, T, K, NoiseModel.kinect_v2(), frames=20)
    np.testing.assert_allclose(twenty.translation_sd_mm, five.translation_sd_mm / 2, rtol=0.02)
    assert np.isfinite(five.covariance).all()
    assert _vertex_sd_mm(five, box.vertices) < 0.5
    # seen from straight above, the side faces hold nothing: x, y and yaw are free
    above = pose_information(box, look_at(np.array([0.0, 0.0, 1.0]), np.array([0, 0, 0.05])),
                             K, NoiseModel.kinect_v2())
    assert np.isinf(above.rotation_sd_deg[2])


def test_an_occluder_in_front_of_the_only_face_that_holds_a_direction_frees_it():
    """A box seen from -x and above: only its -x end face holds it along x. A panel standing
    between that face and the camera (as a clamp's post can) leaves x unbounded."""
    box = trimesh.creation.box(extents=(0.2, 0.12, 0.1))
    box.apply_translation((0.0, 0.0, 0.05))
    T = look_at(np.array([-0.8, 0.0, 0.6]), np.array([0.0, 0.0, 0.05]))
    free = pose_information(box, T, K, NoiseModel.kinect_v2())
    assert np.isfinite(free.translation_sd_mm[0])
    panel = trimesh.creation.box(extents=(0.01, 0.3, 0.25))
    panel.apply_translation((-0.2, 0.0, 0.125))  # in front of the end face, lower than the top
    hidden = pose_information(box, T, K, NoiseModel.kinect_v2(), others=[panel])
    assert hidden.pixels < free.pixels
    assert np.isinf(hidden.translation_sd_mm[0]) or (
        hidden.translation_sd_mm[0] > 20 * free.translation_sd_mm[0])
