"""The plan's prediction: for poses drawn over the fixture's range, how precisely the camera
will hold the part, whether it sees it whole, and so which share the gates will accept.

Each pose's predicted 1-sigma is what the pipeline's uncertainty gate compares with its limits:
``weldcorr.registration.uncertainty.from_covariance`` of the predicted covariance (RMS over the
part's vertices in mm, and the rotation about the worst-held axis in degrees). A pose counts as
acceptable where the whole part is in view and in range and both figures are within the gate
limits. The weakest direction is the motion of the part about which the pixels say least per
millimetre it moves the part's vertices (RMS): the generalized eigenvector of the information
against the vertex metric.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from weldcorr.errors import InputError
from weldcorr.plan.information import PixelInformation, pixel_information
from weldcorr.plan.inputs import Limits, Mounting, PlanPart, SensorSpec, Tolerance
from weldcorr.registration.geometry import skew
from weldcorr.registration.uncertainty import from_covariance

_AXES = ("x", "y", "z")
#: The pipeline's own sigma comes out up to about this many times plan's on the time-of-flight
#: and stereo presets (the fit leaves out pixels the bound counts: docs/plan.md); a pose
#: predicted acceptable within this factor of a gate limit is marginal.
FIT_MARGIN = 1.3


@dataclass(frozen=True)
class Plan:
    """Everything one prediction needs (``weldcorr plan``'s inputs, checked)."""

    part: PlanPart
    preset: object  # cad.camera_presets.CameraPreset
    sensor: SensorSpec
    mounting: Mounting
    tolerance: Tolerance
    samples: int
    frames: int
    seed: int = 0
    limits: Limits = Limits()

    def __post_init__(self) -> None:
        if not 1 <= self.samples <= 10_000:
            raise InputError(f"--samples must be 1-10000, got {self.samples}")
        if not 1 <= self.frames <= 100:
            raise InputError(f"--frames must be 1-100, got {self.frames}")

    def with_mounting(self, mounting: Mounting) -> Plan:
        return Plan(self.part, self.preset, self.sensor, mounting, self.tolerance, self.samples,
                    self.frames, self.seed, self.limits)


@dataclass(frozen=True)
class WeakDirection:
    """The worst-held motion: ``twist`` (rotation rad about the part's centre, translation m;
    base frame; scaled to move the vertices by 1 m RMS), its 1-sigma as vertex RMS (mm;
    inf where the pixels do not hold it) and its name."""

    twist: np.ndarray
    sigma_mm: float
    name: str


@dataclass(frozen=True)
class PosePrediction:
    """One pose of the part (``C``: base frame, applied to the nominal placement)."""

    C: np.ndarray
    sigma_mm: float
    sigma_deg: float
    in_view: bool
    pixels: int
    acceptable: bool
    weak: WeakDirection
    inflation: float = 1.0  # the covariance's, for the noise's correlation
    grid_step: int = 1  # the pipeline processes every this many rows and columns

    def as_json(self) -> dict:
        def num(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        return {"sigma_mm": num(self.sigma_mm), "sigma_deg": num(self.sigma_deg),
                "in_view": self.in_view, "pixels": self.pixels, "acceptable": self.acceptable,
                "weak_direction": self.weak.name, "weak_sigma_mm": num(self.weak.sigma_mm),
                "inflation": self.inflation, "grid_step": self.grid_step}


@dataclass(frozen=True)
class Prediction:
    """The plan's answer: the nominal pose and ``poses`` drawn over the tolerance range."""

    plan: Plan
    nominal: PosePrediction
    poses: tuple[PosePrediction, ...]

    @property
    def accepted_share(self) -> float:
        return float(np.mean([p.acceptable for p in self.poses]))

    @property
    def marginal_share(self) -> float:
        """Share of the poses predicted acceptable but within ``FIT_MARGIN`` of a limit."""
        lim = self.plan.limits
        return float(np.mean([p.acceptable and (
            p.sigma_mm * FIT_MARGIN > lim.max_uncertainty_mm
            or p.sigma_deg * FIT_MARGIN > lim.max_uncertainty_deg) for p in self.poses]))

    @property
    def in_view_share(self) -> float:
        return float(np.mean([p.in_view for p in self.poses]))

    def sigma_quantiles(self, which: str) -> tuple[float, float]:
        """(median, 90th percentile) of ``sigma_mm`` or ``sigma_deg`` over the poses in view
        (inf where the pixels leave a direction free; NaN with none in view)."""
        vals = np.array([getattr(p, which) for p in self.poses if p.in_view], dtype=float)
        if not len(vals):
            return math.nan, math.nan
        vals = np.sort(vals)
        pick = [vals[min(int(math.ceil(q * len(vals))) - 1, len(vals) - 1)] for q in (0.5, 0.9)]
        return float(pick[0]), float(pick[1])  # order statistics: inf stays inf


def _vertex_metric(V: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """M (6x6) with twist^T M twist = the mean squared displacement of the vertices."""
    Jp = np.concatenate([-skew(V - centre), np.broadcast_to(np.eye(3), (len(V), 3, 3))], 2)
    return np.einsum("nij,nik->jk", Jp, Jp) / len(V)


def name_direction(twist: np.ndarray, M: np.ndarray) -> str:
    """Words for a twist: mostly a rotation about a base axis, or a translation along one."""
    w, v = twist[:3], twist[3:]
    rot = float(w @ M[:3, :3] @ w)
    trans = float(v @ v)

    def axis(a: np.ndarray) -> str:
        a = a / max(float(np.linalg.norm(a)), 1e-300)
        i = int(np.argmax(np.abs(a)))
        if abs(a[i]) >= 0.9:
            return f"base {_AXES[i]}" + (" (vertical)" if i == 2 else "")
        return "(" + ", ".join(f"{x:+.2f}" for x in a) + ") in base axes"

    if rot >= trans:
        return f"rotation about {axis(w)} through the part's centre"
    return f"translation along {axis(v)}"


def weak_direction(info: PixelInformation, V: np.ndarray) -> WeakDirection:
    """The generalized eigenvector of H against the vertex metric with the least information."""
    M = _vertex_metric(V, info.centre_m)
    H = 0.5 * (info.H + info.H.T)
    scale = max(float(np.trace(H)), 1e-300)
    lam, X = scipy.linalg.eigh(H / scale, M + 1e-12 * np.eye(6))
    x = X[:, 0] / math.sqrt(max(float(X[:, 0] @ M @ X[:, 0]), 1e-300))
    held = lam[0] > 1e-9 * max(float(lam[-1]), 1e-300) and np.any(H)
    sigma = math.sqrt(info.inflation / (lam[0] * scale)) * 1e3 if held else math.inf
    return WeakDirection(x, sigma, name_direction(x, M))


def predict_pose(plan: Plan, C: np.ndarray) -> tuple[PosePrediction, PixelInformation]:
    """The prediction for the part moved by ``C`` (and the pixels' information behind it)."""
    mesh = plan.part.mesh
    info = pixel_information(mesh, C, plan.mounting.T_base_camera, plan.preset, plan.sensor,
                             plan.frames, plan.limits)
    V = plan.part.vertices_m @ C[:3, :3].T + C[:3, 3]
    if info.pixels == 0:
        u_mm = u_deg = math.inf
    else:
        u = from_covariance(info.covariance(), info.centre_m, V)
        u_mm, u_deg = u.vertex_rms_mm, u.rotation_deg
    lim = plan.limits
    ok = bool(info.in_view and u_mm <= lim.max_uncertainty_mm and u_deg <= lim.max_uncertainty_deg)
    return (PosePrediction(np.asarray(C, dtype=float), float(u_mm), float(u_deg), info.in_view,
                           info.pixels, ok, weak_direction(info, V), info.inflation,
                           info.grid_step), info)


def sample_poses(tolerance: Tolerance, samples: int, seed: int) -> list[np.ndarray]:
    """``samples`` displacements over the tolerance range (``cad.scene.random_displacement``:
    x, y uniform, a small z, yaw about the vertical), from ``seed``."""
    from cad.scene import random_displacement

    rng = np.random.default_rng(seed)
    return [random_displacement(rng, tolerance.shift_mm * 1e-3, math.radians(tolerance.yaw_deg))
            for _ in range(samples)]


def predict(plan: Plan, *, require_nominal_in_view: bool = True
            ) -> tuple[Prediction, PixelInformation]:
    """The prediction of ``plan`` and the nominal pose's pixel information (for the picture).
    InputError where the part at its nominal pose is not wholly in view and in range (with
    ``require_nominal_in_view``): no share of the range is worth predicting from there."""
    nominal, info = predict_pose(plan, np.eye(4))
    if require_nominal_in_view and not nominal.in_view:
        raise InputError(f"the part {plan.part.name} at its nominal pose is not wholly in view "
                         f"and in range of {plan.preset.name} at {plan.mounting.describe()} "
                         f"(working range {plan.preset.intrinsics.min_range_m:g}-"
                         f"{plan.preset.intrinsics.max_range_m:g} m): aim the camera at the part "
                         "or move it farther off")
    poses = tuple(predict_pose(plan, C)[0]
                  for C in sample_poses(plan.tolerance, plan.samples, plan.seed))
    return Prediction(plan, nominal, poses), info
