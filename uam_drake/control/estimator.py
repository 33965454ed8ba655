"""The servo estimators as Drake LeafSystems: :class:`UibvsEstimator`
(uncalibrated PnP + Eq. 8, the paper's Sec. II) and :class:`ClassicalIbvs`
(the baseline with a fixed focal length), with the same ports.

Both are discrete systems, periodic at the camera rate, whose outputs are
their state (a zero-order hold). The math is in ``uam_drake.vision.upnp`` and
``uam_drake.control.uibvs``; these classes only move data.
"""

import math

import cv2
import numpy as np
from pydrake.systems.framework import BasicVector

from uam_drake.control.uibvs import (
    AdaptiveGain, ServoSingularError, classical_ibvs_step, rescale_to_focal,
    uibvs_step)
from uam_drake.vision.camera_knowledge import (
    CameraKnowledge, FixedPrincipalPoint)
from uam_drake.control.config import ServoConfig
from uam_drake.control.latency import predict_control_points
from uam_drake.leaf_system import LeafSystem
from uam_drake.vision.self_calibration import (
    INTRINSIC_SIZE, LENS_SIZE, LensState, is_new_view, lens_filter_init,
    lens_filter_predict, lens_filter_update, pinhole_pixels, prior_std,
    refine_with_lens)
from uam_drake.vision.outliers import (
    outlier_points, reprojection_residuals, screening_threshold)
from uam_drake.vision.planar_pose import fit_planar, fit_planar_with_lens
from uam_drake.vision.upnp import (
    FocalFilterState, UpnpTarget, focal_filter_init, focal_filter_update,
    point_set_shape, prepare_target, refine_upnp, solve_upnp, subset_target)

# Values of the `status` output.
STATUS_OK = 1.0
STATUS_INVALID_FEATURES = 0.0
STATUS_ESTIMATION_FAILED = -1.0
STATUS_SINGULAR = -2.0
# The frame is the previous one again (every pixel and flag the same):
# no new measurement, so nothing to act on.
STATUS_REPEATED_FRAME = -3.0
# Updates in a row that must have commanded motion before an unchanged
# frame counts as frozen: the camera's move, its render and its detection
# each take up to a period, so a hold's zero twist can come back as an
# unchanged image up to three frames later.
FREEZE_ECHO_FRAMES = 3
# Fits after leaving out the points of a false detection.
OUTLIER_PASSES = 2


def ServoGain(config: ServoConfig):
    """The servo's gain: the constant ``config.gain``, or the adaptive
    λ(‖e‖∞) of ``config.adaptive_gain`` when it is enabled."""
    a = config.adaptive_gain
    if a.enabled:
        return AdaptiveGain(a.gain_at_zero, a.gain_at_infinity,
                            a.slope_at_zero)
    return config.gain


