"""Image-based servo laws v_c = −Λ J⁺ e (Eq. 9): uncalibrated (UIBVS, the
paper's Sec. II) and classical IBVS (the baseline).

Plain numpy; the LeafSystems in ``uam_drake.control.estimator`` wrap these.
Camera twist v_c = [t; Ω] is expressed in the camera frame C.
"""

from dataclasses import dataclass

import numpy as np

from uam_drake import linalg
from uam_drake.vision.image_jacobian import (
    validate_points, image_jacobian, image_jacobian_checked, project_checked)

# Smallest singular value of the image Jacobian relative to its largest below
# which the servo refuses to act (a classical IBVS singularity,
# docs/equations.md §2).
SINGULAR_TOLERANCE = 1e-6


class ServoSingularError(ValueError):
    """The image Jacobian is (numerically) singular: no twist is defined."""


@dataclass(frozen=True)
class ServoStep:
    """One evaluation of a servo law.

    Attributes:
        twist: (6,) commanded camera twist [t; Ω] in C, after speed limits.
        sigma: (6,) σ_S = J⁺ e (Eq. 13), before the gain.
        error: (2k,) image error e = s − s* [px].
        features: (2k,) current features s [px].
        desired_features: (2k,) s* [px].
        jacobian: (2k, 6) image Jacobian used.
        min_singular_value: σ_min of the Jacobian.
    """

    twist: np.ndarray
    sigma: np.ndarray
    error: np.ndarray
    features: np.ndarray
    desired_features: np.ndarray
    jacobian: np.ndarray
    min_singular_value: float


def limit_twist(twist, max_linear_speed: float, max_angular_speed: float
                ) -> np.ndarray:
    """Scales the whole twist (direction kept) so ‖t‖ ≤ max_linear_speed and
    ‖Ω‖ ≤ max_angular_speed."""
    twist = np.asarray(twist, dtype=float)
    scale = 1.0
    # np.linalg.norm of a vector, without its overhead.
    linear, angular = np.sqrt((twist[:3].dot(twist[:3]),
                               twist[3:].dot(twist[3:])))
    if linear > max_linear_speed:
        scale = min(scale, max_linear_speed / linear)
    if angular > max_angular_speed:
        scale = min(scale, max_angular_speed / angular)
    return twist * scale


def adaptive_gain(x, gain_at_zero: float, gain_at_infinity: float,
                  slope_at_zero: float):
    """λ(x) = a·exp(−b·x) + c with a = λ0 − λ∞, b = λ'0 / a, c = λ∞: the
    gain is λ0 at x = 0, tends to λ∞ as x → ∞ and has the slope λ'0 at 0
    (the adaptive gain of ViSP, lagadic/visp
    modules/vs/src/vpAdaptiveGain.cpp, ``initStandard`` and
    ``value_const``; with λ0 = λ∞ it is the constant λ0, b = 0 there).
    ``x`` ≥ 0, a scalar or array (the image error's infinity norm [px] in
    the servo, :func:`servo_law`)."""
    a = gain_at_zero - gain_at_infinity
    b = slope_at_zero / a if abs(a) > np.finfo(float).eps else 0.0
    return a * np.exp(-b * np.asarray(x, dtype=float)) + gain_at_infinity


def servo_law(jacobian: np.ndarray, error: np.ndarray, gain) -> tuple:
    """σ = J⁺ e and v_c = −Λ σ (Eq. 9), with J⁺ = (JᵀJ)⁻¹Jᵀ.

    ``gain`` is a scalar λ (Λ = λ I), a (6, 6) matrix, or a callable of the
    image error ``e`` returning either (an adaptive gain, e.g.
    :class:`AdaptiveGain`). Raises ServoSingularError if J is rank
    deficient. Returns (twist, sigma, σ_min).
    """
    if callable(gain):
        gain = gain(error)
    JtJ = jacobian.T @ jacobian
    eigenvalues, eigenvectors = linalg.eigh(JtJ)
    # σ_i² = eigenvalues of JᵀJ (ascending).
    if not eigenvalues[0] > SINGULAR_TOLERANCE**2 * eigenvalues[-1]:
        ratio = np.sqrt(max(eigenvalues[0], 0.0) / max(eigenvalues[-1], 1e-300))
        raise ServoSingularError(
            f"singular image Jacobian: σ_min/σ_max = {ratio:.3g}")
    sigma = eigenvectors @ ((eigenvectors.T @ (jacobian.T @ error))
                            / eigenvalues)
    gain = np.asarray(gain, dtype=float)
    twist = -(gain @ sigma if gain.ndim == 2 else gain * sigma)
    return twist, sigma, float(np.sqrt(eigenvalues[0]))


