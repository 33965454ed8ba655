"""Configuration of perception: the true camera, the target points, where
the image features come from (the feature source, the detector's corner
refinement, the zoom and occlusion between camera and detector) and the
focal-length and lens filters. Every field carries its unit and meaning
in the comment beside it; the ``Validate*`` functions raise ScenarioError
naming the key (``prefix.field``). Imports only the bottom of the package and its lens model.

Frames: T target, C camera optical frame (z out of the lens, x right,
y down)."""

import math
from dataclasses import dataclass, field

import numpy as np

from uam_drake.errors import Require
from uam_drake.vision.lens import (
    DISTORTION_SIZE, fold_radius, folds_inside_image)


@dataclass
class CameraIntrinsics:
    """The true camera: a pinhole with square pixels behind a lens with
    OpenCV's distortion (uam_drake.vision.lens). The simulated camera
    reads all of it; the controller reads only the image size, unless
    ``servo.intrinsics`` is "known" (the calibrated reference)."""

    # Image width [px].
    width: int = 640
    # Image height [px].
    height: int = 480
    # True focal length α [px] (a 10 mm lens on 12.5 µm pixels, as in
    # the paper's Sec. V-A).
    focal_length: float = 800.0
    # Principal point (u0, v0) [px], pixel centres at integers; the image
    # centre ((width − 1)/2, (height − 1)/2) by default.
    principal_point: list[float] = field(
        default_factory=lambda: [319.5, 239.5])
    # Lens distortion [k1, k2, p1, p2, k3] (OpenCV's order and model, on
    # normalized coordinates; dimensionless); zeros: an ideal pinhole.
    distortion: list[float] = field(
        default_factory=lambda: [0.0, 0.0, 0.0, 0.0, 0.0])

    def ImageCentre(self) -> list[float]:
        """((width − 1)/2, (height − 1)/2) [px]: all the uncalibrated
        controller assumes of the principal point."""
        return [(self.width - 1) / 2.0, (self.height - 1) / 2.0]


@dataclass
class TargetConfig:
    """The 3-D target points (non-planar; uncalibrated PnP needs ≥ 6)."""

    # "random": `num_points` points uniform in a box of half extents
    # `half_extent` about T's origin, drawn from the scenario seed (the
    # paper's "random set of target features"); "points": use `points`;
    # "rig": the corners of the ArUco target rig (uam_drake.vision.target).
    kind: str = "random"
    # Number of random points (≥ 6).
    num_points: int = 20
    # Half extents of the random-point box along T's x, y, z [m].
    half_extent: list[float] = field(default_factory=lambda: [0.1, 0.1, 0.1])
    # Explicit points in T [m] for kind "points"; one [x, y, z] per point.
    points: list[list[float]] = field(default_factory=list)

    def Points(self, seed: int) -> np.ndarray:
        """Returns the (N, 3) target points in T [m]."""
        if self.kind == "points":
            return np.asarray(self.points, dtype=float).reshape(-1, 3)
        if self.kind == "rig":
            from uam_drake.vision.target import RigPoints
            return RigPoints()
        rng = np.random.default_rng([seed, 0x7A67])
        return rng.uniform(-1.0, 1.0, (self.num_points, 3)) * np.asarray(
            self.half_extent, dtype=float)


