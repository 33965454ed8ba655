"""Self-calibration in the loop (docs/lens.md §2): the pose of the target,
the focal length α and the lens — principal point (u0, v0) and OpenCV's
distortion [k1, k2, p1, p2, k3] — from one frame's corners, with the lens
carried across frames by a Gaussian filter (beyond the paper).

One frame is a maximum a posteriori fit: the reprojection error of every
corner through the lens model of :mod:`uam_drake.vision.lens`, weighted by
the running estimate of the corner noise, plus the filter's prior on the
lens. α has no prior here (the scalar α filter of
:mod:`uam_drake.vision.upnp` fuses it, so a zoom is still followed), the
pose none. The fit's inverse Hessian gives the posterior of the lens,
which becomes the filter's state; where a frame holds no information on a
parameter (a small rig in the middle of the image says little of k2) the
posterior is the prior, so the estimate cannot wander, and the posterior
standard deviation reports how well each parameter is known.

Frames: T target, C camera optical frame.
"""

from dataclasses import dataclass

import math

import cv2
import numpy as np

from uam_drake import linalg
from uam_drake.geometry import exp_so3
from uam_drake.vision.config import LensFilterConfig
from uam_drake.vision.lens import (
    DISTORTION_SIZE, distort, distortion_partials)
from uam_drake.vision.upnp import (
    UpnpSolution, fit_rigid_transform, prepare_target)

# The lens state, in this order: the principal point, then OpenCV's
# distortion.
LENS_NAMES = ("u0", "v0", "k1", "k2", "p1", "p2", "k3")
LENS_SIZE = len(LENS_NAMES)
# cv2.undistortPoints's stopping rule in pinhole_pixels: at most 50
# iterations, or the implied pixel within 1e-6 px of the measured one.
UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS,
                      50, 1e-6)
# A pinhole pixel whose distorted image misses the measured pixel by more
# than this [px] has no preimage (beyond the fold): NaN.
UNDISTORT_MISFIT = 1e-3
# The intrinsics a frame reports: α, then the lens.
INTRINSIC_NAMES = ("alpha",) + LENS_NAMES
INTRINSIC_SIZE = len(INTRINSIC_NAMES)


@dataclass(frozen=True)
class LensState:
    """The lens filter: mean (7,) [u0, v0 px; k1, k2, p1, p2, k3], its
    covariance (7, 7), the running corner-noise variance [px²] and the
    count of consecutive frames whose lens update was gated out."""

    mean: np.ndarray
    covariance: np.ndarray
    pixel_variance: float
    rejections: int = 0

    @property
    def principal_point(self) -> np.ndarray:
        return self.mean[:2]

    @property
    def distortion(self) -> np.ndarray:
        return self.mean[2:]

    def to_vector(self) -> np.ndarray:
        return np.concatenate([self.mean, self.covariance.reshape(-1),
                               [self.pixel_variance, self.rejections]])

    @staticmethod
    def from_vector(x) -> "LensState":
        x = np.asarray(x, dtype=float)
        n = LENS_SIZE
        return LensState(x[:n].copy(),
                         x[n:n + n * n].reshape(n, n).copy(),
                         float(x[n + n * n]), int(round(x[n + n * n + 1])))


def IntrinsicsSummary(values, std) -> dict:
    """The summary keys of the estimator's ``intrinsics`` output (8:
    α, the lens) and its ``intrinsics_std``, named as ``simulate`` and
    ``deploy`` write them."""
    return dict(
        focal_length_estimate=float(values[0]),
        principal_point_estimate=[float(x) for x in values[1:3]],
        distortion_estimate=[float(x) for x in values[3:8]],
        intrinsics_std=dict(zip(INTRINSIC_NAMES, (float(x) for x in std))))


def prior_std(config: LensFilterConfig) -> np.ndarray:
    """(7,) the prior's standard deviations, in :data:`LENS_NAMES` order."""
    return np.array([config.principal_point_std] * 2
                    + list(config.distortion_std), dtype=float)


