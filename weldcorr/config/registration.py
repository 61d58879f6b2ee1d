"""Registration settings: one place for every default of ``weldcorr.registration``.

One pydantic section per stage (``[registration.local]``, ``.solver``, ``.quality``,
``.visibility``, ``.surface``, ``.rays``, ``.peak``, ``.planar``, ``.global_init``); each stage
module takes only its own section (the fitting stages also take the shared ``solver``). The
flat keys of earlier versions (``ray_refine``, ``surface_max_distance_m``, ...) still load,
with a one-line deprecation warning naming the new key (``weldcorr.config.legacy``).

All lengths in metres, angles in radians unless a name says otherwise. The defaults are sized for a
part of 100-400 mm seen by a Kinect-class camera at about 1 m (noise 1-2 mm, spacing 2-3 mm) and
were chosen by ``bench/pose_bench.py`` (see docs/registration.md for the figures).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, PositiveFloat, model_validator

from weldcorr.config.legacy import registration_from_flat

_STRICT = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)  # finite numbers only

Backend = Literal["native", "open3d", "small_gicp"]
Kernel = Literal["tukey", "huber", "cauchy", "l2"]
GlobalMode = Literal["never", "fallback", "always"]
#: Refusal codes that say the data hold a fit loosely, not that it lies in a wrong basin
#: (``weldcorr.reasons.ReasonCode`` values): the only ones ``global_init.skip_codes`` takes.
InformationCode = Literal["uncertain", "unheld", "weakly_constrained"]


class LevelConfig(BaseModel):
    """One stage of the coarse-to-fine schedule."""

    model_config = _STRICT

    voxel_m: float = Field(ge=0.0, description="voxel size of both clouds (0 = none)")
    max_correspondence_m: float = Field(gt=0.0, description="pairs farther apart are ignored")
    kernel_scale_m: float = Field(gt=0.0, description="robust kernel scale (Tukey c, Huber k, ...)")
    max_iterations: int = Field(default=30, ge=1, le=500)


def _default_schedule() -> list[LevelConfig]:
    # Coarse: wide capture range for displacements up to ~50 mm / 15 deg, heavy down-sampling.
    # Fine: full resolution, tight kernel, so that the last steps see only true surface pairs.
    return [
        LevelConfig(voxel_m=0.008, max_correspondence_m=0.080, kernel_scale_m=0.040,
                    max_iterations=40),
        LevelConfig(voxel_m=0.004, max_correspondence_m=0.020, kernel_scale_m=0.010,
                    max_iterations=30),
        LevelConfig(voxel_m=0.0, max_correspondence_m=0.008, kernel_scale_m=0.005,
                    max_iterations=30),
    ]


class GlobalInitConfig(BaseModel):
    """FPFH + RANSAC global initialization (Open3D) and the yaw starts, for large displacements."""

    model_config = _STRICT

    mode: GlobalMode = "fallback"
    skip_codes: tuple[InformationCode, ...] = Field(
        default=("uncertain", "unheld", "weakly_constrained"),
        description="in 'fallback' mode the search does not run when the local result is "
        "refused only for these codes (its fitness, RMSE, peak, free-space and limit gates "
        "pass: the data hold it too loosely, and another start cannot change what the camera "
        "measured); empty: search on every refusal",
    )
    max_search_s: float = Field(
        default=1.5, ge=0.0, le=600.0,
        description="no further search, RANSAC attempt or start is begun, nor a start refined, "
        "once the search has used this much CPU time of the aligning thread (s; on an idle "
        "machine about its wall-clock time, on a loaded one the same starts are tried); the "
        "result is then refused with search_cut unless a start already passed (0: no limit)",
    )
    voxel_m: float = Field(default=0.005, gt=0.0, description="down-sampling before features")
    normal_radius_m: float = Field(default=0.015, gt=0.0)
    fpfh_radius_m: float = Field(default=0.04, gt=0.0)
    max_correspondence_m: float = Field(default=0.0075, gt=0.0, description="RANSAC inlier")
    edge_length_ratio: float = Field(default=0.9, gt=0.0, lt=1.0)
    ransac_iterations: int = Field(default=100_000, ge=100)
    ransac_confidence: float = Field(default=0.999, gt=0.0, lt=1.0)
    mutual_filter: bool = Field(
        default=True,
        description="keep only FPFH matches that are each other's nearest in both clouds (in "
        "clutter RANSAC misses parts without it)",
    )
    seed: int = 0
    attempts: int = Field(default=3, ge=1, le=20, description="RANSAC restarts (new seeds)")
    polish_min_fitness: float = Field(
        default=0.5, ge=0.0, le=1.0,
        description="a global candidate whose local fit has less fitness (and is not the best "
        "so far) is judged without the visibility and mesh refinements (saves time)",
    )
    same_pose_m: float = Field(
        default=0.0005, ge=0.0, le=0.01,
        description="a start whose local ICP ends within this of a pose already judged (the "
        "largest displacement of a model sample, m), or passes within it of a judged start's "
        "pose after the same level, is not fitted on and judged again: the global search's "
        "starts often meet at one pose (0: judge every start)",
    )
    yaw_starts_deg: tuple[float, ...] = Field(
        default=(-40.0, -20.0, 20.0, 40.0),
        description="after the RANSAC candidates, local ICP starts turned about the vertical "
        "(the table's normal) through the model's centroid by these angles (empty: none)",
    )


class PlanarConfig(BaseModel):
    """The planar search of the global stage: every turn and slide of the part on its table
    (``weldcorr/registration/planar.py``), tried before RANSAC."""

    model_config = _STRICT

    enabled: bool = Field(
        default=True,
        description="search every turn (within yaw_range_deg) and slide of the part on its "
        "table (about the table's normal); off for scenes with no known up, such as hand-held "
        "scans",
    )
    starts: int = Field(default=4, ge=1, le=20, description="best planar poses the local ICP "
                        "refines")
    yaw_range_deg: float = Field(
        default=45.0, gt=0.0, le=180.0,
        description="turns searched, either way (the largest you expect; deg)")
    yaw_step_deg: float = Field(default=5.0, gt=0.0, le=45.0)
    cell_m: float = Field(default=0.01, gt=0.0, le=0.1,
                          description="occupancy grid cell of the planar search")


class SolverConfig(BaseModel):
    """The robust least-squares solver the fitting stages share (local ICP, surface, rays)."""

    model_config = _STRICT

    kernel: Kernel = "tukey"
    # Convergence: a step smaller than this ends a level. small_gicp's defaults (1 mm, 0.1 deg)
    # are sized for LiDAR maps and stop millimetres short on a 100-400 mm part.
    translation_epsilon_m: float = Field(default=1e-5, gt=0.0)
    rotation_epsilon_rad: float = Field(default=1e-5, gt=0.0)
    lm_initial_lambda: float = Field(default=1e-4, ge=0.0)
    normal_max_angle_deg: float = Field(
        default=25.0, gt=0.0, le=90.0,
        description="after the coarse level, pair only points whose normals agree (90 = off)",
    )
    normal_radius_m: float = Field(default=0.008, gt=0.0, description="scene normal estimation")


class LocalConfig(BaseModel):
    """The local robust ICP (coarse-to-fine schedule) from the nominal pose and from each start."""

    model_config = _STRICT

    backend: Backend = "native"
    schedule: list[LevelConfig] = Field(default_factory=_default_schedule, min_length=1)
    point_to_point_weight: float = Field(
        default=0.3, ge=0.0, description="weight of the point-to-point term beside point-to-plane"
    )
    fit_max_incidence_deg: float = Field(
        default=80.0, gt=0.0, le=90.0,
        description="with a viewpoint, model points seen more obliquely take no part in the fit",
    )
    centroid_start: bool = Field(
        default=True, description="also start the coarse level with the centroids matched"
    )
    start_inlier_m: float = Field(
        default=0.003, gt=0.0,
        description="of the coarse level's starts, the finer levels go on from the one that "
        "leaves the most model points within this (at least the level's voxel) of the scene",
    )
    max_model_points: int = Field(default=3000, ge=100, description="subsample above this")
    num_threads: int = Field(default=1, ge=1, description="threads of the small_gicp backend "
                             "(Open3D's searches use every core)")


class QualityConfig(BaseModel):
    """The figures the gates read: fitness, RMSE and the fit's constraint."""

    model_config = _STRICT

    fitness_tolerance_m: float = Field(
        default=0.003, gt=0.0, description="a model point is an inlier within this distance"
    )
    fitness_max_incidence_deg: float = Field(
        default=70.0, gt=0.0, le=90.0,
        description="with a viewpoint, fitness ignores model points seen more obliquely",
    )
    weak_constraint: float = Field(
        default=0.001, ge=0.0, description="normalized eigenvalue below which a direction is weak"
    )


