"""Quality-gate thresholds: a result outside any of them is rejected and never sent to a robot.

Units are in the names (mm, deg) because integrators set these by hand, in the robot's units.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

#: A limit the gates derive from the capture's measured noise (``weldcorr/gate_limits.py``).
Auto = Literal["auto"]
_Positive = Annotated[float, Field(gt=0.0)]
_Share = Annotated[float, Field(ge=0.0, le=1.0)]
_NonNegative = Annotated[float, Field(ge=0.0)]


class GatesConfig(BaseModel):
    """Thresholds of ``weldcorr.gates.evaluate``; every gate must pass for acceptance."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)  # inf: no limit

    max_translation_mm: float = Field(default=200.0, gt=0.0,
                                      description="largest correction the cell allows")
    max_rotation_deg: float = Field(default=60.0, gt=0.0)
    min_fitness: float = Field(default=0.7, ge=0.0, le=1.0,
                               description="share of model points matched within tolerance")
    max_hidden_share: float = Field(
        default=0.25, ge=0.0, lt=0.5,
        description="min_fitness is judged over the model points no scene point hides from "
        "the camera (a clamp in front of the part) where at most this share of them is "
        "hidden; more hidden: over all of them (a part half behind a panel stays refused); "
        "0: always over all",
    )
    max_rmse_mm: _Positive | Auto = Field(
        default="auto",
        description="inlier RMS distance; auto: rmse_noise_factor times the capture's measured "
        "noise (one frame), at least rmse_floor_mm and at most 2.5 mm (2.5 mm without a "
        "measured noise)",
    )
    rmse_noise_factor: float = Field(
        default=2.0, gt=0.0,
        description="max_rmse_mm = auto: the limit in units of the measured noise of one frame "
        "(correct fits sit at 0.2-0.5 of it over 5 frames, up to 1 with one frame)",
    )
    rmse_floor_mm: float = Field(
        default=1.0, gt=0.0,
        description="max_rmse_mm = auto: the limit never falls below this (the voxel grid, "
        "the point budget and the smoothing leave up to about 0.25 mm on a precise camera)",
    )
    min_constraint: _NonNegative | Auto = Field(
        default="auto",
        description="least normalized information per direction (see docs/registration.md); "
        "auto: 0.001 for a camera as noisy as the Kinect v2 at 0.7 m or noisier, lower (not "
        "below constraint_floor) as the capture's measured noise holds each direction more "
        "tightly",
    )
    constraint_floor: float = Field(
        default=0.0003, ge=0.0,
        description="min_constraint = auto: the least limit, however precise the camera "
        "(the ray refinement's own min_information: a direction below it is left unheld)",
    )
    max_free_space: float = Field(
        default=0.05, ge=0.0, le=1.0,
        description="largest share of the visible model points the camera saw through (organized "
        "frames with a calibration and a mesh; see weldcorr/free_space.py)",
    )
    free_space_tolerance_mm: float = Field(
        default=10.0, gt=0.0,
        description="a measurement this far behind a model point sees through it",
    )
    min_fitness_drop: _Share | Auto = Field(
        default="auto",
        description="each probe of the fit (moved a few mm along one of its weakest directions) "
        "must lower fitness, and by at least this: a held fit is a peak of fitness (see "
        "weldcorr/registration/peak.py; 0.001 is 3 of 3000 model samples); auto: by at least "
        "peak_significance standard deviations of the count of samples whose inlier status "
        "the probe changed, and by at least one sample",
    )
    peak_significance: float = Field(
        default=2.0, ge=0.0,
        description="min_fitness_drop = auto: the drop each probe must cause, in standard "
        "deviations of its own count noise (sqrt of the samples that changed status)",
    )
    max_uncertainty_mm: float = Field(
        default=0.14, gt=0.0,
        description="largest predicted standard error of the correction, RMS over the part's "
        "vertices (1 sigma, from the information the measured points carry along the camera's "
        "rays; see weldcorr/registration/uncertainty.py; 0.14 mm is the 0.3 mm target over "
        "2.1, docs/registration.md)",
    )
    max_uncertainty_deg: float = Field(
        default=0.04, gt=0.0,
        description="largest predicted standard error of the correction's rotation (1 sigma, "
        "about the worst-held axis)",
    )
