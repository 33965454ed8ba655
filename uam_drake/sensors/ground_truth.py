"""Ground-truth image features: the motion-capture stand-in for the marker
detector. Projects the target points with the true camera pose and true
intrinsics, adds seeded pixel noise and an optional focal-length disturbance.
"""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform

from uam_drake.leaf_system import LeafSystem
from uam_drake.sensors.config import NoiseConfig
from uam_drake.vision import lens
from uam_drake.vision.config import CameraIntrinsics
from uam_drake.vision.upnp import UsableSubsets, supports_pose

# Points nearer than this to the camera plane count as not visible [m].
MIN_DEPTH = 1e-3


def true_focal_length(focal_length: float, noise: NoiseConfig, t: float,
                      rng: np.random.Generator) -> float:
    """The disturbed true focal length at time t: a step (zoom) at
    ``focal_step_time`` and white noise of relative std
    ``focal_std_fraction`` (clipped to ±3σ so it stays positive)."""
    alpha = focal_length
    if noise.focal_step_time >= 0.0 and t >= noise.focal_step_time:
        alpha *= noise.focal_step_factor
    if noise.focal_std_fraction > 0.0:
        alpha *= 1.0 + noise.focal_std_fraction * float(
            np.clip(rng.standard_normal(), -3.0, 3.0))
    return alpha


def observe_points(p_CP: np.ndarray, focal_length: float, intrinsics:
                   CameraIntrinsics, pixel_std: float,
                   rng: np.random.Generator, usable=None):
    """Projects points in C through the true lens (principal point and
    distortion of ``intrinsics``, uam_drake.vision.lens) and adds pixel
    noise.

    Returns (uv (N, 2), visible (N,) bool, valid bool). A point is visible
    when it is in front of the camera, its undistorted normalized radius is
    below the lens's fold radius (beyond it the polynomial folds back: no
    real lens images that direction there) and its noisy pixel lies in the
    image; unseen points get uv = 0. ``valid`` is true when at least 6
    visible points are not collinear (coplanar ones count:
    :func:`supports_pose`): ``usable(visible)`` when given (a
    function of the visibility mask, e.g. :class:`UsableSubsets` of the
    target points, the same test in another frame), else tested on
    ``p_CP[visible]``."""
    z = p_CP[:, 2]
    front = z > MIN_DEPTH
    uv = np.zeros((p_CP.shape[0], 2))
    safe_z = np.where(front, z, 1.0)
    distortion = lens.as_distortion(intrinsics.distortion)
    if distortion.any():
        xy = p_CP[:, :2] / safe_z[:, None]
        # NaN radii fail the comparison: not visible.
        front &= np.hypot(xy[:, 0], xy[:, 1]) < lens.fold_radius(distortion)
        with np.errstate(over="ignore", invalid="ignore"):
            uv_true = lens.project(np.column_stack((xy, np.ones(len(xy)))),
                                   focal_length, intrinsics.principal_point,
                                   distortion)
    else:
        # The pinhole's own arithmetic, so an ideal lens gives the same
        # pixels to the last bit as the projection without a lens model.
        uv_true = (focal_length * p_CP[:, :2] / safe_z[:, None]
                   + np.asarray(intrinsics.principal_point, dtype=float))
    noise = rng.standard_normal(uv.shape) * pixel_std
    noisy = uv_true + noise
    # Inside the image (u in [0, width − 1], v in [0, height − 1]); NaN
    # and inf pixels fail these comparisons, so inside implies finite.
    inside = ((noisy >= 0.0) & (noisy <= (intrinsics.width - 1,
                                          intrinsics.height - 1))).all(axis=1)
    visible = front & inside
    uv[visible] = noisy[visible]
    if usable is not None:
        return uv, visible, bool(usable(visible))
    return uv, visible, supports_pose(p_CP, visible)


class GroundTruthFeatures(LeafSystem):
    """True projection of the target points plus seeded noise, sampled at the
    camera period (a zero-order hold, like a camera).

    .. pydrake_system::

        name: GroundTruthFeatures
        input_ports:
        - camera_pose
        output_ports:
        - features
        - visibility
        - features_valid
        - focal_length_true
        - depths

    Input ``camera_pose``: X_WC (RigidTransform), the camera optical frame in
    the world. Outputs: ``features`` (2N) noisy pixels, 0 for unseen points;
    ``visibility`` (N) 1 for a seen point; ``features_valid`` (1) 1 when at
    least 6 points, not collinear, are seen; ``focal_length_true`` (1) the
    disturbed true α [px] of this frame; ``depths`` (N) true z of each point
    in C [m] (for classical IBVS with true depth).

    The noise of frame k is drawn from ``default_rng([seed, k])``, so a run
    is reproducible whatever the order of evaluation.
    """

    def __init__(self, p_T, intrinsics: CameraIntrinsics, noise: NoiseConfig,
                 *, period: float, seed: int, X_WT: RigidTransform = None):
        super().__init__()
        self.set_name("GroundTruthFeatures")
        self._p_T = np.array(p_T, dtype=float).reshape(-1, 3)
        n = self._p_T.shape[0]
        self._intrinsics = intrinsics
        self._noise = noise
        self._period = period
        self._seed = int(seed)
        self._X_WT = X_WT if X_WT is not None else RigidTransform()
        self._usable = UsableSubsets(self._p_T)
        self._pose = self.DeclareAbstractInputPort(
            "camera_pose", AbstractValue.Make(RigidTransform()))
        self._index = {}
        for name, size, value in (
                ("features", 2 * n, 0.0), ("visibility", n, 0.0),
                ("features_valid", 1, 0.0),
                ("focal_length_true", 1, intrinsics.focal_length),
                ("depths", n, 0.0)):
            index = self.DeclareDiscreteState(np.full(size, value))
            self._index[name] = index
            self.DeclareStateOutputPort(name, index)
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=period, offset_sec=0.0, update=self._update)
        # The same update on demand (CalcForcedDiscreteVariableUpdate), for
        # tests and for stepping the system by hand.
        self.DeclareForcedDiscreteUpdateEvent(self._update)

    def get_camera_pose_input_port(self):
        return self._pose

    def _update(self, context, state):
        X_WC = self._pose.Eval(context)
        X_CT = X_WC.inverse().multiply(self._X_WT)
        p_CP = X_CT.multiply(self._p_T.T).T
        k = int(round(context.get_time() / self._period))
        rng = np.random.default_rng([self._seed, k])
        alpha = true_focal_length(self._intrinsics.focal_length, self._noise,
                                  context.get_time(), rng)
        uv, visible, valid = observe_points(
            p_CP, alpha, self._intrinsics, self._noise.pixel_std, rng,
            usable=self._usable)
        discrete = state
        for name, value in (("features", uv.reshape(-1)),
                            ("visibility", visible.astype(float)),
                            ("features_valid", [float(valid)]),
                            ("focal_length_true", [alpha]),
                            ("depths", np.where(np.isfinite(p_CP[:, 2]),
                                                p_CP[:, 2], 0.0))):
            discrete.get_mutable_vector(self._index[name]).SetFromVector(
                np.asarray(value, dtype=float))