def estimated_mask(config: LensFilterConfig) -> np.ndarray:
    """(7,) which lens parameters are estimated: those with a positive
    prior standard deviation (a zero one holds the parameter at its prior
    mean)."""
    return prior_std(config) > 0.0


def lens_filter_init(principal_point, distortion,
                     config: LensFilterConfig) -> LensState:
    """The prior: the given principal point (the image centre, unless
    known) and distortion (zeros, unless known) with the configured
    standard deviations."""
    mean = np.concatenate([np.asarray(principal_point, float).reshape(2),
                           np.asarray(distortion, float).reshape(
                               DISTORTION_SIZE)])
    return LensState(mean, np.diag(prior_std(config) ** 2),
                     config.initial_pixel_std ** 2)


def lens_filter_predict(state: LensState, dt: float,
                        config: LensFilterConfig) -> LensState:
    """The random walk of the lens over dt [s] (a fixed lens: small; the
    estimated parameters only)."""
    q = np.array([config.principal_point_process_std] * 2
                 + list(config.distortion_process_std)) ** 2
    q = np.where(estimated_mask(config), q, 0.0)
    return LensState(state.mean, state.covariance + np.diag(q * dt),
                     state.pixel_variance, state.rejections)


@dataclass(frozen=True)
class CalibratedFrame:
    """The result of :func:`refine_with_lens`.

    Attributes:
        focal_length: α [px] of this frame.
        focal_variance: its variance [px²], marginal over the pose and the
            lens.
        lens: (7,) the lens after this frame (:data:`LENS_NAMES`).
        lens_covariance: (7, 7) its covariance (the prior's for the
            parameters this frame held fixed).
        points_C: (N, 3) target points in C [m].
        control_points_C: (4, 3) the UPnP control points in C [m].
        reprojection_rms: RMS pixel residual through the lens [px].
        point_residuals: (N,) each point's pixel residual through the lens
            [px] (what a false detection's screening reads).
        residual_variance: the residual's variance per pixel coordinate
            [px²], for the degrees of freedom fitted.
        mahalanobis: the lens update's distance from the prior in its own
            standard deviations (0 when nothing is estimated).
        iterations: Levenberg–Marquardt iterations taken.
    """

    focal_length: float
    focal_variance: float
    lens: np.ndarray
    lens_covariance: np.ndarray
    points_C: np.ndarray
    control_points_C: np.ndarray
    reprojection_rms: float
    point_residuals: np.ndarray
    residual_variance: float
    mahalanobis: float
    iterations: int


def _project(p_T, uv_T, R, t, alpha, lens):
    """The pixel residuals (2N,: every u, then every v) of the target seen
    from (R, t) through (α, lens) against the measured pixels ``uv_T``
    (2, N), and the intermediates of their Jacobian; None when a point is
    on or behind the camera plane or where the lens's radial map has
    folded (its slope 1 + 3 k1 r² + 5 k2 r⁴ + 7 k3 r⁶ not positive: no lens
    images there; without this check a tiny α and a wide-angle polynomial
    fit any few corners)."""
    q = p_T @ R.T
    p_C = q + t
    z = p_C[:, 2]
    if not z.min() > 0.0:
        return None
    inv_z = 1.0 / z
    x, y = p_C[:, 0] * inv_z, p_C[:, 1] * inv_z
    parts = distortion_partials(x, y, lens[2:])
    r2, r4 = parts[5], parts[6]
    k1, k2, k3 = lens[2], lens[3], lens[6]
    if not (1.0 + 3.0 * k1 * r2 + 5.0 * k2 * r4
            + 7.0 * k3 * r4 * r2).min() > 0.0:
        return None
    n = len(p_T)
    residual = np.empty(2 * n)
    np.multiply(alpha, parts[0], out=residual[:n])
    np.multiply(alpha, parts[1], out=residual[n:])
    residual.reshape(2, n)[...] += lens[:2, None] - uv_T
    return residual, (q, inv_z, x, y, parts)