class VisibilityConfig(BaseModel):
    """Dropping model samples hidden at the found pose (z-buffer or fresh samples) and refining."""

    model_config = _STRICT

    enabled: bool = Field(
        default=True,
        description="with a viewpoint, drop model points hidden at the found pose and refine",
    )
    resolution_rad: float = Field(default=0.006, gt=0.0)
    margin_m: float = Field(default=0.03, gt=0.0)
    resample_min_hidden: float = Field(
        default=0.02, ge=0.0, le=1.0,
        description="with a resample hook, draw model samples afresh at the found pose when "
        "more than this share of the nominal ones is hidden (0 = always)",
    )
    resample_rounds: int = Field(
        default=1, ge=1, le=5, description="re-sample / refine rounds (stop when the pose settles)"
    )
    resample_settle_m: float = Field(
        default=2e-5, gt=0.0, description="resampling ends when no sample moves more than this"
    )


class SurfaceConfig(BaseModel):
    """The closest-point scene-to-mesh refinement (point-to-plane, ``surface.py``)."""

    model_config = _STRICT

    enabled: bool = Field(
        default=True,
        description="with a mesh, finish with a scene-to-mesh point-to-plane refinement",
    )
    max_change_m: float = Field(
        default=0.005, gt=0.0,
        description="a surface refinement that moves a model sample farther is discarded",
    )
    min_information: float = Field(
        default=0.0003, ge=0.0,
        description="surface refinement leaves directions with less normalized information",
    )
    max_incidence_deg: float = Field(
        default=80.0, gt=0.0, le=90.0,
        description="with a viewpoint, scene points on faces seen more obliquely are left out",
    )
    max_distance_m: float = Field(
        default=0.004, gt=0.0, description="scene points farther from the surface are no pair"
    )
    max_tangential_m: float = Field(
        default=0.0005, ge=0.0,
        description="a scene point must project onto a face: closest point off its normal line "
        "by less than this (beyond an edge it would pull the edge)",
    )
    kernel_scale_m: float = Field(default=0.004, gt=0.0, description="Tukey scale")
    iterations: int = Field(default=20, ge=1, le=200)


