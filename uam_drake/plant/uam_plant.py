"""The station's MultibodyPlant: the floating UAM (quadrotor + arm), the
target rig welded at its pose, a ground with contact and the obstacles; or
(``continuous``) the UAM alone in a continuous plant, the model the
linearization differentiates."""

from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import Box, Cylinder, Sphere
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import (
    AddMultibodyPlant, CoulombFriction, MultibodyPlant, MultibodyPlantConfig)
from pydrake.multibody.parsing import Parser
from pydrake.multibody.tree import RpyFloatingJoint, SpatialInertia, UnitInertia

from uam_drake.model import ARM_JOINTS, ROTORS, AddModel, InitialBasePose
from uam_drake.plant.config import StationConfig
from uam_drake.plant.obstacle_schedule import (
    AddScheduledObstacle, ObstaclePdGain, ObstacleScheduleSource)

# Yaw-moment sign of each rotor's drag (+ for CW seen from above) and the
# drag-to-thrust ratio [m] of the RotorS Pelican motor (models/uam.urdf).
ROTOR_SPIN = np.array([1.0, -1.0, 1.0, -1.0])
ROTOR_MOMENT_RATIO = 0.016
# The continuous plant's base joint (roll, pitch, yaw, p_WB: no quaternion,
# so no spurious zero eigenvalue from the unit-norm constraint).
BASE_JOINT = "base_rpy"


@dataclass(frozen=True)
class StateLayout:
    """Where the UAM state's parts are in a plant's state vector."""

    rpy: slice
    p_WB: slice
    q_a: slice
    w_WB: slice
    v_WB: slice
    v_a: slice
    size: int


def RpyStateLayout(plant) -> StateLayout:
    """The StateLayout of a continuous plant (:func:`AddUamPlant` with
    ``continuous``): its base on the ``BASE_JOINT`` RpyFloatingJoint."""
    base = plant.GetJointByName(BASE_JOINT)
    arm = [plant.GetJointByName(name) for name in ARM_JOINTS]
    nq = plant.num_positions()
    q0 = base.position_start()
    v0 = nq + base.velocity_start()
    qa = [j.position_start() for j in arm]
    va = [nq + j.velocity_start() for j in arm]
    if qa != list(range(qa[0], qa[0] + 6)) or \
            va != list(range(va[0], va[0] + 6)):
        raise RuntimeError("the arm joints are not contiguous in the state")
    return StateLayout(rpy=slice(q0, q0 + 3), p_WB=slice(q0 + 3, q0 + 6),
                       q_a=slice(qa[0], qa[0] + 6),
                       w_WB=slice(v0, v0 + 3), v_WB=slice(v0 + 3, v0 + 6),
                       v_a=slice(va[0], va[0] + 6),
                       size=plant.num_multibody_states())


@dataclass
class UamPlant:
    """Handles into the station's plant."""

    plant: object
    scene_graph: object
    uam: object
    rig: object
    arm_joints: list
    arm_lower: np.ndarray
    arm_upper: np.ndarray
    initial_arm_position: np.ndarray
    X_WB_initial: RigidTransform
    X_WT: RigidTransform
    rotor_poses_B: list
    obstacle_ids: list = field(default_factory=list)
    # (index in config.obstacles, model instance, GeometryId) of the
    # scheduled obstacles (uam_drake.plant.obstacle_schedule).
    scheduled_obstacles: list = field(default_factory=list)
    continuous: bool = False
    # The ground's collision geometry (None for the continuous plant).
    ground_id: object = None
    layout: StateLayout = None


def MidRangeArmPosition(lower, upper) -> np.ndarray:
    """q* = ½(q̄ + q̲), the joint-limit task's target (Eq. 45)."""
    return 0.5 * (np.asarray(lower) + np.asarray(upper))


def _shape(obstacle):
    if obstacle.shape == "box":
        return Box(*obstacle.size)
    if obstacle.shape == "sphere":
        return Sphere(obstacle.size[0])
    return Cylinder(obstacle.size[0], obstacle.size[1])




