"""Column names of the ``log.npz`` arrays (:mod:`uam_drake.logfile`), shared
by the simulated mission, the free camera and the deployment, so the same
quantity has the same names in every log.

Conventions: ASCII names, the unit in brackets at the end (``[-]`` for a
plain number, ``[0/1]`` for a flag), codes spelled out in parentheses.
Frames in Drake's monogram notation: W world, B the quadrotor base, C the
camera, Cd the desired camera pose, T the target; ``p_WC`` is C's position
in W, ``quat_WC`` its orientation (quaternion w, x, y, z), ``w_WB_W`` B's
angular velocity in W expressed in W, ``v_WB_B`` B's velocity expressed in
B.
"""

from uam_drake.control.estimator import (
    STATUS_ESTIMATION_FAILED, STATUS_INVALID_FEATURES, STATUS_OK,
    STATUS_REPEATED_FRAME, STATUS_SINGULAR)
from uam_drake.control.supervisor import PHASE_NAMES
from uam_drake.control.task_priority import (
    GLOBAL_FIELDS, LAW_CODES, LEVEL_FIELDS, MAX_LEVELS, TASK_CODES,
    TASK_VELOCITY_SLOTS)

NUM_ARM_JOINTS = 6
XYZ = ("x", "y", "z")
WXYZ = ("w", "x", "y", "z")


def _codes(mapping) -> str:
    return ", ".join(f"{int(code)} {name}" for name, code in mapping)


TIME = ["time [s]"]
PHASE = ["phase (" + _codes((n, i) for i, n in enumerate(PHASE_NAMES))
         + ")"]
ESTIMATOR_STATUS = ["estimator status (" + _codes((
    ("ok", STATUS_OK), ("invalid features", STATUS_INVALID_FEATURES),
    ("estimation failed", STATUS_ESTIMATION_FAILED),
    ("singular", STATUS_SINGULAR),
    ("repeated frame", STATUS_REPEATED_FRAME))) + ")"]
FOCAL_LENGTH_ESTIMATE = ["alpha_hat, focal length estimate [px]"]
FOCAL_LENGTH_TRUE = ["alpha, true focal length (zoom included) [px]"]
#: The estimator's ``intrinsics`` output: α̂, the principal point and the
#: distortion it works with (estimated, assumed or known), and their
#: standard deviations (``intrinsics_std``, 0 where held fixed).
INTRINSICS = ["alpha_hat [px]", "u0_hat [px]", "v0_hat [px]", "k1_hat [-]",
              "k2_hat [-]", "p1_hat [-]", "p2_hat [-]", "k3_hat [-]"]
INTRINSICS_STD = [name.replace("_hat", "_hat std") for name in INTRINSICS]

#: ``base_velocity_command``: ν of B expressed in B and the yaw rate.
BASE_COMMAND = ["v_WB_B.x [m/s]", "v_WB_B.y [m/s]", "v_WB_B.z [m/s]",
                "w_WB_B.z [rad/s]"]
#: ``arm_velocity_command``: the joint rates q̇_1…q̇_6.
ARM_COMMAND = [f"qdot_{i} [rad/s]" for i in range(1, NUM_ARM_JOINTS + 1)]
#: ``base_position`` (odometry): p_WB.
BASE_POSITION = [f"p_WB.{a} [m]" for a in XYZ]
#: ``base_attitude``: Drake's RollPitchYaw of B in W.
BASE_ATTITUDE = ["roll_WB [rad]", "pitch_WB [rad]", "yaw_WB [rad]"]
#: ``arm_position``: q_a.
ARM_POSITION = [f"q_{i} [rad]" for i in range(1, NUM_ARM_JOINTS + 1)]

#: The UAM model instance's MultibodyPlant state: quaternion floating base
#: (q_WB, p_WB), the arm angles, ω_WB and v_WB in W, the arm rates.
UAM_STATE = ([f"quat_WB.{a} [-]" for a in WXYZ] + BASE_POSITION
             + ARM_POSITION + [f"w_WB_W.{a} [rad/s]" for a in XYZ]
             + [f"v_WB_W.{a} [m/s]" for a in XYZ] + ARM_COMMAND)


def Pose(frame: str = "WC") -> list[str]:
    """A pose vector [p, quaternion wxyz] of ``frame`` (e.g. "WC", "TC")."""
    return ([f"p_{frame}.{a} [m]" for a in XYZ]
            + [f"quat_{frame}.{a} [-]" for a in WXYZ])


#: The camera twist [t; Ω] of C expressed in C (the servo's v_c).
CAMERA_TWIST = ([f"v_C.{a} [m/s]" for a in XYZ]
                + [f"w_C.{a} [rad/s]" for a in XYZ])

POSITION_ERROR = ["true camera position error |p_WC - p_WCd| [m]"]
ORIENTATION_ERROR = ["true camera orientation error, angle of R_CdC [rad]"]
#: The supervisor's ``camera_error_estimate`` (from the UPnP control
#: points; -1 while unknown).
ERROR_ESTIMATE = ["estimated camera position error (-1 unknown) [m]",
                  "estimated camera orientation error (-1 unknown) [rad]"]