class _ServoEstimatorBase(LeafSystem):
    """Shared ports and state layout of the two estimators.

    .. pydrake_system::

        name: (Uibvs|ClassicalIbvs)
        input_ports:
        - features
        - features_valid
        - visibility
        output_ports:
        - camera_twist
        - servo_error
        - image_error
        - control_points_C
        - focal_length
        - intrinsics
        - intrinsics_std
        - status

    Inputs: ``features`` (2N pixels, point i at entries 2i, 2i+1),
    ``features_valid`` (1; > 0.5 when usable), ``visibility`` (N; > 0.5 for a
    seen point; all seen when left unconnected).
    Outputs: ``camera_twist`` (6) v_c = −Λ σ_S [t; Ω] in C (Eq. 9);
    ``servo_error`` (6) σ_S = J⁺ e (Eq. 13); ``image_error`` (2k) e = s − s*
    [px]; ``control_points_C`` (12) the estimated control points c_j in C
    [m] (Eq. 3); ``focal_length`` (1) α̂ [px]; ``intrinsics`` (8) α̂ [px],
    the principal point (u0, v0) [px] and the distortion [k1, k2, p1, p2,
    k3] the estimator works with (estimated, assumed or known,
    ``servo.intrinsics``); ``intrinsics_std`` (8) their standard
    deviations (0 for what is held fixed); ``status`` (1) one of the
    STATUS_* values. When the features are invalid or the estimate fails,
    the twist and errors are zero, the last control points and α̂ are held,
    and ``status`` says why: nothing non-finite ever leaves the system.
    A frame identical to the previous one in every pixel and flag (a
    camera that repeats its buffer: no real sensor yields the same noisy
    corners twice) is no measurement: it is held too, with
    STATUS_REPEATED_FRAME.
    """

    def __init__(self, p_T, camera, config: ServoConfig,
                 error_size: int, initial_focal_length: float,
                 offset: float = 0.0, *, period: float, initial_std=None):
        super().__init__()
        self._target = prepare_target(p_T)
        self._n = self._target.p_T.shape[0]
        self._camera = camera
        self._pp = np.asarray(camera.principal_point, dtype=float).reshape(2)
        self._config = config
        self._gain = ServoGain(config)
        self._period = float(period)
        X_TCd = config.desired_camera_pose.ToRigidTransform()
        self._X_CdT = X_TCd.inverse()
        self._subsets = {}

        self._features = self.DeclareVectorInputPort(
            "features", BasicVector(2 * self._n))
        self._valid = self.DeclareVectorInputPort(
            "features_valid", BasicVector(1))
        self._visibility = self.DeclareVectorInputPort(
            "visibility", BasicVector(self._n))

        # All outputs live in one discrete state vector (one copy per
        # update); each output port is a slice of it (a zero-order hold).
        sizes = dict(camera_twist=6, servo_error=6, image_error=error_size,
                     control_points_C=12, focal_length=1,
                     intrinsics=INTRINSIC_SIZE,
                     intrinsics_std=INTRINSIC_SIZE, status=1)
        self._slices = {}
        start = 0
        for name, size in sizes.items():
            self._slices[name] = slice(start, start + size)
            start += size
        initial = np.zeros(start)
        initial[self._slices["focal_length"]] = initial_focal_length
        initial[self._slices["intrinsics"]] = np.concatenate(
            [[initial_focal_length], self._pp, camera.distortion])
        if initial_std is not None:
            initial[self._slices["intrinsics_std"]] = initial_std
        initial[self._slices["status"]] = STATUS_INVALID_FEATURES
        self._outputs_index = self.DeclareDiscreteState(initial)
        # The previous frame's inputs: pixels (2N), visibility (N), valid.
        self._previous_frame = self.DeclareDiscreteState(
            np.full(3 * self._n + 1, np.nan))
        # The freeze latch, and how many updates in a row (up to
        # FREEZE_ECHO_FRAMES) have commanded motion.
        self._freeze_index = self.DeclareDiscreteState(np.zeros(2))
        for name, size in sizes.items():
            self.DeclareVectorOutputPort(
                name, size, self._make_output_calc(self._slices[name]),
                prerequisites_of_calc={
                    self.discrete_state_ticket(self._outputs_index)})
        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=self._period, offset_sec=offset, update=self._update)
        # The same update on demand (CalcForcedDiscreteVariableUpdate), for
        # tests and for stepping the system by hand.
        self.DeclareForcedDiscreteUpdateEvent(self._update)

    def target(self) -> UpnpTarget:
        return self._target

    def get_features_input_port(self):
        return self._features

    def get_features_valid_input_port(self):
        return self._valid

    def get_visibility_input_port(self):
        return self._visibility

    # -- helpers ------------------------------------------------------------

    def _repeated_frame(self, context, state) -> bool:
        """Whether this frame is a frozen one (it remembers the frame for
        the next): its inputs are the previous frame's, bit for bit, after
        FREEZE_ECHO_FRAMES updates in a row that commanded motion, or
        while a freeze found so (latched) lasts. An unchanged frame sooner
        after a zero twist (a hold, before the first estimate) may be that
        hold's echo: a camera that was told to stop and did, seen through
        the latency of its move, its render and its detection, shows the
        same image; holding for it would make the next echo, and a
        noise-free camera would step once every few frames."""
        frame = np.concatenate((self._features.Eval(context),
                                self._visibility.Eval(context)
                                if self._visibility.HasValue(context)
                                else np.ones(self._n),
                                self._valid.Eval(context)))
        previous = context.get_discrete_state(self._previous_frame).value()
        state.get_mutable_vector(self._previous_frame).SetFromVector(frame)
        latched, moving = context.get_discrete_state(
            self._freeze_index).value()
        twist = context.get_discrete_state(self._outputs_index).value()[
            self._slices["camera_twist"]]
        moving = min(moving + 1.0, FREEZE_ECHO_FRAMES) if twist.any() \
            else 0.0
        frozen = bool(np.array_equal(frame, previous)) and (
            latched > 0.5 or moving >= FREEZE_ECHO_FRAMES)
        state.get_mutable_vector(self._freeze_index).SetFromVector(
            [float(frozen), moving])
        return frozen

    def _read_inputs(self, context):
        """Returns (uv (N,2), mask (N,)) or None when the features are
        unusable (invalid flag, non-finite values, < 6 points)."""
        valid = float(self._valid.Eval(context)[0])
        if not (math.isfinite(valid) and valid > 0.5):
            return None
        uv = self._features.Eval(context).reshape(-1, 2)
        if self._visibility.HasValue(context):
            mask = self._visibility.Eval(context) > 0.5
        else:
            mask = np.ones(self._n, dtype=bool)
        if not math.isfinite(uv.sum()):
            mask = mask & np.isfinite(uv).all(axis=1)
        if np.count_nonzero(mask) < 6:
            return None
        return uv, mask

    def _visible_target(self, mask) -> UpnpTarget:
        """The prepared target of the visible points (cached per mask;
        marked ``planar`` when they are coplanar), or None when they
        cannot be used (too few, collinear)."""
        key = mask.tobytes()
        if key not in self._subsets:
            try:
                self._subsets[key] = subset_target(self._target, mask,
                                                   planar=True)
            except ValueError:
                self._subsets[key] = None
        return self._subsets[key]

    def _make_output_calc(self, part: slice):
        def calc(context, output):
            output.SetFromVector(context.get_discrete_state(
                self._outputs_index).value()[part])
        return calc

    def _hold(self, context, state, status):
        """Zero twist and errors, held estimates, the given status."""
        x = state.get_mutable_vector(self._outputs_index).get_mutable_value()
        for name in ("camera_twist", "servo_error", "image_error"):
            x[self._slices[name]] = 0.0
        x[self._slices["status"]] = status

    def _write(self, state, values: dict):
        """Writes all values (flat arrays or scalars, by output name), or
        none if any is non-finite (FloatingPointError)."""
        vector = state.get_mutable_vector(self._outputs_index)
        x = vector.value().copy()
        for name, value in values.items():
            x[self._slices[name]] = value
        if not math.isfinite(x.sum()):
            raise FloatingPointError("non-finite output")
        vector.SetFromVector(x)


