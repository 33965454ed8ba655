"""Where a mission sends the vehicle, checked before flight.

The mission flies B to a few points it is given: the take-off point above
the start (``mission.takeoff_altitude``), the approach waypoints
(``mission.waypoints``), the servo's goal (the desired camera pose
X_WCd = X_WT X_TCd, ``station.target_pose`` ∘ ``servo.desired_camera_pose``,
and the base pose X_WB = X_WCd X_BC⁻¹ the arm reaches it from at its
initial configuration, as the sweep's RandomMission draws goals) and,
for the landing, back over the start (``station.initial_base_position``).
:func:`CheckFlightBounds` refuses, with a one-line ScenarioError naming
the key, any of them that lies

- under the ground: B lower than ``mission.flight_volume.min_height``
  (a landed start excepted), the camera's goal lower than
  ``camera_clearance``;
- outside the flight volume (``mission.flight_volume``: a given box, or
  the box around the rig, the start included);
- too near the target rig: B closer than ``rig_clearance`` to its cube,
  the camera's goal closer than ``camera_clearance``;
- too near a static obstacle (``station.obstacles`` that neither appear,
  disappear nor move): B closer than the safety task's inflation radius
  r_I (``controller.safety.inflation_radius``), which it is never to
  enter, less the distance within which the point counts as reached (a
  waypoint's ``mission.waypoint_tolerance``, the start's
  ``mission.landing_tolerance``); the camera's goal closer than
  ``camera_clearance``. A scheduled
  obstacle is the safety task's to handle in flight.

The routes between the points are not checked: the safety task keeps B
out of r_I on the way. The distances are the shapes' signed distance
functions (negative inside), plain numpy.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw

from uam_drake.errors import ScenarioError
from uam_drake.model import LANDED_HEIGHT

__all__ = ["CheckFlightBounds", "FlightBox", "GoalPoses", "MissionPoints",
           "RigBox", "ShapeSignedDistance"]

# The shipped rig, whose cube (uam_drake.vision.target) the check knows;
# another target model is not checked against.
SHIPPED_RIG = "package://uam_drake/target_rig.sdf"


# ----------------------------------------------------------------------------
# Signed distances (negative inside), in the shape's frame G.

def box_signed_distance(p_G, half) -> float:
    """Signed distance of ``p_G`` from the box of half-sizes ``half``
    centred at G's origin."""
    q = np.abs(np.asarray(p_G, float)) - np.asarray(half, float)
    return float(np.linalg.norm(np.maximum(q, 0.0)) + min(q.max(), 0.0))


def sphere_signed_distance(p_G, radius) -> float:
    return float(np.linalg.norm(p_G) - radius)


def cylinder_signed_distance(p_G, radius, length) -> float:
    """Signed distance from the cylinder of ``radius`` and ``length`` about
    G's z axis, centred at G's origin."""
    p_G = np.asarray(p_G, float)
    q = np.array([np.hypot(p_G[0], p_G[1]) - radius,
                  abs(p_G[2]) - 0.5 * length])
    return float(np.linalg.norm(np.maximum(q, 0.0)) + min(q.max(), 0.0))


def ShapeSignedDistance(p_W, shape: str, size, X_WG: RigidTransform
                        ) -> float:
    """Signed distance [m] of the point ``p_W`` from a "box" ([x, y, z]
    sizes), "sphere" ([radius]) or "cylinder" ([radius, length], axis z_G)
    posed at X_WG."""
    p_G = X_WG.inverse().multiply(np.asarray(p_W, float))
    if shape == "box":
        return box_signed_distance(p_G, 0.5 * np.asarray(size, float))
    if shape == "sphere":
        return sphere_signed_distance(p_G, size[0])
    if shape == "cylinder":
        return cylinder_signed_distance(p_G, size[0], size[1])
    raise ValueError(f"unknown shape {shape!r}")


def RigBox(X_WT: RigidTransform):
    """(X_WR, sizes): the rig's cube, a CUBE_SIDE box yawed 45° about z_T
    with its base on T's origin (as target_rig.sdf's collision box)."""
    from uam_drake.vision.target import CUBE_SIDE
    X_TR = RigidTransform(RollPitchYaw(0.0, 0.0, np.pi / 4),
                          [0.0, 0.0, CUBE_SIDE / 2])
    return X_WT.multiply(X_TR), [CUBE_SIDE] * 3


# ----------------------------------------------------------------------------
# The points a mission is sent to.

_X_BC_CACHE = {}


def CameraInBody(uam_model: str, initial_arm_position_deg) -> RigidTransform:
    """X_BC with the arm at its initial configuration (the given joints
    [deg] clipped to the limits, or mid-range), from the controller's
    model (remembered per model and configuration)."""
    key = (uam_model, tuple(initial_arm_position_deg))
    if key not in _X_BC_CACHE:
        from uam_drake.control.tasks import UamKinematics
        kinematics = UamKinematics(uam_model)
        lower, upper = kinematics.lower, kinematics.upper
        q = (np.clip(np.deg2rad(initial_arm_position_deg), lower, upper)
             if len(initial_arm_position_deg) else 0.5 * (lower + upper))
        _X_BC_CACHE[key] = kinematics.camera_pose(q)
    return _X_BC_CACHE[key]


def GoalPoses(scenario):
    """(X_WCd, X_WB): the camera's goal and the base pose the arm reaches
    it from at its initial configuration."""
    X_WT = scenario.station.target_pose.ToRigidTransform()
    X_WCd = X_WT.multiply(
        scenario.servo.desired_camera_pose.ToRigidTransform())
    X_BC = CameraInBody(scenario.station.uam_model,
                        scenario.station.initial_arm_position_deg)
    return X_WCd, X_WCd.multiply(X_BC.inverse())