#: ``mission_state`` (MissionState.FIELDS) with units.
MISSION_STATE = [
    PHASE[0], "waypoint index [-]", "in_view, consecutive valid frames [-]",
    "converged, consecutive frames under the thresholds [-]",
    "lost_time, since the marker was lost [s]",
    "servo_time, in servo + hold [s]", "hold_x [m]", "hold_y [m]",
    "hold_z [m]", "hold_yaw [rad]", "start_x [m]", "start_y [m]",
    "start_z [m]", "start_yaw [rad]", "success [0/1]", "aborted [0/1]",
    "time_to_target, mission time of convergence (-1 none) [s]",
    "last_z [m]", "still_time, descending without moving [s]",
    "hold_time, in the precision-hold phase [s]",
    "hold_start, mission time the precision hold began (-1 none) [s]",
    "land_stage, 0 stow / 1 return / 2 descend", "stage_time [s]",
    "blind_time, since the odometry last changed [s]",
    "blind_landing, landing without odometry [0/1]"]

CONTROLLER_FAULT = ["controller fault, command zeroed [0/1]"]
OBSTACLE_DISTANCE = ["distance from B to the nearest obstacle [m]"]
JOINT_LIMIT_VIOLATION = ["largest arm joint-limit violation [rad]"]
COLLISIONS = ["collision events so far [-]"]

TASK_TITLES = dict(I="safety", S="visual servo", G="CoG alignment",
                   L="joint limits", Σ="weighted sum of G and L")
_TASK_ASCII = {"Σ": "Sigma"}


def _task_codes() -> str:
    return _codes((_TASK_ASCII.get(n, n), c) for n, c in TASK_CODES.items())


def _level_column(level: int, field: str) -> str:
    prefix = f"level_{level}."
    return prefix + dict(
        task=f"task ({_task_codes()})", present="present [0/1]",
        error="error [task unit]",      # |sigma_S| for S, else scalar
    ).get(field, f"{field} [-]")     # rank, nullity, singular_value_i


_GLOBAL_UNITS = dict(
    law=f"law ({_codes(LAW_CODES.items())})",
    gamma="gamma, motion distribution [-]",
    servo_distance="servo_distance |c_1| [m]",
    obstacle_distance="obstacle_distance [m]",
    safety_engaged="safety_engaged [0/1]",
    safety_activation="safety_activation [0..1]",
    velocity_scale="velocity_scale [-]",
    acceleration_scale="acceleration_scale [-]",
    servo_ok="servo_ok [0/1]", fault="fault [0/1]")

#: The task-priority controller's ``diagnostics`` (UnpackDiagnostics):
#: MAX_LEVELS blocks of LEVEL_FIELDS (levels in the configured stack
#: order), then GLOBAL_FIELDS.
DIAGNOSTICS = ([_level_column(i + 1, f) for i in range(MAX_LEVELS)
                for f in LEVEL_FIELDS]
               + [_GLOBAL_UNITS[name] for name in GLOBAL_FIELDS])

#: Axis 1 of ``task_velocities`` (T, 5, 10): the task slots.
TASK_SLOTS = [f"{_TASK_ASCII.get(n, n)} ({TASK_TITLES[n]})"
              for n in TASK_VELOCITY_SLOTS]
#: Axis 2 of ``task_velocities``: the actuator velocities.
ACTUATOR_VELOCITIES = BASE_COMMAND + ARM_COMMAND
TASK_VELOCITIES_AXES = (
    "sample, task (" + ", ".join(TASK_SLOTS) + "), actuator velocity ("
    + ", ".join(ACTUATOR_VELOCITIES) + "); each task's term "
    "N J^# sigma of the command, before the bounds, zero for absent tasks")

CONTROL_POINTS = [f"c_{j}" for j in range(1, 5)]
PIXEL_UV = ["u [px]", "v [px]"]


def FeatureNames(point_names) -> tuple[list[str], list[str]]:
    """(features columns, visibility columns) for points named
    ``point_names``: features are [u_1, v_1, u_2, …] [px], visibility one
    flag per point."""
    features = [f"{p}.{c} [px]" for p in point_names for c in ("u", "v")]
    visibility = [f"{p} seen [0/1]" for p in point_names]
    return features, visibility


#: Corner names of an ArUco marker, OpenCV order.
CORNERS = ("tl", "tr", "br", "bl")


def RigPointNames(marker_ids) -> list[str]:
    """``m<id>.<corner>`` for the rig corners in RigPoints order (by marker
    id, then top-left, top-right, bottom-right, bottom-left)."""
    return [f"m{i}.{c}" for i in marker_ids for c in CORNERS]


def TargetPointNames(p_T, planar_marker_id: int = None) -> list[str]:
    """Names of the target points ``p_T`` (N, 3): the rig corners
    (:func:`RigPointNames`) when ``p_T`` is the rig's, the planar-marker
    mode's virtual points ``m<id>.virtual_<i>`` with ``planar_marker_id``,
    else ``p_<i>``."""
    import numpy as np

    from uam_drake.vision.target import RigMarkerIds, RigPoints
    p_T = np.asarray(p_T, dtype=float).reshape(-1, 3)
    if planar_marker_id is not None:
        return [f"m{planar_marker_id}.virtual_{i + 1}"
                for i in range(len(p_T))]
    rig = RigPoints()
    if p_T.shape == rig.shape and np.allclose(p_T, rig):
        return RigPointNames(RigMarkerIds())
    return [f"p_{i + 1}" for i in range(len(p_T))]

#: Axes of ``control_point_pixels`` (T, 4, 2).
CONTROL_POINT_PIXELS_AXES = (
    "sample, UPnP control point (c_1, c_2, c_3, c_4), (u, v) [px]: the "
    "true image with the true focal length, NaN behind the camera")
