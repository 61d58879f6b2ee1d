"""The registration result and its fit constraint (the contract the pipeline and the gates read)."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from weldcorr.registration.uncertainty import Uncertainty

AXES = ("x", "y", "z")
#: Names of the six parameters, in the order of ``Constraint.per_axis`` (rotation first).
DIRECTIONS = (
    "rotation about x", "rotation about y", "rotation about z",
    "translation along x", "translation along y", "translation along z",
)


@dataclass(frozen=True)
class Constraint:
    """How well the final point-to-plane fit pins down each of the six pose directions.

    The information matrix is built in a frame centred on the model's centroid, with rotations
    scaled by the model's radius of gyration (``radius_m``) so that a rotation and a translation
    that move the surface by the same distance weigh the same, and divided by the number of
    inliers (so a value is the mean squared normal component of a unit motion: 0 = the surface
    slides freely, about 1/3 = an evenly curved surface).

    - ``eigenvalues``: six values, ascending; ``eigenvectors[:, i]`` belongs to value i
      (first three components rotation x, y, z scaled by ``radius_m``, last three translation).
    - ``per_axis``: the information left along each named axis once the other five are free
      (1 / (H^-1)_ii), in ``DIRECTIONS`` order.
    - ``weak``: names of the directions below the threshold, e.g. 'translation along x'.
    """

    eigenvalues: tuple[float, ...]
    eigenvectors: np.ndarray
    per_axis: tuple[float, ...]
    weak: tuple[str, ...]
    radius_m: float
    threshold: float
    n_points: int = 0  # matched model points the information matrix was built from
    centre_m: np.ndarray | None = None  # rotations are about this point (base frame, fitted)

    @property
    def min_eigenvalue(self) -> float:
        """The weakest direction's normalized information (NaN when unknown)."""
        return float(self.eigenvalues[0]) if self.eigenvalues else float("nan")

    def as_list(self) -> list[float]:
        """The six eigenvalues as plain floats (the ``quality.constraint`` of the JSON contract)."""
        return [float(v) for v in self.eigenvalues]

    @classmethod
    def unknown(cls, threshold: float = 0.0) -> Constraint:
        """A constraint that fails every gate (NaN everywhere), for failed registrations."""
        nan6 = tuple([float("nan")] * 6)
        return cls(nan6, np.full((6, 6), np.nan), nan6, ("unknown",), float("nan"), threshold)


@dataclass(frozen=True)
class Probe:
    """One probe of a fit (``weldcorr/registration/peak.py``): its signed step (metres RMS),
    the direction's name, and how many probed samples stopped being inliers (``lost``) and
    became inliers (``gained``) there."""

    step_m: float
    direction: str
    lost: int
    gained: int

    @property
    def drop(self) -> int:
        """Net inliers the probe lost (negative: it gained)."""
        return self.lost - self.gained

    @property
    def significance(self) -> float:
        """The drop in units of its own noise: a count difference of samples whose inlier
        status changed, each as likely either way where the fit is not held, has a standard
        deviation of sqrt(lost + gained); 0 where nothing changed."""
        flips = self.lost + self.gained
        return self.drop / flips**0.5 if flips else 0.0


@dataclass(frozen=True)
class FitnessPeak:
    """The largest fitness gain of the probes (negative: the fit is a peak of fitness).

    ``gain``: fitness at the best probe minus fitness at the fit (share of the probed model
    points, NaN when it could not be probed); ``step_m``: that probe's signed step (metres: how
    far it moved the model's points, RMS); ``direction``: the probed direction's name;
    ``checked``: False when probing was switched off (the gate then leaves it out);
    ``hidden``: counted model points the probes left out, because a scene point lies in front
    of them at the fit.
    """

    gain: float
    step_m: float
    direction: str
    checked: bool = True
    hidden: int = 0
    probed: int = 0  # samples the probes counted (0: only the shares are known)
    probes: tuple[Probe, ...] = ()  # each probe's counts, where they are known

    def least_significant(self) -> Probe | None:
        """The probe whose drop is least significant (None without counts)."""
        return min(self.probes, key=lambda p: (p.significance, p.drop), default=None)

    @classmethod
    def unknown(cls) -> FitnessPeak:
        """A peak that fails its gate (NaN gain): the fit or its constraint is not finite."""
        return cls(float("nan"), float("nan"), "unknown")

    @classmethod
    def not_checked(cls) -> FitnessPeak:
        """Probing switched off (``PeakConfig.steps_m`` empty)."""
        return cls(float("nan"), float("nan"), "not checked", checked=False)

    def as_json(self) -> dict:
        """``{"gain", "step_mm", "direction", "hidden", "probed", "significance"}`` with
        non-finite figures as None; ``significance``: the least significant probe's drop in
        standard deviations of its count (None without counts)."""
        def num(x: float) -> float | None:
            return float(x) if np.isfinite(x) else None

        step = num(self.step_m)
        least = self.least_significant()
        return {"gain": num(self.gain), "step_mm": None if step is None else step * 1e3,
                "direction": self.direction, "hidden": self.hidden, "probed": self.probed,
                "significance": None if least is None else least.significance}


