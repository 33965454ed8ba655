"""Configuration of the image-based servo law (read by the servo estimator,
uam_drake.control.estimator, and the free camera's servo); the task-priority
controller's is in :mod:`.task_priority_config`, the mission supervisor's
and the success thresholds in :mod:`.supervisor_config` (re-exported here,
deprecated, for the old import path). Every field carries its unit and
meaning in the comment beside it; the ``Validate*`` functions raise
ScenarioError naming the key. The period is not here: every system of the
controller half runs at the camera period. Imports only the bottom of the
package and the configuration of perception.

Frames: T target, C camera optical frame. Poses are written ``X_TC`` = pose
of C in T."""

import math
from dataclasses import dataclass, field

from uam_drake.control.supervisor_config import (  # noqa: F401 (deprecated)
    MissionConfig, SuccessCriteria, ValidateMissionConfig,
    ValidateSuccessCriteria)
from uam_drake.errors import Require
from uam_drake.geometry import CheckPose, Pose
from uam_drake.vision.config import (
    FocalFilterConfig, LensFilterConfig, ValidateFocalFilterConfig,
    ValidateLensFilterConfig)

# What the estimator knows of the camera (servo.intrinsics).
INTRINSICS_MODES = ("estimate", "centre", "known")


@dataclass
class AdaptiveGainConfig:
    """An adaptive servo gain λ(‖e‖∞) = (λ0 − λ∞)·exp(−λ'0 ‖e‖∞ / (λ0 −
    λ∞)) + λ∞ on the image error e [px] in the manner of ViSP's
    vpAdaptiveGain (uam_drake.control.uibvs.adaptive_gain): high near the
    goal, lower far from it. Off by default (the constant ``servo.gain``)."""

    # On: λ(‖e‖∞) replaces ``servo.gain``.
    enabled: bool = False
    # λ0 = λ(0) [1/s], the gain at the goal.
    gain_at_zero: float = 2.0
    # λ∞ [1/s], the gain far from the goal (λ0 ≥ λ∞).
    gain_at_infinity: float = 0.5
    # λ'0 [1/(s·px)]: how fast λ falls from λ0 as ‖e‖∞ grows (the slope
    # dλ/d‖e‖∞ at 0 is −λ'0, as ViSP's "slope at zero").
    slope_at_zero: float = 0.05


@dataclass
class ServoConfig:
    """The image-based servo law v_c = −Λ J⁺ e (Eq. 9). It runs at the
    camera period (1/``station.camera_rate`` in a mission,
    1/``free_camera.camera_rate`` in the free-camera experiment)."""

    # "uibvs": uncalibrated (UPnP + Eq. 8); "classical": classical IBVS
    # with the fixed focal length `assumed_focal_length`.
    method: str = "uibvs"
    # Λ_S = gain · I [1/s] (the paper's Sec. V-A uses 0.125).
    gain: float = 0.125
    # α0 [px]: classical IBVS's fixed focal length, and UIBVS's initial
    # value of α̂ (s* starts from it; the filter starts from it).
    assumed_focal_length: float = 800.0
    # Desired camera pose X_TCd: pose of the camera in the target frame at
    # the goal.
    desired_camera_pose: Pose = field(default_factory=lambda: Pose(
        translation=[0.0, 0.0, 0.5], rpy_deg=[180.0, 0.0, 0.0]))
    # "reproject": s* is the desired pose projected with the current α̂
    # (α0 for classical IBVS), as in the paper; "teach": s* is the image
    # the real camera sees at the desired pose (teach-by-showing).
    desired_features: str = "reproject"
    # Classical IBVS depth in its interaction matrix: "pnp" (calibrated PnP
    # with α0), "ground_truth" (ground-truth depths), or "desired" (depths at the
    # desired pose, constant).
    classical_depth: str = "pnp"
    # Gauss–Newton refinement of (pose, α) after UPnP (beyond the paper);
    # false needs intrinsics "centre" or "known" (the lens is estimated
    # by a refinement), and a known distortion is always fitted through.
    refine: bool = True
    # Kalman filter on α̂ (beyond the paper).
    focal_filter: bool = True
    # Parameters of the focal-length filter.
    filter: FocalFilterConfig = field(default_factory=FocalFilterConfig)
    # What the estimator is told of the camera besides the image size:
    # "estimate" (α, the principal point and the distortion estimated in
    # the loop, from the image centre and no distortion), "centre" (the
    # principal point taken as the image centre, no distortion; only α
    # estimated, as in the paper) or "known" (the true camera's principal
    # point, distortion and focal length: the calibrated reference; α is
    # still filtered from there).
    intrinsics: str = "estimate"
    # The lens filter of "estimate".
    lens: LensFilterConfig = field(default_factory=LensFilterConfig)
    # Linear speed limit on the commanded camera twist [m/s]; the whole
    # twist is scaled (direction kept) to respect both limits.
    max_linear_speed: float = 1.0
    # Angular speed limit on the commanded camera twist [rad/s].
    max_angular_speed: float = 1.0
    # Optional adaptive gain λ(‖e‖∞) instead of the constant `gain`.
    adaptive_gain: AdaptiveGainConfig = field(
        default_factory=AdaptiveGainConfig)
    # Latency compensation (UIBVS): the features are stamped at the
    # frame's exposure; predict the control points from the exposure to
    # the time the command reaches the station with the last commanded
    # twist (false: use them as they are).
    latency_compensation: bool = False
    # Outlier screening: after the fit, a seen point whose reprojection
    # residual exceeds this many pixels (and 5 times the median residual,
    # and half the largest) is left out and the frame fitted again without
    # it (a false detection); 0 switches the screening off [px].
    outlier_threshold: float = 10.0
    # With the lens estimated, the screening's bound is also at most this
    # many times the corner noise the lens filter has measured (and at
    # least OUTLIER_FLOOR px): a quad off by a few pixels on a detector
    # steady to a tenth of one is a false detection too; 0 keeps the fixed
    # threshold alone [-].
    outlier_noise_factor: float = 10.0


