"""When the global search runs, and for how long: a local fit the gates refuse only because the
data hold it loosely is returned without a search; a wrong basin still runs it; the time budget
cuts it, and the result says so (typed) and is refused."""

from __future__ import annotations

import numpy as np
import pytest

from tests.weldcorr.registration.synthetic import (
    CAMERA,
    scene_of,
    vertex_errors,
    yaw_about,
)
from weldcorr import gates
from weldcorr.config.gates import GatesConfig
from weldcorr.config.registration import GlobalInitConfig, RegistrationConfig
from weldcorr.model_view import ModelView
from weldcorr.observation import Observation
from weldcorr.reasons import Advice, ReasonCode
from weldcorr.registration import align
from weldcorr.registration.geometry import voxel_downsample
from weldcorr.registration.result import SearchState


def _refusals(cfg: GatesConfig):
    """The real gates' refusal codes of a result."""
    return lambda result: [r.code for r in gates.evaluate(result, cfg).reasons]


@pytest.fixture(scope="module")
def near(part):
    """The bracket 2 degrees and 10 mm off: the local fit finds it."""
    mesh, _, _ = part
    C = yaw_about(np.radians(2.0), mesh.vertices.mean(axis=0), (0.01, 0.0, 0.0))
    scene, _ = voxel_downsample(scene_of(mesh, C, 52), 0.002)
    return C, scene


@pytest.fixture(scope="module")
def far(part):
    """The bracket 40 degrees and 180 mm off: the local fit (without the centroid start) ends
    in a wrong basin."""
    mesh, _, _ = part
    C = yaw_about(np.radians(40.0), mesh.vertices.mean(axis=0), (-0.13, 0.12, 0.0))
    scene, _ = voxel_downsample(scene_of(mesh, C, 51), 0.002)
    return C, scene


def test_a_fit_refused_only_as_uncertain_runs_no_search(part, near):
    mesh, pts, normals = part
    C, scene = near
    strict = GatesConfig(max_uncertainty_mm=1e-4, max_uncertainty_deg=1e-5)
    result = align(ModelView(pts, normals, mesh=mesh), Observation(scene, viewpoint=CAMERA),
                   RegistrationConfig(), refusals=_refusals(strict))
    assert _refusals(strict)(result) == [ReasonCode.UNCERTAIN]
    assert result.search.state is SearchState.SKIPPED
    assert not result.used_global and "global" not in result.timings_ms, result.timings_ms
    assert vertex_errors(mesh.vertices, C, result.T).max() < 0.2e-3
    # with no skip codes the same fit runs the search (cut here, to keep the test short)
    every = RegistrationConfig(global_init={"skip_codes": (), "max_search_s": 0.05})
    searched = align(ModelView(pts, normals, mesh=mesh), Observation(scene, viewpoint=CAMERA),
                     every, refusals=_refusals(strict))
    assert searched.search.state is SearchState.CUT and "global" in searched.timings_ms


def test_a_fit_refused_only_as_weakly_constrained_runs_no_search(part, near):
    _, pts, normals = part
    _, scene = near
    demanding = GatesConfig(min_constraint=0.9)  # no direction of a real fit holds that much
    result = align(ModelView(pts, normals), Observation(scene, viewpoint=CAMERA),
                   RegistrationConfig(), refusals=_refusals(demanding))
    assert _refusals(demanding)(result) == [ReasonCode.WEAKLY_CONSTRAINED]
    assert result.search.state is SearchState.SKIPPED and not result.used_global


def test_a_wrong_basin_still_runs_the_search_and_finds_the_part(part, far):
    mesh, pts, normals = part
    C, scene = far
    cfg = RegistrationConfig(local={"centroid_start": False}, global_init={"max_search_s": 0.0})
    local = align(ModelView(pts, normals), Observation(scene, viewpoint=CAMERA),
                  cfg.model_copy(update={"global_init": GlobalInitConfig(mode="never")}))
    wrong = _refusals(GatesConfig())(local)
    assert ReasonCode.FITNESS in wrong and vertex_errors(mesh.vertices, C, local.T).max() > 5e-3
    result = align(ModelView(pts, normals), Observation(scene, viewpoint=CAMERA), cfg,
                   refusals=_refusals(GatesConfig()))
    assert result.search.state is SearchState.DONE and result.search.starts >= 1
    assert result.used_global and _refusals(GatesConfig())(result) == []
    err = vertex_errors(mesh.vertices, C, result.T)
    assert err.mean() < 0.3e-3 and err.max() < 1.0e-3, (err.mean(), err.max())


def test_the_time_budget_cuts_the_search_and_the_result_says_so(part, far):
    mesh, pts, normals = part
    C, scene = far
    cfg = RegistrationConfig(local={"centroid_start": False}, global_init={"max_search_s": 1e-6})
    result = align(ModelView(pts, normals), Observation(scene, viewpoint=CAMERA), cfg,
                   refusals=_refusals(GatesConfig()))
    assert result.search.cut and result.search.state is SearchState.CUT
    assert result.search.starts == 0 and result.search.budget_s == 1e-6
    verdict = gates.evaluate(result, GatesConfig())
    assert not verdict.accepted
    cut = [r for r in verdict.reasons if r.code is ReasonCode.SEARCH_CUT]
    assert len(cut) == 1 and cut[0].figures["limit_s"] == 1e-6, verdict.reasons
    assert cut[0].advice == (Advice.CHECK_PART,) and "max_search_s" in cut[0].help
    assert cut[0].as_json()["code"] == "search_cut"
    assert result.search.as_json()["state"] == "cut"
    assert vertex_errors(mesh.vertices, C, result.T).max() > 5e-3  # the wrong local fit


def test_only_information_codes_may_skip_the_search():
    with pytest.raises(ValueError):
        GlobalInitConfig(skip_codes=("fitness",))
    with pytest.raises(ValueError):
        GlobalInitConfig(max_search_s=-1.0)