@dataclass(frozen=True)
class AdaptiveGain:
    """λ(‖e‖∞) of :func:`adaptive_gain` on the image error e [px] (ViSP's
    vpAdaptiveGain applied to a vector takes its infinity norm, as here).
    λ0, λ∞ [1/s]; λ'0 [1/(s·px)]."""

    gain_at_zero: float
    gain_at_infinity: float
    slope_at_zero: float

    def __call__(self, error) -> float:
        x = float(np.abs(error).max()) if np.size(error) else 0.0
        return float(adaptive_gain(x, self.gain_at_zero,
                                   self.gain_at_infinity, self.slope_at_zero))


def rescale_to_focal(points_C: np.ndarray, measured_focal_length: float,
                     focal_length: float) -> np.ndarray:
    """Points with the same image under ``focal_length`` as ``points_C`` has
    under ``measured_focal_length``, at the same depth: x, y scaled by
    α_m/α̂. Used when a filtered α̂ replaces the per-frame α_m."""
    scale = measured_focal_length / focal_length
    return points_C * np.array([scale, scale, 1.0])


def uibvs_step(control_points_C, focal_length: float, principal_point,
               desired_control_points_C=None, *, desired_features=None,
               gain=0.125, max_linear_speed=np.inf, max_angular_speed=np.inf
               ) -> ServoStep:
    """The uncalibrated servo law (Eqs. 8–9) on the four control points.

    Args:
        control_points_C: (4, 3) control points in C from UPnP (consistent
            with ``focal_length``: their projection with it is the image).
        focal_length: α̂ [px].
        principal_point: (u0, v0) [px].
        desired_control_points_C: (4, 3) control points in the desired camera
            frame Cd; s* is their projection with α̂, re-computed every call
            (docs/equations.md §3, the desired features s*).
        desired_features: (8,) fixed s* instead (teach-by-showing: the
            control-point image the real camera saw at the desired pose).
    Exactly one of the two desired arguments must be given.
    """
    if (desired_control_points_C is None) == (desired_features is None):
        raise ValueError(
            "give exactly one of desired_control_points_C, desired_features")
    # Validated once here for both the projection and the Jacobian.
    control_points_C = validate_points(control_points_C)
    s = project_checked(control_points_C, focal_length,
                        principal_point).reshape(-1)
    if desired_features is None:
        s_star = project_checked(validate_points(desired_control_points_C),
                                 focal_length, principal_point).reshape(-1)
    else:
        s_star = np.asarray(desired_features, dtype=float).reshape(-1)
        if s_star.shape != s.shape:
            raise ValueError(f"desired_features must have {s.size} entries")
    error = s - s_star
    J = image_jacobian_checked(control_points_C, focal_length)
    twist, sigma, smin = servo_law(J, error, gain)
    return ServoStep(limit_twist(twist, max_linear_speed, max_angular_speed),
                     sigma, error, s, s_star, J, smin)


def classical_ibvs_step(uv, depths, assumed_focal_length: float,
                        principal_point, desired_features, *, gain=0.125,
                        max_linear_speed=np.inf, max_angular_speed=np.inf
                        ) -> ServoStep:
    """Classical point IBVS with a fixed, possibly wrong focal length α0.

    The interaction matrix is α0 L(x_n, y_n, Z) with normalized coordinates
    x_n = (u − u0)/α0 from the measured pixels and the given depths Z.

    Args:
        uv: (k, 2) measured pixels.
        depths: (k,) depths Z used in the interaction matrix [m] (true, PnP
            with α0, or the desired-pose depths).
        assumed_focal_length: α0 [px].
        principal_point: (u0, v0) [px].
        desired_features: (2k,) s* [px] (from the assumed camera model, or
            taught).
    """
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    depths = np.asarray(depths, dtype=float).reshape(-1)
    pp = np.asarray(principal_point, dtype=float).reshape(2)
    normalized = (uv - pp) / assumed_focal_length
    points = np.column_stack((normalized * depths[:, None], depths))
    J = image_jacobian(points, assumed_focal_length)
    s = uv.reshape(-1)
    s_star = np.asarray(desired_features, dtype=float).reshape(-1)
    error = s - s_star
    twist, sigma, smin = servo_law(J, error, gain)
    return ServoStep(limit_twist(twist, max_linear_speed, max_angular_speed),
                     sigma, error, s, s_star, J, smin)