def _jacobian(alpha, columns, intermediates) -> np.ndarray:
    """(2N, 7 + len(columns)), rows as :func:`_project`'s residual:
    d residual / d (δθ (left rotation), δt, δα, the estimated lens
    parameters ``columns`` of :data:`LENS_NAMES`)."""
    q, inv_z, x, y, (x_d, y_d, dxx, cross, dyy, r2, r4, xy2) = intermediates
    n = len(q)
    J = np.empty((2, n, 7 + len(columns)))
    # d pixel / d p_C through d (x, y) / d p_C = [[1, 0, −x], [0, 1, −y]]/z.
    a_z = alpha * inv_z
    ax, ay = J[:, :, 3], J[:, :, 4]
    np.multiply(a_z, dxx, out=ax[0])
    np.multiply(a_z, cross, out=ax[1])
    ay[0] = ax[1]
    np.multiply(a_z, dyy, out=ay[1])
    az = J[:, :, 5]
    np.negative(ax * x + ay * y, out=az)
    # p_C = Exp(δθ) q + t + δt: the rotation columns are q × a.
    qx, qy, qz = q[:, 0], q[:, 1], q[:, 2]
    J[:, :, 0] = qy * az - qz * ay
    J[:, :, 1] = qz * ax - qx * az
    J[:, :, 2] = qx * ay - qy * ax
    J[0, :, 6], J[1, :, 6] = x_d, y_d
    if len(columns):
        # d pixel / d lens, in LENS_NAMES order: (u0, v0), then α times
        # d (x_d, y_d) / d [k1, k2, p1, p2, k3].
        L = np.zeros((2, n, LENS_SIZE))
        L[0, :, 0] = L[1, :, 1] = 1.0
        a_x, a_y = alpha * x, alpha * y
        L[0, :, 2], L[1, :, 2] = a_x * r2, a_y * r2
        L[0, :, 3], L[1, :, 3] = a_x * r4, a_y * r4
        a_xy2 = alpha * xy2
        L[0, :, 4] = L[1, :, 5] = a_xy2
        L[0, :, 5] = alpha * (r2 + 2.0 * x * x)
        L[1, :, 4] = alpha * (r2 + 2.0 * y * y)
        r6 = r4 * r2
        L[0, :, 6], L[1, :, 6] = a_x * r6, a_y * r6
        J[:, :, 7:] = L[:, :, columns]
    return J.reshape(2 * n, -1)


def _rms(residual: np.ndarray) -> float:
    return math.sqrt(float(residual @ residual) / (len(residual) / 2))