def _ConnectScheduledObstacles(builder, plant, scene_graph, uam, config,
                               scheduled):
    """The scheduled obstacles' joint PD toward their schedule
    (ObstacleScheduleSource; the force K (x_d − x) of ObstaclePdGain from
    Drake's Adder and MatrixGain), and collision filters: each touches the
    UAM only."""
    from pydrake.geometry import (
        CollisionFilterDeclaration, GeometrySet, Role)
    from pydrake.systems.primitives import Adder, MatrixGain
    source = builder.AddSystem(ObstacleScheduleSource(
        [config.obstacles[i] for i, _, _ in scheduled]))
    inspector = scene_graph.model_inspector()
    proximity = inspector.GetAllGeometryIds(Role.kProximity)
    uam_ids = set()
    for body in plant.GetBodyIndices(uam):
        uam_ids.update(plant.GetCollisionGeometriesForBody(
            plant.get_body(body)))
    others = GeometrySet([g for g in proximity if g not in uam_ids])
    for k, (_, instance, geometry) in enumerate(scheduled):
        negate = builder.AddSystem(MatrixGain(-np.eye(6)))
        error = builder.AddSystem(Adder(2, 6))
        force = builder.AddSystem(MatrixGain(ObstaclePdGain()))
        builder.Connect(plant.get_state_output_port(instance),
                        negate.get_input_port())
        builder.Connect(source.GetOutputPort(f"desired_state_{k}"),
                        error.get_input_port(0))
        builder.Connect(negate.get_output_port(), error.get_input_port(1))
        builder.Connect(error.get_output_port(), force.get_input_port())
        builder.Connect(force.get_output_port(),
                        plant.get_actuation_input_port(instance))
        scene_graph.collision_filter_manager().Apply(
            CollisionFilterDeclaration().ExcludeBetween(
                GeometrySet([geometry]), others))


