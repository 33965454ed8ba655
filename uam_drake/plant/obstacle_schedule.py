"""Scheduled obstacles: present from an appear time until a disappear time,
and/or moving along a piecewise-linear path (ObstacleConfig in
:mod:`uam_drake.plant.config`).

Mechanism. A scheduled obstacle is a chain of three bodies of the plant
(its own model instance, gravity off, ``MASS`` each) on prismatic joints
along x_W, y_W, z_W, driven by an explicit PD on the joints
(:func:`ObstaclePdGain`: critically damped at ``OMEGA`` rad/s for the mass
each joint moves, the chain's mass matrix being diagonal) toward the
schedule's position and velocity. Its
collision geometry touches the UAM only (filtered against the ground, the
rig and the other obstacles), so the contacts are real — they push the UAM
and the contact monitor counts them — while the UAM barely moves it (a
20 N push displaces it under 1 mm).

Absent (before ``appear_time``, from ``disappear_time`` on) it is parked
below the ground directly under its scheduled position, its highest point
``PARK_CLEARANCE`` under z = 0, and the obstacle sensor ignores it. It
appears by rising from there to its pose and disappears by sinking, each
in about 0.05 s (the PD's settling): the limits of the mechanism are that
transit, which sweeps the vertical column under the obstacle (an obstacle
appearing over the UAM strikes it — a collision, counted), and the
orientation, fixed at ``pose.rpy_deg`` (the path moves the centre only).
Static obstacles (no schedule) stay welded to the world, as before. (An
explicit PD, not the plant's implicit PD actuators: those make every plant
step a SAP solve, and one failed to converge after the UAM struck such an
obstacle.) A moving obstacle tracks its path within 2 mm at 0.5 m/s
(tests/test_obstacle_schedule.py).
"""

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.tree import PrismaticJoint, SpatialInertia

from uam_drake.leaf_system import LeafSystem

#: Bandwidth of the obstacle joints' PD [rad/s] (ω·dt = 0.3 at the 2 ms
#: plant step: well inside the explicit PD's stability bound of 2).
OMEGA = 150.0
#: Mass of each of the chain's three bodies [kg].
MASS = 1.0
#: How far under the ground the parked obstacle's highest point is [m].
PARK_CLEARANCE = 0.1


def obstacle_active(obstacle, t: float) -> bool:
    """Whether the obstacle is there at time ``t``:
    appear_time ≤ t < disappear_time (ObstacleConfig.interval)."""
    appear, disappear = obstacle.interval()
    return appear <= t < disappear


def scheduled_translation(obstacle, t: float):
    """(p, v): the centre's scheduled position in W [m] and velocity
    [m/s] at ``t`` — linear between keyframes, held (v = 0) before the
    first and after the last, ``pose.translation`` without a path."""
    if not obstacle.path:
        return (np.asarray(obstacle.pose.translation, float), np.zeros(3))
    times = np.array([k.time for k in obstacle.path], float)
    points = np.array([k.translation for k in obstacle.path], float)
    p = np.array([np.interp(t, times, points[:, i]) for i in range(3)])
    if len(times) < 2 or t < times[0] or t >= times[-1]:
        return p, np.zeros(3)
    j = int(np.searchsorted(times, t, side="right")) - 1
    v = (points[j + 1] - points[j]) / (times[j + 1] - times[j])
    return p, v


def bounding_radius(obstacle) -> float:
    """Radius of a sphere about the centre that holds the shape [m]."""
    size = np.asarray(obstacle.size, float)
    if obstacle.shape == "sphere":
        return float(size[0])
    if obstacle.shape == "cylinder":
        return float(np.hypot(size[0], 0.5 * size[1]))
    return float(0.5 * np.linalg.norm(size))


def desired_state(obstacle, t: float) -> np.ndarray:
    """[x, y, z, ẋ, ẏ, ż]: the obstacle centre's desired state at ``t`` —
    the schedule while active, else parked under the ground below it."""
    p, v = scheduled_translation(obstacle, t)
    if not obstacle_active(obstacle, t):
        p = np.array([p[0], p[1],
                      -bounding_radius(obstacle) - PARK_CLEARANCE])
        v = np.array([v[0], v[1], 0.0])
    return np.concatenate((p, v))


class ObstacleScheduleSource(LeafSystem):
    """The desired states of the scheduled obstacles' joints.

    .. pydrake_system::

        name: ObstacleScheduleSource
        output_ports:
        - desired_state_0
        - ...

    ``desired_state_i`` (6): :func:`desired_state` of obstacle i at the
    context's time, for the plant's ``desired_state`` input of its model
    instance."""

    def __init__(self, obstacles):
        super().__init__()
        self.set_name("ObstacleScheduleSource")
        self._obstacles = list(obstacles)
        for i, obstacle in enumerate(self._obstacles):
            self.DeclareVectorOutputPort(
                f"desired_state_{i}", 6,
                lambda context, output, o=obstacle: output.SetFromVector(
                    desired_state(o, context.get_time())),
                {self.time_ticket()})


def ObstaclePdGain() -> np.ndarray:
    """(3, 6) K of the obstacle joints' force K (x_d − x), x = [q; v]:
    k_p = m_k ω², k_d = 2 m_k ω with m_k the mass joint k moves
    (3, 2, 1 × MASS for x, y, z)."""
    moved = MASS * np.array([3.0, 2.0, 1.0])
    return np.hstack((np.diag(moved * OMEGA ** 2),
                      np.diag(2.0 * moved * OMEGA)))


def AddScheduledObstacle(plant, name: str, obstacle, shape, friction,
                         color):
    """Adds the model instance of a scheduled obstacle to ``plant`` (not
    finalized): the prismatic chain with actuators, gravity off, the
    collision and visual geometry on its last body. Returns (model
    instance, collision GeometryId)."""
    instance = plant.AddModelInstance(name)
    parent = plant.world_frame()
    start = desired_state(obstacle, 0.0)[:3]
    for k, axis in enumerate("xyz"):
        body = plant.AddRigidBody(
            f"{name}_{axis}", instance,
            SpatialInertia.SolidSphereWithMass(MASS, 0.05))
        joint = plant.AddJoint(PrismaticJoint(
            f"{name}_{axis}", parent, body.body_frame(), np.eye(3)[k]))
        joint.set_default_translation(start[k])
        plant.AddJointActuator(f"{name}_{axis}", joint)
        parent = body.body_frame()
    plant.set_gravity_enabled(instance, False)
    X_BG = RigidTransform(RollPitchYaw(np.deg2rad(obstacle.pose.rpy_deg)),
                          np.zeros(3))
    geometry = plant.RegisterCollisionGeometry(body, X_BG, shape, name,
                                               friction)
    plant.RegisterVisualGeometry(body, X_BG, shape, name, color)
    return instance, geometry
