"""The pose and the focal length from a planar view (docs/equations.md
§1.6): what the estimator uses when the visible points are coplanar (one
face of the rig), where uncalibrated PnP has no solution.

A plane seen through a pinhole with square pixels and a known principal
point is a homography H ~ K [r1 r2 t] from the plane's 2-D coordinates to
the centred pixels, K = diag(α, α, 1). Its first two columns are images of
orthonormal vectors, so with ω = K⁻ᵀK⁻¹ = diag(α⁻², α⁻², 1)

    h1ᵀ ω h2 = 0,    h1ᵀ ω h1 = h2ᵀ ω h2,

two linear equations in α² (Zhang's single-view calibration with the
principal point and the aspect ratio known). Both vanish when the plane is
fronto-parallel (r31 = r32 = 0): a face seen face-on does not measure α,
and the pose is then computed with the α the caller carries. The pose
comes from OpenCV's IPPE (``cv2.solvePnPGeneric``, SOLVEPNP_IPPE), and the
pose with α is refined by the same Gauss–Newton fits as UPnP's
(:func:`uam_drake.vision.upnp.refine_upnp`, or through the lens
:func:`uam_drake.vision.self_calibration.refine_with_lens` with the lens
held), whose covariance says how well a tilted face measures α.

Frames: T target, C camera optical frame, P the plane's frame (origin at
the points' centroid, x_P and y_P their principal directions, z_P the
normal).
"""

import math

import cv2
import numpy as np

from uam_drake.vision import lens as lens_model
from uam_drake.vision.outliers import reprojection_residuals
from uam_drake.vision.self_calibration import (
    CalibratedFrame, LensState, refine_with_lens)
from uam_drake.vision.upnp import (
    UpnpSolution, UpnpTarget, _reprojection_rms, fit_rigid_transform,
    principal_axes, refine_upnp, validate_pixels)

# Below this angle between the plane's normal and the optical axis the
# face counts as seen face-on and α is not measured (its pose is computed
# with the α carried). The homography's two constraints on α² shrink as
# sin² of the tilt while pixel noise does not: for one face of the rig
# (12 corners over 0.3 m) at 0.6 m, α = 800 px and 0.3 px of corner noise,
# the refined α of one frame scatters by 12 % at 5° (and comes out 10 %
# high on average), by 5 % at 10°, 2.5 % at 15° and 1 % at 30°.
MIN_TILT = math.radians(10.0)
# Fewest points a homography with α and the pose (7 unknowns) needs.
MIN_PLANAR_POINTS = 4


def plane_frame(p_T: np.ndarray):
    """(p_TP (3,), R_TP (3, 3)): the plane frame P of coplanar points, its
    origin their centroid, its axes their principal directions (z_P the
    normal, right-handed)."""
    centroid, axes, _ = principal_axes(np.asarray(p_T, dtype=float))
    axes = axes.copy()
    axes[:, 2] = np.cross(axes[:, 0], axes[:, 1])
    return centroid, axes


def focal_from_homography(H: np.ndarray) -> float:
    """α [px] from a plane-to-image homography H (3, 3) whose image side is
    centred on the principal point: the least-squares α² of its two
    orthogonality constraints (module docstring); NaN when they admit no
    positive α² (a face-on plane, or noise beyond what the tilt can
    carry).

    The two equations are taken as the real and imaginary parts of
    (h1 + i h2)ᵀ ω (h1 + i h2) = 0, which an in-plane rotation of the
    plane's axes only turns in phase: the estimate does not depend on how
    the plane's axes are chosen."""
    H = np.asarray(H, dtype=float)
    h1, h2 = H[:, 0], H[:, 1]
    # Rows c + α² d = 0 (the constraints multiplied by α²).
    c = np.array([h1[0] ** 2 + h1[1] ** 2 - h2[0] ** 2 - h2[1] ** 2,
                  2.0 * (h1[0] * h2[0] + h1[1] * h2[1])])
    d = np.array([h1[2] ** 2 - h2[2] ** 2, 2.0 * h1[2] * h2[2]])
    dd = float(d @ d)
    if not dd > 0.0:
        return math.nan
    alpha2 = -float(c @ d) / dd
    if not (math.isfinite(alpha2) and alpha2 > 0.0):
        return math.nan
    return math.sqrt(alpha2)