@dataclass
class MissionPoint:
    """A point the mission sends the vehicle to."""

    key: str            # the scenario key that sets it
    what: str           # what it is, for the message
    p_W: np.ndarray     # (3,) [m]
    camera: bool        # the camera's point (else B's)
    landed: bool = False  # a start on the ground (no height check)
    # B counts as there within this distance [m], so only r_I − reach of
    # clearance from an obstacle is needed to get there outside r_I.
    reach: float = 0.0


def MissionPoints(scenario) -> list[MissionPoint]:
    """The points :func:`CheckFlightBounds` checks, in flight order."""
    st, mission = scenario.station, scenario.mission
    p0 = np.array(st.initial_base_position, float)
    landed = st.start == "landed"
    if landed:
        p0[2] = LANDED_HEIGHT
    points = [MissionPoint("station.initial_base_position",
                           "the start (and the landing's return)", p0, False,
                           landed, mission.landing_tolerance),
              MissionPoint("mission.takeoff_altitude", "the take-off point",
                           p0 + [0.0, 0.0, mission.takeoff_altitude], False)]
    for i, w in enumerate(mission.waypoints):
        points.append(MissionPoint(f"mission.waypoints[{i}]",
                                   f"waypoint {i}", np.array(w, float),
                                   False, reach=mission.waypoint_tolerance))
    X_WCd, X_WB = GoalPoses(scenario)
    points += [MissionPoint("servo.desired_camera_pose",
                            "the camera's goal", X_WCd.translation(), True),
               MissionPoint("servo.desired_camera_pose",
                            "the base pose the arm reaches the camera's goal "
                            "from", X_WB.translation(), False)]
    return points


def FlightBox(scenario):
    """(lower, upper) (3,) each: ``mission.flight_volume``'s box, or the
    rig's origin ± its half width horizontally, from the ground to its
    ceiling."""
    volume = scenario.mission.flight_volume
    if volume.lower:
        return (np.array(volume.lower, float), np.array(volume.upper, float))
    rig = np.array(scenario.station.target_pose.translation[:2], float)
    return (np.r_[rig - volume.half_width, 0.0],
            np.r_[rig + volume.half_width, volume.ceiling])


def _fmt(p) -> str:
    return "[" + ", ".join(f"{v:.3g}" for v in p) + "]"


def _depth(d) -> str:
    return f"{d:.3g} m from" if d >= 0 else f"{-d:.3g} m inside"


def CheckFlightBounds(scenario) -> None:
    """Raises ScenarioError naming the key of the first point of
    :func:`MissionPoints` that lies under the ground, outside the flight
    volume, too near the rig or too near a static obstacle (see the module
    docstring). The scenario's sections must be valid already."""
    volume = scenario.mission.flight_volume
    where = "mission.flight_volume"
    lower, upper = FlightBox(scenario)
    box = (f"{where} {_fmt(lower)} … {_fmt(upper)} m" if volume.lower else
           f"the {where} box {_fmt(lower)} … {_fmt(upper)} m (the rig "
           f"± half_width = {volume.half_width:g} m, up to ceiling = "
           f"{volume.ceiling:g} m)")
    rig = None
    if scenario.station.target_model == SHIPPED_RIG:
        rig = RigBox(scenario.station.target_pose.ToRigidTransform())
    r_I = scenario.controller.safety.inflation_radius
    obstacles = [(i, o) for i, o in enumerate(scenario.station.obstacles)
                 if not o.scheduled()]
    for point in MissionPoints(scenario):
        p = point.p_W

        def refuse(message):
            raise ScenarioError(f"'{point.key}': {point.what} {_fmt(p)} m "
                                f"{message}")
        floor = volume.camera_clearance if point.camera else volume.min_height
        if not point.landed and p[2] < floor:
            refuse(f"is {floor - p[2]:.3g} m too low: "
                   f"{where}.{'camera_clearance' if point.camera else 'min_height'}"
                   f" = {floor:g} m above the ground")
        inside = (p >= lower) & (p <= upper)
        if point.landed:
            inside[2] = True
        if not inside.all():
            refuse(f"lies outside {box}")
        if rig is not None:
            clear = (volume.camera_clearance if point.camera
                     else volume.rig_clearance)
            d = ShapeSignedDistance(p, "box", rig[1], rig[0])
            if d < clear:
                refuse(f"is {_depth(d)} the target rig's surface, under "
                       f"{where}.{'camera_clearance' if point.camera else 'rig_clearance'}"
                       f" = {clear:g} m")
        for i, o in obstacles:
            clear = (volume.camera_clearance if point.camera
                     else max(r_I - point.reach, 0.0))
            d = ShapeSignedDistance(p, o.shape, o.size,
                                    o.pose.ToRigidTransform())
            if d < clear:
                refuse(f"is {_depth(d)} station.obstacles[{i}]'s surface, "
                       + (f"under {where}.camera_clearance = {clear:g} m"
                          if point.camera else
                          f"so B cannot come within {point.reach:g} m of it "
                          f"outside the inflation radius "
                          f"controller.safety.inflation_radius = {r_I:g} m"
                          if point.reach else
                          f"inside the inflation radius "
                          f"controller.safety.inflation_radius = {r_I:g} m "
                          "(B is never to enter it)"))