class RaysConfig(BaseModel):
    """The refinement along the camera's rays (``rays.py``) and the uncertainty it predicts."""

    model_config = _STRICT

    enabled: bool = Field(
        default=True,
        description="with a mesh and a viewpoint, finish by fitting each measured point to the "
        "surface its camera ray meets (removes the grazing-incidence bias of closest points)",
    )
    max_change_m: float = Field(
        default=0.005, gt=0.0,
        description="a ray refinement that moves a model sample farther from the ICP's pose is "
        "discarded",
    )
    max_distance_m: float = Field(
        default=0.004, gt=0.0,
        description="a measured point farther along its ray from the surface is no pair",
    )
    min_information: float = Field(
        default=0.0003, ge=0.0,
        description="the ray refinement leaves directions with less normalized information "
        "(and predicts no uncertainty for them)",
    )
    min_held_pairs: float = Field(
        default=0.0, ge=0.0,
        description="a direction also needs this many pairs' worth of information (normalized "
        "eigenvalue times the pairs with weight) to be held by the ray refinement and its "
        "uncertainty: an absolute floor beside the relative min_information (0: off)",
    )
    max_incidence_deg: float = Field(
        default=88.0, gt=0.0, le=90.0, description="rays meeting the surface more obliquely are "
        "left out (their weight is near zero anyway)",
    )
    min_sigma_m: float = Field(
        default=0.0001, gt=0.0, description="floor of the per-incidence noise spread (weights); "
        "with a sensor model at most a tenth of its measured noise "
        "(weldcorr.registration.rays.with_sensor)"
    )
    frame_floor: float = Field(
        default=0.07, ge=0.0, le=1.0,
        description="for the uncertainty only (the fit is unchanged): a point averaging n "
        "frames, n above floor_from_frames, counts with the variance sigma^2 / n times "
        "1 + floor (n - floor_from_frames) instead of sigma^2 / n: part of the error does "
        "not average out over frames (0.07: measured on 10- and 20-frame captures, "
        "docs/registration.md; 0 = all of it does)",
    )
    floor_from_frames: int = Field(
        default=5, ge=1, le=50,
        description="frames up to which the predicted variance falls as 1/n (the gates' "
        "uncertainty limits were set on 5-frame captures, where the prediction is calibrated)",
    )
    iterations: int = Field(default=20, ge=1, le=200)
    step_m: float = Field(
        default=0.01, ge=0.0, le=0.5,
        description="with the measured points' neighbours: a point beside a depth step (a "
        "4-neighbour farther than its own surface, continued along the neighbour's ray, by "
        "more than this) is left out of the ray fit, its return may mix in the far side "
        "(0 = keep every point)",
    )


