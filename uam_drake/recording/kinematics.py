"""The UAM's transforms along its joints for ``/tf``, a block of samples
at a time (:class:`UamKinematics`)."""

import numpy as np

from uam_drake.recording import messages as M

WORLD = "world"


class UamKinematics:
    """The transforms parent body → child body of every joint of the model
    instance ``uam`` of ``plant``, in a context of its own (the recording's
    writer thread uses it alone); the welded joints' transforms are
    computed once."""

    def __init__(self, plant, uam):
        self.plant, self.uam = plant, uam
        self.context = plant.CreateDefaultContext()
        self.nq = plant.num_positions(uam)
        world = plant.world_body().index()
        self.frames, self.moving, self.fixed = [], [], {}
        for j, index in enumerate(plant.GetJointIndices(uam)):
            joint = plant.get_joint(index)
            parent, child = joint.parent_body(), joint.child_body()
            self.frames.append(
                (WORLD if parent.index() == world else parent.name(),
                 child.name()))
            pair = (parent.body_frame(), child.body_frame())
            if joint.num_positions() == 0:
                X = plant.CalcRelativeTransform(self.context, *pair)
                self.fixed[j] = (X.translation(), M.QuaternionXyzw(X))
            else:
                self.moving.append((j, pair))

    @classmethod
    def FromModel(cls, model_url: str, arm_joints):
        """Of the model at ``model_url`` alone in a plant of its own, its
        arm joints named ``arm_joints`` (in the order of the arm's
        positions), for :meth:`PoseTransforms`."""
        from pydrake.multibody.parsing import Parser
        from pydrake.multibody.plant import MultibodyPlant

        from uam_drake.model import AddModel
        plant = MultibodyPlant(0.0)
        (uam,) = AddModel(Parser(plant), model_url)
        plant.Finalize()
        self = cls(plant, uam)
        self.arm = [plant.GetJointByName(name, uam) for name in arm_joints]
        bodies = plant.GetFloatingBaseBodies()
        self.base = plant.get_body(sorted(bodies)[0]) if bodies else None
        return self

    def Transforms(self, states) -> tuple:
        """(frames [(parent, child)], p (n, J, 3) [m], q (n, J, 4) (x, y,
        z, w)) at the states (n, ≥ nq) (the UAM's positions first)."""
        plant, context = self.plant, self.context
        states = np.asarray(states, dtype=float)
        n, J = len(states), len(self.frames)
        p, q = np.empty((n, J, 3)), np.empty((n, J, 4))
        for j, (pj, qj) in self.fixed.items():
            p[:, j], q[:, j] = pj, qj
        for i, x in enumerate(states):
            plant.SetPositions(context, self.uam, x[:self.nq])
            for j, pair in self.moving:
                X = plant.CalcRelativeTransform(context, *pair)
                p[i, j] = X.translation()
                q[i, j] = M.QuaternionXyzw(X)
        return list(self.frames), p, q

    def PoseTransforms(self, p_WB, rpy_WB, q_arm) -> tuple:
        """:meth:`Transforms` of measured samples (a model of
        :meth:`FromModel`): the base's position p_WB (n, 3) [m] and
        roll-pitch-yaw (n, 3) [rad], the arm's joint angles (n, m) [rad];
        a sample with a NaN is drawn at the last finite one (the first:
        at the model's default pose)."""
        from pydrake.math import RigidTransform, RollPitchYaw
        plant, context = self.plant, self.context
        positions = []
        for p, rpy, q in zip(np.asarray(p_WB, float),
                             np.asarray(rpy_WB, float),
                             np.asarray(q_arm, float)):
            if np.all(np.isfinite(p)) and np.all(np.isfinite(rpy)) and (
                    self.base is not None):
                plant.SetFreeBodyPose(context, self.base, RigidTransform(
                    RollPitchYaw(rpy), p))
            for joint, angle in zip(self.arm, q):
                if np.isfinite(angle):
                    joint.set_angle(context, float(angle))
            positions.append(plant.GetPositions(context, self.uam))
        return self.Transforms(np.reshape(positions, (-1, self.nq)))
