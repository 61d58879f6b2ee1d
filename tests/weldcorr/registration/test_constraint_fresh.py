"""The constraint gate counts the faces the correction turns into view.

The model samples are drawn for what the camera sees at the nominal pose. A correction that
turns the part brings other faces into view: a time-of-flight tframe turned 14 deg and slid
176 mm, seen from azimuth 257 deg, shows its end plate at 74-77 deg incidence. The ray fit
pairs 283 points with it and holds the position along the main tube (0.039 mm predicted, 0.025
mm off), while no nominal sample lies on it, so the constraint on those samples left that
direction at 0 and the fit was refused as weakly constrained. Where that constraint is weak,
it is judged again on samples drawn for the pose found.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.weldcorr.registration.synthetic import vertex_errors
from weldcorr.config.pipeline import PipelineConfig
from weldcorr.pipeline import PartModel, run_alignment
from weldcorr.reasons import ReasonCode

#: the correction (measured = C . nominal): -14.1 deg about z, (10.6, 175.8, -0.9) mm
_C = np.array([[0.96967344001268085, 0.24440421382204902, 0.0, 0.010624796220196873],
               [-0.24440421382204902, 0.96967344001268085, 0.0, 0.17584156808894444],
               [0.0, 0.0, 1.0, -0.00089957129425258134],
               [0.0, 0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def turned_tframe(tmp_path_factory):
    from cad.camera import default_camera_pose
    from cad.scene import load_scene, write_scene

    T_bc = default_camera_pose((0.8, 0.0, 0.05), 0.9030909108462595, 40.73675582803993,
                               257.3303123381274)
    folder = write_scene(tmp_path_factory.mktemp("turned") / "s", part="tframe", C=_C,
                         n_frames=5, seed=10001, T_base_camera=T_bc,
                         camera="azure_kinect_nfov")
    return load_scene(folder)


def test_a_face_turned_into_view_counts_in_the_constraint(turned_tframe):
    scene = turned_tframe
    part = PartModel.load(scene.model_path, units="mm")
    res = run_alignment(part, scene.frames, scene.T_base_camera, PipelineConfig())
    codes = {r.code for r in res.reasons}
    assert ReasonCode.WEAKLY_CONSTRAINED not in codes, res.reasons
    err = vertex_errors(np.asarray(part.mesh.vertices), scene.C_true, res.correction)
    assert err.mean() < 0.1e-3, err.mean()  # the fit was right all along
    assert res.accepted, res.reasons