def ValidateServoConfig(v: ServoConfig, p: str = "servo"):
    Require(v.method in ("uibvs", "classical"), f"{p}.method",
            f"must be 'uibvs' or 'classical', got '{v.method}'")
    Require(v.gain > 0, f"{p}.gain", f"must be positive, got {v.gain}")
    Require(v.assumed_focal_length > 0, f"{p}.assumed_focal_length",
            "must be positive")
    CheckPose(v.desired_camera_pose, f"{p}.desired_camera_pose")
    Require(v.desired_features in ("reproject", "teach"),
            f"{p}.desired_features",
            f"must be 'reproject' or 'teach', got '{v.desired_features}'")
    Require(v.classical_depth in ("pnp", "ground_truth", "desired"),
            f"{p}.classical_depth",
            f"must be 'pnp', 'ground_truth' or 'desired', got "
            f"'{v.classical_depth}'")
    Require(v.max_linear_speed > 0, f"{p}.max_linear_speed",
            "must be positive")
    Require(v.max_angular_speed > 0, f"{p}.max_angular_speed",
            "must be positive")
    ValidateFocalFilterConfig(v.filter, f"{p}.filter")
    Require(v.intrinsics in INTRINSICS_MODES, f"{p}.intrinsics",
            f"must be one of {', '.join(INTRINSICS_MODES)}, got "
            f"'{v.intrinsics}'")
    ValidateLensFilterConfig(v.lens, f"{p}.lens")
    Require(v.refine or v.intrinsics != "estimate", f"{p}.refine",
            "false runs UPnP alone, which cannot estimate the lens: set "
            "servo.intrinsics to 'centre' (the paper's raw UIBVS) or "
            "'known'")
    ValidateAdaptiveGainConfig(v.adaptive_gain, f"{p}.adaptive_gain")
    Require(0 <= v.outlier_threshold < math.inf, f"{p}.outlier_threshold",
            f"must be finite and ≥ 0 [px] (0: no screening), got "
            f"{v.outlier_threshold}")
    Require(0 <= v.outlier_noise_factor < math.inf,
            f"{p}.outlier_noise_factor",
            f"must be finite and ≥ 0 (0: the fixed threshold alone), got "
            f"{v.outlier_noise_factor}")


def ValidateAdaptiveGainConfig(a: AdaptiveGainConfig,
                               p: str = "servo.adaptive_gain"):
    Require(a.gain_at_infinity > 0, f"{p}.gain_at_infinity",
            f"must be positive, got {a.gain_at_infinity}")
    Require(a.gain_at_zero >= a.gain_at_infinity, f"{p}.gain_at_zero",
            f"must be ≥ gain_at_infinity ({a.gain_at_infinity}), got "
            f"{a.gain_at_zero}")
    Require(a.slope_at_zero >= 0, f"{p}.slope_at_zero",
            f"must be ≥ 0, got {a.slope_at_zero}")