@dataclass
class FocalFilterConfig:
    """The scalar Kalman filter on α with innovation gating (beyond the
    paper); see uam_drake.vision.upnp.FocalLengthFilter."""

    # Initial standard deviation of α̂, as a fraction of the initial value.
    initial_std_fraction: float = 0.5
    # Floor of the random-walk standard deviation of α per √s, as a
    # fraction of α (the adapted value takes over when α truly varies).
    process_std_fraction: float = 0.002
    # Rate of the covariance-matching adaptation of the process noise, in
    # (0, 1]; 0 switches the adaptation off.
    adapt_rate: float = 0.1
    # Innovation power the adaptation leaves to noise, in units of the
    # innovation's expected variance, ≥ 1 [-]: an average of a few squared
    # innovations exceeds 1 by chance about half the time, and read as α
    # varying, that kept a steady α̂ jittering; a true zoom's innovations
    # pass 2 within a few frames.
    adapt_margin: float = 2.0
    # Measurement standard deviation as a fraction of α, used when the
    # refinement gives no covariance.
    measurement_std_fraction: float = 0.03
    # Innovations beyond this many standard deviations are rejected.
    gate_sigma: float = 4.0
    # After this many consecutive rejections the filter re-initializes on the
    # newest measurement (follows a genuine step such as a zoom).
    reset_after: int = 3


@dataclass
class LensFilterConfig:
    """Self-calibration of the lens in the loop (servo.intrinsics
    "estimate"; uam_drake.vision.self_calibration): the prior on the
    principal point and the distortion, their random walk, the corner-noise
    estimate and the per-frame fit."""

    # Prior standard deviation of u0 and v0 about the image centre [px].
    principal_point_std: float = 30.0
    # Prior standard deviations of [k1, k2, p1, p2, k3] about zero [-];
    # 0 holds a coefficient at zero (not estimated). Wide enough for the
    # published calibrations of real cameras (a Kinect's k2 −0.95, k3
    # 1.16).
    distortion_std: list[float] = field(
        default_factory=lambda: [0.5, 1.0, 0.01, 0.01, 0.5])
    # Random walk of u0 and v0 [px/√s] (a fixed lens: small, so the
    # filter keeps listening).
    principal_point_process_std: float = 0.05
    # Random walk of [k1, k2, p1, p2, k3] [1/√s].
    distortion_process_std: list[float] = field(
        default_factory=lambda: [1e-3, 1e-3, 1e-5, 1e-5, 1e-3])
    # Corner noise assumed before the first frame [px].
    initial_pixel_std: float = 1.0
    # Floor of the corner-noise estimate [px] (keeps one frame from
    # claiming more than the detector can give).
    pixel_std_floor: float = 0.05
    # Rate of the exponential average of the corner noise, in (0, 1].
    pixel_variance_rate: float = 0.1
    # A frame whose lens lies beyond this many standard deviations of the
    # filter's prediction is not taken (its pose is refit through the
    # predicted lens).
    gate_sigma: float = 8.0
    # After this many consecutive frames gated out, the filter starts
    # again from its prior on the newest frame (an early view of a few
    # corners can leave it confident of a wrong lens).
    reset_after: int = 3
    # A frame updates the lens only when its corners moved this much (RMS)
    # since the last frame that did [px]: a camera holding still (the
    # detector's corners steady to a tenth of a pixel) would otherwise
    # count one view's detector errors again every frame; independent
    # pixel noise of half a pixel or more counts as new every frame.
    keyframe_motion: float = 0.5
    # Fewest corners from which a frame updates the lens (below, the frame
    # fits pose and α through the current lens): the 7 lens parameters on
    # top of pose and α need more than UPnP's 6 points.
    min_points: int = 12
    # Levenberg–Marquardt iterations of one frame's fit.
    iterations: int = 10
    # Relative step below which the fit stops [-].
    tolerance: float = 1e-6
    # Initial Levenberg–Marquardt damping, relative to the Hessian's
    # diagonal [-].
    initial_damping: float = 1e-6


