"""How precisely the data hold the part: the standard error of the correction.

The final refinement along the camera's rays (``rays.py``) weighs each measured point by the
spread its own residuals show at its incidence, so its Gauss-Newton matrix ``H = J^T W J`` is the
information the data carry about the pose; its inverse is the covariance of the correction
(for independent pixel noise: a lower bound where the noise is correlated). A direction that
refinement left frozen carries no information in it (its value is not the rays'), so its
figures are infinite. Mapped onto the
part's vertices it says how far, one standard deviation, the correction may move the part
from where the data put it; the gate (``GatesConfig.max_uncertainty_mm`` / ``_deg``) refuses a
correction whose figures exceed its limits. Where the camera's noise is correlated between
pixels (active stereo), the covariance is multiplied by the capture's measured information
inflation (``weldcorr.sensor``: about the correlated patch's area in units of the fitted
points' spacing; exactly 1 for independent pixels). The weights' floor follows the capture's
measured noise (``rays.with_sensor``), so a precise camera's prediction is not held at the
configured 0.1 mm. Beyond 5 frames part of the error no longer
averages out; the information counts that too (``RaysConfig.frame_floor``).

Measured on the 80 simulated ±150 mm scenes (docs/registration.md, "Uncertainty"): it is
1.23 times (median; 90th percentile 1.44) the Cramér-Rao bound computed from the true geometry
and noise model (the fit leaves out grazing pixels with fewer than 3 returns, jump edges and
pixels beside depth steps). The errors measured against the truth scatter as it predicts for
the position (mean vertex error / predicted RMS: median 0.97), with heavier tails for the
rotation (rotation error / predicted: median 1.09, 90th percentile 2.3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from weldcorr.registration.geometry import skew


@dataclass(frozen=True)
class Uncertainty:
    """Predicted standard error (1 sigma) of a correction.

    ``rotation_deg``: about the worst-held axis; ``vertex_rms_mm``: RMS over the part's vertices
    of each vertex's displacement standard deviation (what a mean vertex error is measured
    against); ``vertex_max_mm``: the largest of them; ``covariance``: 6x6 of the twist (rotation
    rad about ``centre_m``, then translation m; base frame, applied on the left). NaN figures:
    unknown (the gate then refuses). ``checked`` is False when no ray refinement ran (no mesh
    or no viewpoint): the gate then leaves it out.
    """

    rotation_deg: float
    vertex_rms_mm: float
    vertex_max_mm: float
    covariance: np.ndarray | None = None
    centre_m: np.ndarray | None = None
    checked: bool = True

    @classmethod
    def unknown(cls) -> Uncertainty:
        """Could not be computed for a fit that should have it (fails its gate)."""
        return cls(math.nan, math.nan, math.nan)

    @classmethod
    def not_checked(cls) -> Uncertainty:
        """Not computed: no refinement along the camera's rays ran."""
        return cls(math.nan, math.nan, math.nan, checked=False)

    def as_json(self) -> dict | None:
        """``{"rotation_deg", "vertex_rms_mm", "vertex_max_mm"}`` (non-finite as None), or None
        when not checked."""
        if not self.checked:
            return None

        def num(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        return {"rotation_deg": num(self.rotation_deg), "vertex_rms_mm": num(self.vertex_rms_mm),
                "vertex_max_mm": num(self.vertex_max_mm)}


def from_information(H: np.ndarray, centre_m: np.ndarray, points_m: np.ndarray,
                     inflation: float = 1.0) -> Uncertainty:
    """The uncertainty of a pose from its 6x6 information matrix ``H`` (twist about
    ``centre_m``: rotation rad, then translation m; base frame), mapped onto ``points_m``
    ((N, 3) base frame, metres: the part's vertices at the found pose). ``inflation`` (>= 1,
    ``weldcorr.sensor.SensorModel.inflation``): how many pixels share one pixel's worth of
    information where the noise is correlated between them; the covariance is multiplied by
    it. A singular ``H`` (a direction the data do not hold) gives infinite figures."""
    H = np.asarray(H, dtype=float)
    if (H.shape != (6, 6) or not np.isfinite(H).all() or len(points_m) == 0
            or not (math.isfinite(inflation) and inflation >= 1.0)):
        return Uncertainty.unknown()
    w, V = np.linalg.eigh(0.5 * (H + H.T))
    if w[0] <= w[-1] * 1e-12:
        return from_covariance(np.full((6, 6), math.inf), centre_m, points_m)
    return from_covariance((V / w) @ V.T * inflation, centre_m, points_m)


def from_covariance(C: np.ndarray, centre_m: np.ndarray, points_m: np.ndarray) -> Uncertainty:
    """The same figures from a 6x6 covariance of the twist about ``centre_m`` (inf entries: a
    free direction, infinite figures)."""
    C = np.asarray(C, dtype=float)
    P = np.asarray(points_m, dtype=float)
    centre = np.asarray(centre_m, dtype=float)
    if not np.isfinite(C).all():
        inf = math.inf
        return Uncertainty(inf, inf, inf, C, centre)
    # displacement of point p under the twist (omega, v): omega x (p - c) + v
    Jp = np.concatenate([-skew(P - centre), np.broadcast_to(np.eye(3), (len(P), 3, 3))], 2)
    var = np.einsum("nij,jk,nik->n", Jp, C, Jp)  # trace of each point's 3x3 covariance
    sd = np.sqrt(np.maximum(var, 0.0)) * 1e3
    rot = math.degrees(math.sqrt(max(float(np.linalg.eigvalsh(C[:3, :3])[-1]), 0.0)))
    return Uncertainty(rot, float(np.sqrt(np.mean(sd**2))), float(sd.max()), C, centre)
