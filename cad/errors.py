"""Errors of the ``cad`` package (no dependency on the rest of weldcorr)."""

from __future__ import annotations


class MeshError(ValueError):
    """A model file cannot be used; the message names the file and the problem."""


class SceneError(ValueError):
    """A scene folder is incomplete or malformed; the message names the folder and the problem."""