def ValidateLensFilterConfig(c: LensFilterConfig, p: str = "servo.lens"):
    Require(math.isfinite(c.principal_point_std)
            and c.principal_point_std >= 0, f"{p}.principal_point_std",
            "must be finite and ≥ 0 [px]")
    for name in ("distortion_std", "distortion_process_std"):
        values = getattr(c, name)
        Require(len(values) == DISTORTION_SIZE, f"{p}.{name}",
                f"needs {DISTORTION_SIZE} entries [k1, k2, p1, p2, k3], "
                f"got {len(values)}")
        Require(all(math.isfinite(x) and x >= 0 for x in values),
                f"{p}.{name}", "must be finite and ≥ 0")
    Require(math.isfinite(c.principal_point_process_std)
            and c.principal_point_process_std >= 0,
            f"{p}.principal_point_process_std", "must be finite and ≥ 0")
    Require(math.isfinite(c.initial_pixel_std) and c.initial_pixel_std > 0,
            f"{p}.initial_pixel_std", "must be positive [px]")
    Require(math.isfinite(c.pixel_std_floor) and c.pixel_std_floor > 0,
            f"{p}.pixel_std_floor", "must be positive [px]")
    Require(0 < c.pixel_variance_rate <= 1, f"{p}.pixel_variance_rate",
            "must be in (0, 1]")
    Require(c.gate_sigma > 0, f"{p}.gate_sigma", "must be positive")
    Require(c.reset_after >= 1, f"{p}.reset_after", "must be ≥ 1")
    Require(c.min_points >= 6, f"{p}.min_points", "must be ≥ 6")
    Require(math.isfinite(c.keyframe_motion) and c.keyframe_motion >= 0,
            f"{p}.keyframe_motion", "must be finite and ≥ 0 [px]")
    Require(1 <= c.iterations <= 100, f"{p}.iterations",
            "must be in [1, 100]")
    Require(0 < c.tolerance < 1, f"{p}.tolerance", "must be in (0, 1)")
    Require(0 < c.initial_damping < 1, f"{p}.initial_damping",
            "must be in (0, 1)")


def ValidateCameraIntrinsics(c: CameraIntrinsics, p: str = "camera"):
    Require(c.width > 0, f"{p}.width", f"must be positive, got {c.width}")
    Require(c.height > 0, f"{p}.height",
            f"must be positive, got {c.height}")
    Require(c.focal_length > 0, f"{p}.focal_length",
            f"must be positive, got {c.focal_length}")
    Require(len(c.principal_point) == 2, f"{p}.principal_point",
            "needs 2 entries (u0, v0)")
    u0, v0 = c.principal_point
    Require(math.isfinite(u0) and math.isfinite(v0)
            and 0.0 <= u0 <= c.width - 1 and 0.0 <= v0 <= c.height - 1,
            f"{p}.principal_point",
            f"must lie inside the {c.width} × {c.height} image, got "
            f"[{u0}, {v0}]")
    Require(len(c.distortion) == DISTORTION_SIZE, f"{p}.distortion",
            f"needs {DISTORTION_SIZE} entries [k1, k2, p1, p2, k3] "
            f"(OpenCV's order), got {len(c.distortion)}")
    Require(all(math.isfinite(x) for x in c.distortion), f"{p}.distortion",
            "must be finite")
    Require(not folds_inside_image(c.width, c.height, c.focal_length,
                                   c.principal_point, c.distortion),
            f"{p}.distortion",
            f"its radial map folds back inside the image (at the "
            f"undistorted radius {fold_radius(c.distortion):.3g}): no lens "
            f"images like that; check the signs and the order "
            f"[k1, k2, p1, p2, k3]")


def ValidateTargetConfig(t: TargetConfig, p: str = "target"):
    Require(t.kind in ("random", "points", "rig"), f"{p}.kind",
            f"must be 'random', 'points' or 'rig', got '{t.kind}'")
    if t.kind == "random":
        Require(t.num_points >= 6, f"{p}.num_points",
                f"uncalibrated PnP needs at least 6 points, "
                f"got {t.num_points}")
        Require(len(t.half_extent) == 3 and min(t.half_extent) > 0,
                f"{p}.half_extent", "needs 3 positive entries [m]")
    elif t.kind == "points":
        Require(len(t.points) >= 6, f"{p}.points",
                f"needs at least 6 points, got {len(t.points)}")
        for i, point in enumerate(t.points):
            Require(len(point) == 3, f"{p}.points[{i}]",
                    f"needs 3 entries, got {len(point)}")


