"""Configuration of the free-flying camera experiment. Every field carries
its unit and meaning in the comment beside it;
:func:`ValidateFreeCameraConfig` raises ScenarioError naming the key.
Imports only the bottom of the package."""

import math
from dataclasses import dataclass, field

from uam_drake.errors import Require
from uam_drake.geometry import CheckPose, Pose


@dataclass
class FreeCameraConfig:
    """The free-flying camera experiment (paper Sec. V-A): a 6-DoF
    kinematic camera that integrates the commanded twist."""

    # Initial camera pose X_TC0.
    initial_pose: Pose = field(default_factory=lambda: Pose(
        translation=[0.15, -0.1, 0.85], rpy_deg=[-170.0, 8.0, 35.0]))
    # Simulated duration [s] (the paper's Sec. V-A uses 50).
    duration: float = 50.0
    # Camera frame rate [Hz]: the one rate of the experiment (the feature
    # source and the servo run at its period; the paper's Sec. V-A uses
    # 0.1 s).
    camera_rate: float = 10.0


def ValidateFreeCameraConfig(f: FreeCameraConfig, p: str = "free_camera"):
    CheckPose(f.initial_pose, f"{p}.initial_pose")
    Require(0 < f.duration < math.inf, f"{p}.duration",
            f"must be a finite number of seconds > 0, got {f.duration}")
    Require(f.camera_rate > 0, f"{p}.camera_rate", "must be positive")