def AddUamPlant(builder, config: StationConfig, *,
                continuous: bool = False) -> UamPlant:
    """Adds the plant and scene graph to ``builder`` and finalizes them.

    ``continuous``: a continuous MultibodyPlant (time_step 0) of the UAM
    alone (with the payload), its base on an RpyFloatingJoint, no scene
    graph, target rig, ground, contact or obstacles (the servo happens in
    the air); ``scene_graph`` and ``rig`` are then None and ``layout`` is
    its StateLayout (the full plant state)."""
    X_WT = config.target_pose.ToRigidTransform()
    if continuous:
        plant = builder.AddSystem(MultibodyPlant(0.0))
        plant.set_name("plant")
        scene_graph = rig = None
        (uam,) = AddModel(Parser(plant), config.uam_model)
        plant.AddJoint(RpyFloatingJoint(
            BASE_JOINT, plant.world_frame(),
            plant.GetBodyByName("base_link", uam).body_frame()))
    else:
        plant, scene_graph = AddMultibodyPlant(
            MultibodyPlantConfig(time_step=config.time_step,
                                 contact_model="point",
                                 discrete_contact_approximation="lagged"),
            builder)
        parser = Parser(plant)
        (uam,) = AddModel(parser, config.uam_model)
        (rig,) = AddModel(parser, config.target_model)
        rig_bodies = plant.GetBodyIndices(rig)
        plant.WeldFrames(plant.world_frame(),
                         plant.get_body(rig_bodies[0]).body_frame(), X_WT)

    world = plant.world_body()
    friction = CoulombFriction(1.0, 0.8)
    ground_id = None
    if not continuous:
        ground = Box(20.0, 20.0, 1.0)
        X_WG = RigidTransform([0.0, 0.0, -0.5])
        ground_id = plant.RegisterCollisionGeometry(world, X_WG, ground,
                                                    "ground", friction)
        plant.RegisterVisualGeometry(world, X_WG, ground, "ground",
                                     np.array([0.55, 0.6, 0.55, 1.0]))
    obstacle_ids, scheduled = [], []
    color = np.array([0.85, 0.45, 0.1, 1.0])
    for i, obstacle in enumerate([] if continuous else config.obstacles):
        shape = _shape(obstacle)
        if obstacle.scheduled():
            instance, geometry = AddScheduledObstacle(
                plant, f"obstacle_{i}", obstacle, shape, friction, color)
            obstacle_ids.append(geometry)
            scheduled.append((i, instance, geometry))
            continue
        X = obstacle.pose.ToRigidTransform()
        obstacle_ids.append(plant.RegisterCollisionGeometry(
            world, X, shape, f"obstacle_{i}", friction))
        plant.RegisterVisualGeometry(world, X, shape, f"obstacle_{i}", color)

    if config.payload_mass > 0.0:
        camera = plant.GetBodyByName("camera_link", uam)
        payload = plant.AddRigidBody(
            "payload", uam, SpatialInertia(
                config.payload_mass, np.zeros(3),
                UnitInertia.SolidSphere(0.01)))
        plant.WeldFrames(camera.body_frame(), payload.body_frame())

    arm_joints = [plant.GetJointByName(name, uam) for name in ARM_JOINTS]
    lower = np.array([j.position_lower_limits()[0] for j in arm_joints])
    upper = np.array([j.position_upper_limits()[0] for j in arm_joints])
    plant.Finalize()
    if scheduled:
        _ConnectScheduledObstacles(builder, plant, scene_graph, uam,
                                   config, scheduled)

    # Initial state.
    if config.initial_arm_position_deg:
        q_arm = np.clip(np.deg2rad(config.initial_arm_position_deg), lower,
                        upper)
    else:
        q_arm = MidRangeArmPosition(lower, upper)
    for joint, q in zip(arm_joints, q_arm):
        joint.set_default_angle(q)
    X_WB = InitialBasePose(config)
    base = plant.GetBodyByName("base_link", uam)
    if continuous:
        plant.GetJointByName(BASE_JOINT).SetDefaultPose(X_WB)
    else:
        plant.SetDefaultFloatingBaseBodyPose(base, X_WB)

    context = plant.CreateDefaultContext()
    rotor_poses_B = [plant.CalcRelativeTransform(
        context, base.body_frame(),
        plant.GetBodyByName(name, uam).body_frame()) for name in ROTORS]
    return UamPlant(plant=plant, scene_graph=scene_graph, uam=uam, rig=rig,
                    arm_joints=arm_joints, arm_lower=lower, arm_upper=upper,
                    initial_arm_position=q_arm, X_WB_initial=X_WB, X_WT=X_WT,
                    rotor_poses_B=rotor_poses_B, obstacle_ids=obstacle_ids,
                    scheduled_obstacles=scheduled,
                    continuous=continuous, ground_id=ground_id,
                    layout=RpyStateLayout(plant) if continuous else None)


def BasePoseLookingAt(parts: UamPlant, p_W_aim, distance: float
                      ) -> RigidTransform:
    """A level base pose X_WB from which the camera, with the arm at its
    initial (default mid-range) configuration, looks straight at ``p_W_aim``
    from ``distance`` [m] along its optical axis (heading chosen so the
    axis's horizontal part points at the aim)."""
    plant = parts.plant
    context = plant.CreateDefaultContext()
    X_BC = plant.CalcRelativeTransform(
        context, plant.GetFrameByName("base_link", parts.uam),
        plant.GetFrameByName("camera_link", parts.uam))
    axis_B = X_BC.rotation().matrix()[:, 2]
    R_WB = RollPitchYaw(0.0, 0.0, -np.arctan2(axis_B[1], axis_B[0]))
    R = R_WB.ToRotationMatrix().matrix()
    p_WC = np.asarray(p_W_aim, dtype=float) - distance * (R @ axis_B)
    return RigidTransform(R_WB, p_WC - R @ X_BC.translation())