class UibvsEstimator(_ServoEstimatorBase):
    """Uncalibrated IBVS (Sec. II): UPnP (Eqs. 1–4) on the visible points,
    optionally refined by Gauss–Newton and filtered (beyond the paper), the
    calibration-free Jacobian (Eq. 8) of the four control points, and the
    law v_c = −Λ J⁺ e (Eq. 9) with s* re-projected every cycle from the
    desired camera pose with α̂ (docs/equations.md §3) or taught.

    With ``servo.intrinsics`` "estimate" the lens is estimated too
    (docs/lens.md §2): the corners are undistorted with the current lens
    for UPnP, the pose, α and the lens are fitted through the lens model
    with the lens filter's prior (:mod:`uam_drake.vision.self_calibration`),
    and the servo works on the pinhole image with the estimated principal
    point. A known distortion ("known") is fitted through the same model,
    held fixed.

    Ports as :class:`_ServoEstimatorBase`; ``image_error`` has 8 entries.

    Args:
        p_T: (N, 3) target points in T [m].
        camera: what the estimator knows of the camera, a
            :class:`CameraKnowledge` (``ControllerCamera``); a bare (u0, v0)
            [px] is a fixed principal point without distortion.
        config: the scenario's servo section (gain, desired pose,
            refinement and filter switches; ``assumed_focal_length`` is α̂'s
            initial value unless the camera's focal length is known).
        desired_features: (8,) taught s* (when ``config.desired_features`` is
            "teach"); otherwise None.
        period: the update period [s], the camera period.
        prediction_time: with ``config.latency_compensation``, the time
            [s] from the features' exposure stamp to the moment the
            command reaches the station; the control points are carried
            over it with the last twist (:func:`predict_control_points`).
        point_groups: (N,) the detection each point belongs to (the rig's
            marker), the unit the outlier screening leaves out; None: each
            point alone.

    A false detection is screened out by its reprojection residual after
    the fit (``servo.outlier_threshold``, :meth:`_screened_fit`): the frame
    is fitted again without it, and the servo goes on with the rest.

    Coplanar visible points (one face of the rig) are fitted as a plane
    (:mod:`uam_drake.vision.planar_pose`): the pose and α from the
    homography, α's variance from the fit, the lens held at the filter's
    mean. A face seen face-on does not measure α: the pose is computed
    with α̂ and the focal filter only predicts (α̂ carried).
    """

    def __init__(self, p_T, camera, config: ServoConfig,
                 desired_features=None, offset: float = 0.0, *,
                 period: float, prediction_time: float = 0.0,
                 point_groups=None):
        self._prediction_time = (float(prediction_time)
                                 if config.latency_compensation else 0.0)
        if not isinstance(camera, CameraKnowledge):
            camera = FixedPrincipalPoint(camera)
        focal0 = (camera.focal_length if camera.focal_length is not None
                  else config.assumed_focal_length)
        initial = focal_filter_init(focal0, config.filter)
        std = np.zeros(INTRINSIC_SIZE)
        if config.focal_filter:
            std[0] = math.sqrt(initial.variance)
        if camera.estimates_lens:
            std[1:] = prior_std(config.lens)
        super().__init__(p_T, camera, config, error_size=8,
                         initial_focal_length=focal0,
                         offset=offset, period=period, initial_std=std)
        self.set_name("UibvsEstimator")
        # The detection each point comes from (a false detection spoils
        # all of its points): one group per point unless given.
        self._groups = (np.arange(self._n) if point_groups is None
                        else np.asarray(point_groups, dtype=int))
        if self._groups.shape != (self._n,):
            raise ValueError(f"point_groups needs {self._n} labels, got "
                             f"{self._groups.shape}")
        if config.desired_features == "teach":
            if desired_features is None:
                raise ValueError("teach-by-showing needs desired_features "
                                 "(the control-point image at the goal)")
            self._taught = np.asarray(desired_features, dtype=float)
            if self._taught.shape != (8,):
                raise ValueError("desired_features must have 8 entries")
        else:
            self._taught = None
        self._desired_control_points_C = (
            self._X_CdT.multiply(self._target.control_points_T.T).T)
        # Filter state: α̂, variance, rejections, adapted process variance.
        self._filter_index = self.DeclareDiscreteState(initial.to_vector())
        # Through the lens model when there is a lens to estimate or a
        # known one to undo; else the pinhole path of the paper.
        self._through_lens = camera.estimates_lens or camera.has_distortion
        lens = lens_filter_init(camera.principal_point, camera.distortion,
                                config.lens)
        if not camera.estimates_lens:
            lens = LensState(lens.mean, np.zeros((LENS_SIZE, LENS_SIZE)),
                             lens.pixel_variance)
        self._lens_prior = lens
        self._lens_index = self.DeclareDiscreteState(lens.to_vector())
        # The keyframe: the pixels (2N) and visibility (N) of the last
        # frame that updated the lens (none yet: nothing visible).
        self._keyframe_index = self.DeclareDiscreteState(
            np.zeros(3 * self._n))

    def _lens_fit(self, context, target, uv, all_uv, mask):
        """(control points c_C, α_m, its variance, the lens (7,), the lens
        state to keep or None, whether the frame is a new keyframe, the
        residual [px] of each point of ``uv``) of one frame through the
        lens model; raises ValueError when the frame cannot be used. A
        corner the current lens cannot undo is fitted without and its
        residual is inf: nothing explains it, and the screening must see
        one residual per point it was given."""
        config = self._config
        prior = LensState.from_vector(
            context.get_discrete_state(self._lens_index).value())
        estimate = self._camera.estimates_lens
        keyframe = False
        if estimate:
            key = context.get_discrete_state(self._keyframe_index).value()
            n = self._n
            keyframe = is_new_view(
                all_uv, mask, key[:2 * n].reshape(-1, 2), key[2 * n:] > 0.5,
                motion=config.lens.keyframe_motion,
                min_points=config.lens.min_points)
            estimate = keyframe
        if estimate:
            prior = lens_filter_predict(prior, self._period, config.lens)
        focal = self._carried_focal(context)
        uv_pinhole = pinhole_pixels(uv, focal, prior.mean)
        finite = np.isfinite(uv_pinhole).all(axis=1)
        residuals = np.full(len(uv), np.inf)
        if not finite.all():
            # Corners the current lens cannot undo (beyond its fold).
            target = subset_target(target, finite, planar=True)
            uv, uv_pinhole = uv[finite], uv_pinhole[finite]
        if target.planar:
            # One plane cannot tell the lens from the pose and α: the lens
            # holds at the filter's mean, the frame is no keyframe.
            held = LensState.from_vector(
                context.get_discrete_state(self._lens_index).value())
            frame = fit_planar_with_lens(target, uv, uv_pinhole, focal,
                                         held, config.lens)
            residuals[finite] = frame.point_residuals
            return (frame.control_points_C, frame.focal_length,
                    frame.focal_variance, held.mean,
                    held if self._camera.estimates_lens else None, False,
                    residuals)
        solution = solve_upnp(target, uv_pinhole, prior.mean[:2])
        frame = refine_with_lens(target, uv, solution, prior, config.lens,
                                 estimate=estimate)
        kept = None
        if self._camera.estimates_lens and not estimate:
            kept = prior            # not a new view: the lens holds
        if estimate:
            kept, taken = lens_filter_update(prior, frame, config.lens)
            if not taken and kept.rejections >= config.lens.reset_after:
                # Frame after frame disagrees: start again from the prior.
                fresh = LensState(self._lens_prior.mean,
                                  self._lens_prior.covariance,
                                  kept.pixel_variance)
                solution = solve_upnp(target, pinhole_pixels(
                    uv, focal, fresh.mean), fresh.mean[:2])
                frame = refine_with_lens(target, uv, solution, fresh,
                                         config.lens)
                kept, taken = lens_filter_update(fresh, frame, config.lens)
            if not taken:
                frame = refine_with_lens(target, uv, solution, prior,
                                         config.lens, estimate=False)
            keyframe = taken
        lens = kept.mean if kept is not None else prior.mean
        residuals[finite] = frame.point_residuals
        return (frame.control_points_C, frame.focal_length,
                frame.focal_variance, lens, kept, keyframe, residuals)

    def _carried_focal(self, context) -> float:
        """α̂ [px] before this frame: the focal filter's estimate, or the
        last α output when there is no filter."""
        if self._config.focal_filter:
            return float(context.get_discrete_state(
                self._filter_index).value()[0])
        return float(context.get_discrete_state(
            self._outputs_index).value()[self._slices["focal_length"]][0])

    def _fit(self, context, target, uv, all_uv, mask):
        """One frame's fit on the seen points: (control points c_C, α_m,
        its variance, the lens (7,) or None, the lens state to keep or
        None, whether it is a keyframe, the points' residuals [px]).
        Raises ValueError when the frame cannot be used."""
        if self._through_lens:
            return self._lens_fit(context, target, uv, all_uv, mask)
        if target.planar:
            # Always refined: its covariance is what says how well the
            # face's tilt measures α (inf: seen face-on, α carried).
            solution = fit_planar(target, uv, self._pp,
                                  self._carried_focal(context))
        else:
            solution = solve_upnp(target, uv, self._pp)
            if self._config.refine:
                solution = refine_upnp(target, uv, self._pp, solution)
        residuals = reprojection_residuals(
            solution.points_C, uv, solution.focal_length, self._pp)
        return (solution.control_points_C, solution.focal_length,
                solution.focal_variance, None, None, False, residuals)

    def _clean_fit(self, context, all_uv, mask):
        """:meth:`_fit` on the points of ``mask``, again without the
        detections (point groups) holding a point the residuals condemn
        (:func:`outlier_points` under :func:`screening_threshold`'s bound:
        the fixed threshold, lowered toward the corner noise the lens
        filter measures), at most OUTLIER_PASSES times: (the fit,
        the mask kept). Raises ValueError when the points cannot be used,
        outliers persist or the fit is spoiled: its median residual over
        ``servo.outlier_threshold`` (a wrong detection that pulled the pose,
        α and the lens so far that most points are off, so none stands
        out from the rest)."""
        threshold = self._config.outlier_threshold
        bound = screening_threshold(threshold, self._corner_noise(context),
                                    self._config.outlier_noise_factor)
        for _ in range(OUTLIER_PASSES + 1):
            target = self._visible_target(mask)
            if target is None:
                raise ValueError("too few points left after the outliers")
            fit = self._fit(context, target, all_uv[mask], all_uv, mask)
            if threshold > 0.0 and np.median(fit[-1]) > threshold:
                raise ValueError("the fit misses most of its points")
            drop = outlier_points(fit[-1], bound)
            if not drop.any():
                return fit, mask
            bad = self._groups[np.flatnonzero(mask)[drop]]
            mask = mask & ~np.isin(self._groups, bad)
        raise ValueError("outliers persist")

    def _corner_noise(self, context):
        """The corner noise [px] the lens filter has measured, or None
        when the lens is not estimated (nothing measures it)."""
        if not self._camera.estimates_lens:
            return None
        return math.sqrt(LensState.from_vector(context.get_discrete_state(
            self._lens_index).value()).pixel_variance)

    def _screened_fit(self, context, all_uv, mask):
        """The frame's fit without its false detections: :meth:`_clean_fit`
        on every seen point, or, when that fails (a detection wrong enough
        to spoil the whole fit, e.g. points put behind the camera), on the
        points of all detections but one, the one whose removal leaves the
        smallest residual among those that keep the most points (with
        ``servo.outlier_threshold`` > 0). Returns (the fit, the mask of
        the points kept); raises ValueError."""
        try:
            return self._clean_fit(context, all_uv, mask)
        except ValueError:
            if self._config.outlier_threshold <= 0.0:
                raise
        best, best_key = None, (math.inf, math.inf)
        for group in np.unique(self._groups[mask]):
            try:
                fit, kept = self._clean_fit(context, all_uv,
                                            mask & (self._groups != group))
            except ValueError:
                continue
            key = (-int(kept.sum()), float(np.sqrt(np.mean(fit[-1] ** 2))))
            if key < best_key:
                best, best_key = (fit, kept), key
        if best is None:
            raise ValueError("no detection's removal leaves a usable fit")
        return best

    def _update(self, context, state):
        repeated = self._repeated_frame(context, state)
        inputs = self._read_inputs(context)
        if inputs is None:
            self._hold(context, state, STATUS_INVALID_FEATURES)
            return
        if repeated:
            self._hold(context, state, STATUS_REPEATED_FRAME)
            return
        uv, mask = inputs
        target = self._visible_target(mask)
        if target is None:
            self._hold(context, state, STATUS_INVALID_FEATURES)
            return
        config = self._config
        all_uv = uv
        try:
            (control_points_C, measured, measured_variance, lens,
             lens_state, keyframe, _), mask = self._screened_fit(
                 context, all_uv, mask)
        except ValueError:
            self._hold(context, state, STATUS_ESTIMATION_FAILED)
            return
        pp = self._pp if lens is None else lens[:2]
        focal = measured
        filter_state = None
        if config.focal_filter:
            filter_state = focal_filter_update(
                FocalFilterState.from_vector(
                    context.get_discrete_state(self._filter_index).value()),
                measured, measured_variance, dt=self._period,
                config=config.filter)
            focal = filter_state.estimate
        c_C = rescale_to_focal(control_points_C, measured, focal)
        if self._prediction_time > 0.0:
            last = context.get_discrete_state(self._outputs_index).value()
            c_C = predict_control_points(
                c_C, last[self._slices["camera_twist"]],
                self._prediction_time)
        try:
            step = uibvs_step(
                c_C, focal, pp,
                desired_control_points_C=(
                    None if self._taught is not None
                    else self._desired_control_points_C),
                desired_features=self._taught, gain=self._gain,
                max_linear_speed=config.max_linear_speed,
                max_angular_speed=config.max_angular_speed)
        except ServoSingularError:
            self._hold(context, state, STATUS_SINGULAR)
            return
        except ValueError:
            self._hold(context, state, STATUS_ESTIMATION_FAILED)
            return
        values = dict(
            camera_twist=step.twist, servo_error=step.sigma,
            image_error=step.error, control_points_C=c_C.reshape(-1),
            focal_length=focal, status=STATUS_OK)
        if filter_state is not None or lens is not None:
            previous = context.get_discrete_state(self._outputs_index).value()
            intrinsics = previous[self._slices["intrinsics"]].copy()
            std = previous[self._slices["intrinsics_std"]].copy()
            intrinsics[0] = focal
            if filter_state is not None:
                std[0] = math.sqrt(filter_state.variance)
            if lens is not None:
                intrinsics[1:] = lens
            if lens_state is not None:
                std[1:] = np.sqrt(np.maximum(
                    lens_state.covariance.diagonal(), 0.0))
            values.update(intrinsics=intrinsics, intrinsics_std=std)
        try:
            self._write(state, values)
        except FloatingPointError:
            self._hold(context, state, STATUS_ESTIMATION_FAILED)
            return
        if filter_state is not None:
            state.get_mutable_vector(self._filter_index).SetFromVector(
                filter_state.to_vector())
        if lens_state is not None:
            state.get_mutable_vector(self._lens_index).SetFromVector(
                lens_state.to_vector())
        if keyframe:
            state.get_mutable_vector(self._keyframe_index).SetFromVector(
                np.concatenate([all_uv.reshape(-1), mask.astype(float)]))


