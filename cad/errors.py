"""Errors of the ``cad`` package (no dependency on the rest of weldcorr)."""

from __future__ import annotations

from pathlib import Path


class MeshError(ValueError):
    """A model file cannot be used; the message names the file and the problem."""


class PointCloudError(MeshError):
    """The file holds points without faces (a scan), not a mesh.

    A caller that also accepts point-cloud models (``weldcorr.part_model``) catches this class
    and reads the file as a cloud; ``path`` is the file.
    """

    def __init__(self, path: str | Path, detail: str = "a point cloud, not a mesh (no faces)"):
        self.path = Path(path)
        super().__init__(f"{path}: {detail}")


class SceneError(ValueError):
    """A scene folder is incomplete or malformed; the message names the folder and the problem."""
