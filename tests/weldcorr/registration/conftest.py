"""Fixtures shared by the registration tests: one sampled part, built once per session."""

from __future__ import annotations

import pytest

from tests.weldcorr.registration.synthetic import bracket, visible


@pytest.fixture(scope="session")
def part():
    """(mesh, model points, model normals): the bracket's camera-visible samples, nominal pose."""
    mesh = bracket()
    pts, normals = visible(mesh, 8000, seed=1)
    return mesh, pts, normals