def refine_with_lens(p_T, uv, solution: UpnpSolution, prior: LensState,
                     config: LensFilterConfig, *, estimate: bool = True
                     ) -> CalibratedFrame:
    """The maximum a posteriori (pose, α, lens) of one frame.

    Args:
        p_T: (N, 3) target points in T [m], or their UpnpTarget.
        uv: (N, 2) measured (distorted) pixels, same order.
        solution: UPnP's solution on the same points, from the pixels with
            the prior's lens removed (:func:`pinhole_pixels`); its pose and
            α start the iteration.
        prior: the lens filter's predicted state (its mean starts the lens,
            its covariance is the prior's; its pixel variance weights the
            corners).
        config: iterations, tolerance and the parameters estimated.
        estimate: false holds the lens at the prior's mean (a fit of pose
            and α through a known lens); so do fewer than
            ``config.min_points`` corners.
    Returns:
        CalibratedFrame.
    Raises:
        ValueError: the iteration leaves points behind the camera or does
            not give a finite, positive α.
    """
    target = prepare_target(p_T)
    p_T = target.p_T
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    uv_T = np.ascontiguousarray(uv.T)
    R, t = fit_rigid_transform(p_T, solution.points_C)
    alpha = float(solution.focal_length)
    lens = prior.mean.astype(float).copy()
    if len(p_T) < config.min_points:
        # Too few corners to tell the lens from the pose and α.
        estimate = False
    mask = estimated_mask(config) if estimate else np.zeros(LENS_SIZE, bool)
    columns = np.flatnonzero(mask)
    m = len(columns)
    weight = 1.0 / max(prior.pixel_variance, config.pixel_std_floor ** 2)
    if m:
        information = linalg.inv(prior.covariance[columns][:, columns])
    else:
        information = np.zeros((0, 0))
    prior_mean = prior.mean[columns]

    def evaluate(R, t, alpha, lens):
        """(cost, residual, intermediates) or None."""
        out = _project(p_T, uv_T, R, t, alpha, lens)
        if out is None:
            return None
        residual, intermediates = out
        deviation = lens[columns] - prior_mean
        cost = (weight * float(residual @ residual)
                + float(deviation @ information @ deviation))
        return cost, residual, intermediates

    current = evaluate(R, t, alpha, lens)
    if current is None:
        raise ValueError("points behind the camera, or beyond the lens's "
                         "fold, at the UPnP start")
    damping = config.initial_damping
    iterations = 0
    size = 7 + m
    def hessian(J):
        """The Gauss–Newton Hessian of the cost at the Jacobian J."""
        H = weight * (J.T @ J)
        if m:
            H[7:, 7:] += information
        return H

    # H is always the Hessian at the current point: computed once per
    # Jacobian, it serves the next step and, at the end, the covariance.
    J = _jacobian(alpha, columns, current[2])
    H = hessian(J)
    for iterations in range(1, config.iterations + 1):
        cost, residual, _ = current
        g = weight * (J.T @ residual)
        if m:
            g[7:] += information @ (lens[columns] - prior_mean)
        diagonal = H.diagonal().copy()
        scale = np.concatenate([[1.0, 1.0, 1.0], np.abs(t), [alpha],
                                np.maximum(np.abs(lens[columns]), 1.0)])
        accepted = converged = False
        for _ in range(8):
            damped = H.copy()
            damped.flat[::size + 1] += damping * diagonal + 1e-300
            step = -linalg.solve(damped, g)
            if damping < 1e-3 and np.all(np.abs(step)
                                         <= config.tolerance * scale):
                # A Gauss–Newton step this small changes nothing: done,
                # without paying for its evaluation.
                converged = True
                break
            alpha_new = alpha + step[6]
            if alpha_new > 0.0:
                R_new = exp_so3(step[0:3]) @ R
                t_new = t + step[3:6]
                lens_new = lens.copy()
                lens_new[columns] += step[7:]
                candidate = evaluate(R_new, t_new, alpha_new, lens_new)
                if candidate is not None and candidate[0] <= cost:
                    R, t, alpha, lens = R_new, t_new, alpha_new, lens_new
                    current = candidate
                    damping = max(damping / 10.0, 1e-12)
                    accepted = True
                    break
            damping *= 10.0
        if converged or not accepted:
            break
        J = _jacobian(alpha, columns, current[2])
        H = hessian(J)
        if np.all(np.abs(step) <= config.tolerance * scale):
            break
    cost, residual, _ = current
    if not (math.isfinite(alpha) and alpha > 0.0
            and math.isfinite(cost)):
        raise ValueError(f"self-calibration diverged: focal length {alpha}")
    try:
        covariance = linalg.inv(H)
    except np.linalg.LinAlgError:
        covariance = np.full_like(H, np.inf)
    # What the frame did not estimate keeps the prior's covariance.
    lens_covariance = prior.covariance.copy()
    mahalanobis = 0.0
    if m:
        block = covariance[7:, 7:]
        lens_covariance[np.ix_(columns, columns)] = 0.5 * (block + block.T)
        shift = lens[columns] - prior_mean
        mahalanobis = math.sqrt(max(float(shift @ information @ shift), 0.0))
    p_C = p_T @ R.T + t
    return CalibratedFrame(
        focal_length=float(alpha), focal_variance=float(covariance[6, 6]),
        lens=lens, lens_covariance=lens_covariance, points_C=p_C,
        control_points_C=target.control_points_T @ R.T + t,
        reprojection_rms=_rms(residual),
        point_residuals=np.hypot(residual[:len(p_T)], residual[len(p_T):]),
        residual_variance=float(residual @ residual)
        / max(len(residual) - size, 1),
        mahalanobis=mahalanobis,
        iterations=iterations)