def plane_homography(target: UpnpTarget, uv: np.ndarray,
                     principal_point) -> np.ndarray:
    """H (3, 3) from the plane frame's (x_P, y_P) to the pixels centred on
    the principal point, by ``cv2.findHomography`` on all points (least
    squares, no outlier rejection: the estimator screens outliers
    itself). OpenCV fits it in single precision (modules/calib3d/src/
    fundam.cpp, findHomography, converts the points to CV_32F), so the α
    it gives is where the double-precision refinement starts, not its
    result."""
    p_TP, R_TP = plane_frame(target.p_T)
    xy_P = (target.p_T - p_TP) @ R_TP[:, :2]
    centred = np.asarray(uv, dtype=float) - np.asarray(principal_point,
                                                       dtype=float)
    H, _ = cv2.findHomography(xy_P, centred, 0)
    if H is None or not np.isfinite(H).all():
        raise ValueError("planar view: no homography fits the points")
    return H


def _camera_matrix(focal_length, principal_point) -> np.ndarray:
    u0, v0 = np.asarray(principal_point, dtype=float).reshape(2)
    return np.array([[focal_length, 0.0, u0], [0.0, focal_length, v0],
                     [0.0, 0.0, 1.0]])


def _ippe_pose(target: UpnpTarget, uv, K, distortion=None):
    """(R_CT, p_CT) of the IPPE solution with the smaller reprojection
    error (OpenCV sorts its two: modules/calib3d/src/solvepnp.cpp,
    solvePnPGeneric, case SOLVEPNP_IPPE); raises ValueError when it finds
    none.

    IPPE is given the points in the plane frame P (z_P = 0) and its pose
    is mapped back to T: points off z = 0 are turned onto it by
    PoseSolver::rotateVec2ZAxis, which for a normal along −z returns
    diag(1, 1, −1), a reflection (modules/calib3d/src/ippe.cpp), and the
    pose of the rig's top face came out mirrored."""
    p_TP, R_TP = plane_frame(target.p_T)
    p_P = (target.p_T - p_TP) @ R_TP
    p_P[:, 2] = 0.0
    count, rvecs, tvecs, _ = cv2.solvePnPGeneric(
        p_P, np.ascontiguousarray(uv, dtype=np.float64), K, distortion,
        flags=cv2.SOLVEPNP_IPPE)
    if not count:
        raise ValueError("planar view: IPPE found no pose")
    R_CP = cv2.Rodrigues(rvecs[0])[0]
    p_CP = np.asarray(tvecs[0], dtype=float).reshape(3)
    # X_CT = X_CP X_PT, with X_PT = (R_TPᵀ, −R_TPᵀ p_TP).
    R_CT = R_CP @ R_TP.T
    return R_CT, p_CP - R_CT @ p_TP


def _tilt(R_CT, target) -> float:
    """The angle [rad] between the plane's normal and the optical axis."""
    normal_C = R_CT @ plane_frame(target.p_T)[1][:, 2]
    return math.acos(min(abs(float(normal_C[2])), 1.0))


def _solution(target, R, t, alpha, uv, pp, *, observable, tilt,
              refined=False, focal_variance=math.nan) -> UpnpSolution:
    """A UpnpSolution of the planar pose (R_CT, p_CT) and α, in the shape
    UPnP's refinements take and return."""
    p_C = target.p_T @ R.T + t
    if not p_C[:, 2].min() > 0.0:
        raise ValueError("planar view: the pose puts points on or behind "
                         "the camera plane")
    return UpnpSolution(
        focal_length=float(alpha), beta=math.nan,
        control_points_T=target.control_points_T,
        control_points_C=target.control_points_T @ R.T + t, points_C=p_C,
        barycentric=target.barycentric, null_vector=np.zeros(12),
        singular_values=np.zeros(12),
        reprojection_rms=_reprojection_rms(p_C, alpha, pp, uv),
        focal_variance=focal_variance, refined=refined,
        focal_observable=observable, plane_tilt=tilt)