class ClassicalIbvs(_ServoEstimatorBase):
    """Classical point IBVS (the paper's baseline): the N measured points as
    features, the interaction matrix with a fixed focal length α0
    (``config.assumed_focal_length``) and depths from calibrated PnP with α0
    ("pnp"), from the ``depths`` input ("ground_truth") or from the desired pose
    ("desired"); s* is the desired pose projected with α0, or taught.

    Ports as :class:`_ServoEstimatorBase` plus the input ``depths`` (N, [m],
    used only with classical_depth "ground_truth"); ``image_error`` has 2N entries
    (zero for unseen points); ``control_points_C`` comes from the PnP pose
    with α0 and ``focal_length`` is α0.
    """

    def __init__(self, p_T, camera, config: ServoConfig,
                 desired_features=None, offset: float = 0.0, *,
                 period: float):
        n = np.asarray(p_T).shape[0] if not isinstance(p_T, UpnpTarget) \
            else p_T.p_T.shape[0]
        # The baseline knows a pinhole: the principal point it is given
        # (the image centre unless known), no distortion.
        camera = FixedPrincipalPoint(
            camera.principal_point if isinstance(camera, CameraKnowledge)
            else camera)
        super().__init__(p_T, camera, config, error_size=2 * n,
                         initial_focal_length=config.assumed_focal_length,
                         offset=offset, period=period)
        self.set_name("ClassicalIbvs")
        self._alpha0 = config.assumed_focal_length
        self._depths = self.DeclareVectorInputPort("depths", BasicVector(n))
        p_Cd = self._X_CdT.multiply(self._target.p_T.T).T
        self._desired_depths = p_Cd[:, 2]
        if config.desired_features == "teach":
            if desired_features is None:
                raise ValueError("teach-by-showing needs desired_features "
                                 "(the image at the goal)")
            self._s_star = np.asarray(desired_features, dtype=float)
        else:
            self._s_star = (self._alpha0 * p_Cd[:, :2] / p_Cd[:, 2:3]
                            + self._pp).reshape(-1)
        if self._s_star.shape != (2 * n,):
            raise ValueError(f"desired_features must have {2 * n} entries")
        self._K = np.array([[self._alpha0, 0.0, self._pp[0]],
                            [0.0, self._alpha0, self._pp[1]],
                            [0.0, 0.0, 1.0]])

    def get_depths_input_port(self):
        return self._depths

    def _pnp(self, p_T, uv):
        """Calibrated PnP with the assumed α0: (R_CT, p_CT) or None.
        Coplanar points (one face of the rig) start from IPPE: OpenCV's
        EPnP assumes its four control points span space."""
        planar = point_set_shape(p_T) == "planar"
        ok, rvec, tvec = cv2.solvePnP(
            p_T.astype(np.float64), uv.astype(np.float64), self._K, None,
            flags=cv2.SOLVEPNP_IPPE if planar else cv2.SOLVEPNP_EPNP)
        if not ok:
            return None
        ok, rvec, tvec = cv2.solvePnP(
            p_T.astype(np.float64), uv.astype(np.float64), self._K, None,
            rvec, tvec, useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok:
            return None
        return cv2.Rodrigues(rvec)[0], tvec.reshape(3)

    def _update(self, context, state):
        repeated = self._repeated_frame(context, state)
        inputs = self._read_inputs(context)
        if inputs is None:
            self._hold(context, state, STATUS_INVALID_FEATURES)
            return
        if repeated:
            self._hold(context, state, STATUS_REPEATED_FRAME)
            return
        uv, mask = inputs
        config = self._config
        p_T = self._target.p_T
        pose = self._pnp(p_T[mask], uv[mask])
        if config.classical_depth == "ground_truth":
            if not self._depths.HasValue(context):
                raise RuntimeError("ClassicalIbvs with classical_depth "
                                   "'ground_truth' needs its depths input connected")
            depths = self._depths.Eval(context)[mask]
        elif config.classical_depth == "desired":
            depths = self._desired_depths[mask]
        else:
            if pose is None:
                self._hold(context, state, STATUS_ESTIMATION_FAILED)
                return
            R, t = pose
            depths = (p_T[mask] @ R.T + t)[:, 2]
        if not np.all(np.isfinite(depths)) or np.any(depths <= 0.0):
            self._hold(context, state, STATUS_ESTIMATION_FAILED)
            return
        s_star = self._s_star.reshape(-1, 2)[mask].reshape(-1)
        try:
            step = classical_ibvs_step(
                uv[mask], depths, self._alpha0, self._pp, s_star,
                gain=self._gain,
                max_linear_speed=config.max_linear_speed,
                max_angular_speed=config.max_angular_speed)
        except ServoSingularError:
            self._hold(context, state, STATUS_SINGULAR)
            return
        error = np.zeros((self._n, 2))
        error[mask] = step.error.reshape(-1, 2)
        values = dict(camera_twist=step.twist, servo_error=step.sigma,
                      image_error=error.reshape(-1), focal_length=self._alpha0,
                      status=STATUS_OK)
        if pose is not None:
            R, t = pose
            values["control_points_C"] = (
                self._target.control_points_T @ R.T + t).reshape(-1)
        try:
            self._write(state, values)
        except FloatingPointError:
            self._hold(context, state, STATUS_ESTIMATION_FAILED)


def MakeServoEstimator(p_T, camera, config: ServoConfig,
                       desired_features=None, offset: float = 0.0, *,
                       period: float, prediction_time: float = 0.0,
                       point_groups=None):
    """The estimator the scenario asks for (``config.method``), knowing
    ``camera`` (a :class:`CameraKnowledge`, or a bare principal point),
    periodic at ``period`` [s] (the camera period); ``offset`` [s] shifts its periodic
    update (to run just after its feature source within the same frame);
    ``prediction_time``, ``point_groups``: see :class:`UibvsEstimator`."""
    if config.method == "uibvs":
        return UibvsEstimator(p_T, camera, config, desired_features,
                              offset, period=period,
                              prediction_time=prediction_time,
                              point_groups=point_groups)
    if config.method == "classical":
        return ClassicalIbvs(p_T, camera, config, desired_features,
                             offset, period=period)
    raise ValueError(f"unknown servo.method '{config.method}'")