def pinhole_pixels(uv, focal_length: float, lens: np.ndarray) -> np.ndarray:
    """The measured pixels with the lens ``lens`` (:data:`LENS_NAMES`)
    removed: where a pinhole with the same α and principal point sees
    them (UPnP's input), NaN for a pixel the lens cannot have imaged.

    OpenCV's ``cv2.undistortPoints`` inverts the lens by a damped
    fixed-point iteration, stopping once the pixel it implies is within
    :data:`UNDISTORT_CRITERIA`'s epsilon of the measured one
    (modules/calib3d/src/undistort.dispatch.cpp,
    cvUndistortPointsInternal). It returns a point for every pixel,
    settled or not, so each is distorted back: one that misses its pixel
    by more than :data:`UNDISTORT_MISFIT` (beyond the lens's fold, where
    no point maps to it) is NaN. The fit after UPnP goes through the
    exact lens model anyway; this is only its start."""
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    lens = np.asarray(lens, dtype=float)
    if not lens[2:].any():
        return uv.copy()
    pp = lens[:2]
    K = np.array([[focal_length, 0.0, pp[0]], [0.0, focal_length, pp[1]],
                  [0.0, 0.0, 1.0]])
    out = cv2.undistortPoints(uv.reshape(-1, 1, 2), K, lens[2:], None, K,
                              criteria=UNDISTORT_CRITERIA).reshape(-1, 2)
    back = focal_length * distort((out - pp) / focal_length, lens[2:]) + pp
    out[~(np.abs(back - uv).max(axis=1) <= UNDISTORT_MISFIT)] = np.nan
    return out


def lens_filter_update(prior: LensState, frame: CalibratedFrame,
                       config: LensFilterConfig):
    """The filter's state after a frame, and whether the frame's lens was
    taken: its posterior, or the prior when the update lies beyond
    ``config.gate_sigma`` standard deviations (a false detection, a
    corner off by pixels); the corner-noise variance follows the frame's
    residual either way."""
    variance = max((1.0 - config.pixel_variance_rate) * prior.pixel_variance
                   + config.pixel_variance_rate * frame.residual_variance,
                   config.pixel_std_floor ** 2)
    if frame.mahalanobis > config.gate_sigma:
        return LensState(prior.mean, prior.covariance, variance,
                         prior.rejections + 1), False
    return LensState(frame.lens.copy(), frame.lens_covariance.copy(),
                     variance, 0), True


def is_new_view(uv, visible, key_uv, key_visible, *, motion: float,
                min_points: int) -> bool:
    """Whether a frame shows the rig anew since the last frame that updated
    the lens (the keyframe): its corners seen in both moved by ``motion``
    px RMS or more, or fewer than ``min_points`` corners are seen in both.
    A camera holding still sees the same corners with the same detector
    errors frame after frame; counted as new information each time they
    would pull the lens toward that one view's error.

    Args:
        uv, key_uv: (N, 2) pixels of this frame and of the keyframe.
        visible, key_visible: (N,) which corners each saw.
    """
    both = np.asarray(visible, bool) & np.asarray(key_visible, bool)
    if np.count_nonzero(both) < min_points:
        return True
    d = np.asarray(uv, float)[both] - np.asarray(key_uv, float)[both]
    return bool(math.sqrt(float(np.einsum("ij,ij->", d, d)) / len(d))
                >= motion)