class SearchState(StrEnum):
    """Whether the global search ran (the values are the JSON strings)."""

    #: the local result was accepted, or ``global_init.mode`` is 'never'
    NOT_RUN = "not_run"
    #: the local result was refused only for codes of ``global_init.skip_codes`` (the data
    #: hold it loosely, where another start cannot help): refused without a search
    SKIPPED = "skipped"
    #: every start was tried, or the search stopped at an accepted one
    DONE = "done"
    #: stopped at ``global_init.max_search_s`` with starts left untried
    CUT = "cut"


@dataclass(frozen=True)
class GlobalSearch:
    """What the global search of one registration did: ``state``, the starts it fitted
    (``starts``), the CPU time of the aligning thread it used (``spent_s``) and its budget
    (``budget_s``; 0: none)."""

    state: SearchState = SearchState.NOT_RUN
    starts: int = 0
    spent_s: float = 0.0
    budget_s: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "state", SearchState(self.state))  # ValueError: unknown

    @property
    def cut(self) -> bool:
        """Stopped by its time budget with starts left untried."""
        return self.state is SearchState.CUT

    def as_json(self) -> dict:
        """``{"state", "starts", "spent_s", "budget_s"}``."""
        return {"state": self.state.value, "starts": self.starts,
                "spent_s": float(self.spent_s), "budget_s": float(self.budget_s)}


@dataclass(frozen=True)
class RegistrationResult:
    """Outcome of ``align``.

    ``T`` is the correction C (4x4, base frame, metres): measured = C . nominal, i.e. it maps the
    nominal model points onto the scene. ``fitness`` is the share of model points with a scene
    point within the fitness tolerance (of those the camera can see at the found pose, when the
    viewpoint is known), ``rmse_m`` the RMS point-to-plane distance of those inliers (distance
    of the scene point from the model surface, so it reflects noise, not point spacing).
    """

    T: np.ndarray
    fitness: float
    rmse_m: float
    constraint: Constraint
    method: str
    iterations: int
    used_global: bool
    timings_ms: dict[str, float] = field(default_factory=dict)
    converged: bool = True
    centre_m: np.ndarray | None = None  # the model's centroid at the nominal pose, base frame
    peak: FitnessPeak = field(default_factory=FitnessPeak.not_checked)
    uncertainty: Uncertainty = field(default_factory=Uncertainty.not_checked)
    search: GlobalSearch = field(default_factory=GlobalSearch)
    #: the fitness over the counted model points no scene point hides from the camera at the
    #: fit (a clamp in front), and the share of them hidden (NaN: not judged; judge.py)
    visible_fitness: float = float("nan")
    hidden_share: float = float("nan")

    @property
    def translation_m(self) -> float:
        """How far the correction moves the model's centroid (metres; the origin without one)."""
        return shift_of(self.T, self.centre_m)

    @property
    def rotation_rad(self) -> float:
        """Angle of the correction's rotation (radians)."""
        return rotation_angle(self.T[:3, :3])


def shift_of(T: np.ndarray, centre_m: np.ndarray | None) -> float:
    """Distance (m) T moves ``centre_m`` (the origin when None); NaN in gives NaN out."""
    c = np.zeros(3) if centre_m is None else np.asarray(centre_m, dtype=float)
    return float(np.linalg.norm(T[:3, :3] @ c + T[:3, 3] - c))


def rotation_angle(R: np.ndarray) -> float:
    """Angle (radians) of a 3x3 rotation matrix; NaN in gives NaN out."""
    c = (float(np.trace(R)) - 1.0) / 2.0
    if not np.isfinite(c):
        return float("nan")
    return float(np.arccos(np.clip(c, -1.0, 1.0)))