class PeakConfig(BaseModel):
    """The fitness-peak probes (``peak.py``): is the fit a peak of fitness along its weakest
    directions?"""

    model_config = _STRICT

    steps_m: tuple[PositiveFloat, ...] = Field(
        default=(0.004, 0.008),
        description="the fit is moved both ways along its weakest directions so that its "
        "points move each step (RMS; weldcorr/registration/peak.py); the gates refuse it "
        "unless every probe lowers fitness by gates.min_fitness_drop (empty: no probes)",
    )
    hidden_margin_m: float = Field(
        default=0.01, ge=0.0, le=0.5,
        description="the probes leave out the model samples a scene point lies in front of "
        "by more than this (a clamp's shadow: the camera could not measure them; 0 = count "
        "them all)",
    )
    hidden_resolution_rad: float = Field(
        default=0.004, gt=0.0, le=0.1,
        description="width of the direction bins of that test (0.004 rad: 3 mm at 0.8 m, about "
        "two Kinect v2 pixels)",
    )
    directions: int = Field(
        default=2, ge=0, le=6, description="how many of the weakest eigen-directions are probed"
    )
    tolerance_m: Annotated[float, Field(gt=0.0)] | Literal["auto"] = Field(
        default="auto",
        description="a probed sample is an inlier within this of the scene; auto: 6 times the "
        "capture's measured noise of one point (over its frames), at least 1.5 mm and at most "
        "quality.fitness_tolerance_m (the fitness tolerance where no noise is known): with a "
        "precise camera a 3 mm tolerance keeps a sample sliding along the surface an inlier, "
        "and the probes see only the part's edges",
    )


class RegistrationConfig(BaseModel):
    """Everything ``weldcorr.registration.align`` needs, one section per stage."""

    model_config = _STRICT

    local: LocalConfig = Field(default_factory=LocalConfig)
    solver: SolverConfig = Field(default_factory=SolverConfig)
    quality: QualityConfig = Field(default_factory=QualityConfig)
    visibility: VisibilityConfig = Field(default_factory=VisibilityConfig)
    surface: SurfaceConfig = Field(default_factory=SurfaceConfig)
    rays: RaysConfig = Field(default_factory=RaysConfig)
    peak: PeakConfig = Field(default_factory=PeakConfig)
    planar: PlanarConfig = Field(default_factory=PlanarConfig)
    global_init: GlobalInitConfig = Field(default_factory=GlobalInitConfig)

    @model_validator(mode="before")
    @classmethod
    def _flat_keys(cls, data: Any) -> Any:
        return registration_from_flat(data)

    @model_validator(mode="after")
    def _check_schedule(self) -> RegistrationConfig:
        last = self.local.schedule[-1]
        if last.max_correspondence_m < self.quality.fitness_tolerance_m:
            raise ValueError(
                "the finest level's max_correspondence_m "
                f"({last.max_correspondence_m} m) is below quality.fitness_tolerance_m "
                f"({self.quality.fitness_tolerance_m} m)"
            )
        return self