def ValidateFocalFilterConfig(f: FocalFilterConfig, p: str = "servo.filter"):
    Require(f.initial_std_fraction > 0, f"{p}.initial_std_fraction",
            "must be positive")
    Require(f.process_std_fraction >= 0, f"{p}.process_std_fraction",
            "must be ≥ 0")
    Require(f.measurement_std_fraction > 0, f"{p}.measurement_std_fraction",
            "must be positive")
    Require(0 <= f.adapt_rate <= 1, f"{p}.adapt_rate", "must be in [0, 1]")
    Require(math.isfinite(f.adapt_margin) and f.adapt_margin >= 1,
            f"{p}.adapt_margin", "must be finite and ≥ 1")
    Require(f.gate_sigma > 0, f"{p}.gate_sigma", "must be positive")
    Require(f.reset_after >= 1, f"{p}.reset_after", "must be ≥ 1")


@dataclass
class ZoomConfig:
    """An unaccounted zoom applied to the camera image
    (uam_drake.sensors.zoom_lens)."""

    # "none", "step", "ramp" or "sine".
    profile: str = "none"
    # When the zoom starts [s].
    start_time: float = 10.0
    # Zoom factor: the final one for step and ramp, the peak 1 + (f − 1)
    # of the sine.
    factor: float = 1.2
    # Ramp duration [s].
    duration: float = 5.0
    # Sine period [s].
    period: float = 10.0


@dataclass
class VisionConfig:
    """Where the image features come from."""

    # "ground_truth": true projection of the target points plus noise (the
    # motion-capture stand-in); "rendered": the VTK camera and the ArUco
    # detector on the target rig; "planar_marker": the paper's own mode, one
    # planar marker plus virtual 3-D features (needs an intrinsic guess).
    feature_source: str = "ground_truth"
    # Corner refinement of the detector: "edges" (this project's edge-line
    # fit), or OpenCV's "subpix", "contour", "apriltag", "none".
    corner_refinement: str = "edges"
    # Marker id of the planar-marker mode.
    planar_marker_id: int = 7
    # The zoom lens between camera and detector (rendered sources only).
    zoom: ZoomConfig = field(default_factory=ZoomConfig)
    # A total occlusion of the target (a fault injection): from this time
    # [s] (negative: none) for `occlusion_duration` [s] no feature is seen.
    occlusion_start: float = -1.0
    # Length of the occlusion [s].
    occlusion_duration: float = 0.0


def ValidateVisionConfig(v: VisionConfig, p: str = "vision"):
    """Also normalizes ``feature_source`` (both spellings, as on the command
    line: "ground-truth" is "ground_truth")."""
    v.feature_source = v.feature_source.replace("-", "_")
    Require(v.feature_source in ("ground_truth", "rendered",
                                 "planar_marker"), f"{p}.feature_source",
            "must be 'ground_truth', 'rendered' or 'planar_marker', got "
            f"'{v.feature_source}'")
    Require(v.corner_refinement in ("edges", "subpix", "contour",
                                    "apriltag", "none"),
            f"{p}.corner_refinement",
            f"unknown refinement '{v.corner_refinement}'")
    z = v.zoom
    Require(z.profile in ("none", "step", "ramp", "sine"),
            f"{p}.zoom.profile",
            f"must be none, step, ramp or sine, got '{z.profile}'")
    Require(0.2 < z.factor < 5.0, f"{p}.zoom.factor",
            f"must be in (0.2, 5), got {z.factor}")
    Require(z.duration > 0, f"{p}.zoom.duration", "must be positive")
    Require(v.occlusion_duration >= 0, f"{p}.occlusion_duration",
            "must be ≥ 0")
    Require(z.period > 0, f"{p}.zoom.period", "must be positive")