def solve_planar(target: UpnpTarget, uv, principal_point,
                 focal_length: float) -> UpnpSolution:
    """The linear planar solution: α from the homography
    (:func:`focal_from_homography`) and the pose by IPPE with it.

    Args:
        target: a planar :class:`UpnpTarget` (``subset_target(...,
            planar=True)``), its control points those of the full set.
        uv: (N, 2) pinhole pixels (the lens removed), same order.
        principal_point: (u0, v0) [px].
        focal_length: α̂ [px], the α carried: the pose's when the view
            does not measure α (``focal_observable`` false: the
            homography gives no positive α², or the plane is tilted less
            than MIN_TILT).
    Returns:
        UpnpSolution (``plane_tilt`` set, ``beta`` NaN).
    Raises:
        ValueError: too few points, bad pixels, no homography or pose, or
            points behind the camera.
    """
    uv, pp = validate_pixels(target, uv, principal_point)
    if len(uv) < MIN_PLANAR_POINTS:
        raise ValueError(f"too few points: a planar view needs at least "
                         f"{MIN_PLANAR_POINTS}, got {len(uv)}")
    if not (math.isfinite(focal_length) and focal_length > 0.0):
        raise ValueError(f"planar view: the carried focal length must be "
                         f"positive, got {focal_length}")
    measured = focal_from_homography(plane_homography(target, uv, pp))
    if math.isfinite(measured):
        R, t = _ippe_pose(target, uv, _camera_matrix(measured, pp))
        tilt = _tilt(R, target)
        if tilt >= MIN_TILT:
            return _solution(target, R, t, measured, uv, pp,
                             observable=True, tilt=tilt)
    R, t = _ippe_pose(target, uv, _camera_matrix(focal_length, pp))
    return _solution(target, R, t, focal_length, uv, pp, observable=False,
                     tilt=_tilt(R, target))


def refine_pose_at_focal(target: UpnpTarget, uv, solution: UpnpSolution,
                         principal_point, distortion=None) -> UpnpSolution:
    """The pose refined with α held at ``solution.focal_length``
    (``cv2.solvePnPRefineLM``, through ``distortion`` if given, on the
    measured pixels ``uv``): the fit of a view that does not measure α.
    Its α variance is inf."""
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    R0, t0 = fit_rigid_transform(target.p_T, solution.points_C)
    rvec, tvec = cv2.solvePnPRefineLM(
        np.ascontiguousarray(target.p_T, dtype=np.float64),
        np.ascontiguousarray(uv, dtype=np.float64),
        _camera_matrix(solution.focal_length, principal_point), distortion,
        cv2.Rodrigues(R0)[0], t0.reshape(3, 1).copy())
    R = cv2.Rodrigues(rvec)[0]
    return _solution(target, R, np.asarray(tvec).reshape(3),
                     solution.focal_length, uv, principal_point,
                     observable=False, tilt=_tilt(R, target), refined=True,
                     focal_variance=math.inf)


def fit_planar(target: UpnpTarget, uv, principal_point,
               focal_length: float) -> UpnpSolution:
    """A planar view through a pinhole: :func:`solve_planar`, then the
    Gauss–Newton fit of the pose and α (:func:`refine_upnp`, whose
    covariance gives α's variance) when the view measures α, else the pose
    alone at ``focal_length`` (:func:`refine_pose_at_focal`, α variance
    inf). Raises ValueError as they do."""
    solution = solve_planar(target, uv, principal_point, focal_length)
    if solution.focal_observable:
        return refine_upnp(target, uv, principal_point, solution)
    return refine_pose_at_focal(target, uv, solution, principal_point)


def fit_planar_with_lens(target: UpnpTarget, uv, uv_pinhole,
                         focal_length: float, lens: LensState,
                         config) -> CalibratedFrame:
    """A planar view through the lens ``lens`` (held at its mean: one
    plane cannot tell the distortion from the pose and α): the linear
    solution on the pinhole pixels ``uv_pinhole``, then the fit through
    the lens on the measured pixels ``uv`` — of the pose and α
    (:func:`refine_with_lens`, estimate=False) when the view measures α,
    of the pose alone at ``focal_length`` otherwise (α variance inf).
    ``config``: the LensFilterConfig. Raises ValueError."""
    pp = lens.mean[:2]
    solution = solve_planar(target, uv_pinhole, pp, focal_length)
    if solution.focal_observable:
        return refine_with_lens(target, uv, solution, lens, config,
                                estimate=False)
    fit = refine_pose_at_focal(target, uv, solution, pp, lens.mean[2:])
    residual = (lens_model.project(fit.points_C, fit.focal_length, pp,
                                   lens.mean[2:]) - uv).reshape(-1)
    rms = math.sqrt(float(residual @ residual) / len(uv))
    return CalibratedFrame(
        focal_length=fit.focal_length, focal_variance=math.inf,
        lens=lens.mean.copy(), lens_covariance=lens.covariance.copy(),
        points_C=fit.points_C, control_points_C=fit.control_points_C,
        reprojection_rms=rms,
        point_residuals=reprojection_residuals(
            fit.points_C, uv, fit.focal_length, pp, lens.mean[2:]),
        residual_variance=float(residual @ residual)
        / max(len(residual) - 6, 1),
        mahalanobis=0.0, iterations=0)
