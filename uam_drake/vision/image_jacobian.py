"""Pinhole projection and the calibration-free image Jacobian
(docs/equations.md §2).

Camera frame C: z out of the lens, x right, y down (Drake's and OpenCV's
convention). Square pixels, zero skew, known principal point (u0, v0), focal
length ``focal_length`` in pixels.
"""

import numpy as np


def _as_points(points_C) -> np.ndarray:
    if not (isinstance(points_C, np.ndarray) and points_C.dtype == float):
        points_C = np.asarray(points_C, dtype=float)
    if points_C.ndim == 1 and points_C.size == 3:
        points_C = points_C.reshape(1, 3)
    if points_C.ndim != 2 or points_C.shape[1] != 3:
        raise ValueError(
            f"points_C must have shape (k, 3); got {points_C.shape}")
    # One reduction catches NaN and inf anywhere (inf − inf is NaN too).
    if not np.isfinite(points_C.sum()):
        raise ValueError("points_C contains NaN or inf")
    if not points_C[:, 2].min() > 0.0:
        raise ValueError(
            "points_C has a point on or behind the camera plane (z <= 0)")
    return points_C


def project(points_C, focal_length: float, principal_point) -> np.ndarray:
    """Pinhole projection u = α x/z + u0, v = α y/z + v0 (Eq. 6).

    Args:
        points_C: (k, 3) points in the camera frame, z > 0.
        focal_length: α [px].
        principal_point: (u0, v0) [px].
    Returns:
        (k, 2) pixel coordinates.
    Raises:
        ValueError: for NaN/inf, wrong shapes or points with z <= 0.
    """
    points_C = _as_points(points_C)
    return (focal_length * points_C[:, :2] / points_C[:, 2:3]
            + np.asarray(principal_point, dtype=float).reshape(2))


def image_jacobian(points_C, focal_length: float) -> np.ndarray:
    """The calibration-free image Jacobian of Eq. 8 for k points.

    With c_j = β [v_x, v_y, α v_z] (the UPnP control points, Eq. 3), Eq. 8 is
    the pixel interaction matrix α L(x/z, y/z, z); this function evaluates it
    from the points in C and the focal length directly, which is the same
    matrix entry by entry.

    Args:
        points_C: (k, 3) points in the camera frame, z > 0.
        focal_length: α [px], positive.
    Returns:
        (2k, 6) matrix J with ṡ = J v_c, rows (u_1, v_1, u_2, v_2, ...),
        columns the camera twist [t; Ω] expressed in C, for a static point
        (ċ = −t − Ω × c).
    """
    points_C = _as_points(points_C)
    if not (np.isfinite(focal_length) and focal_length > 0.0):
        raise ValueError(f"focal_length must be positive; got {focal_length}")
    x, y, z = points_C.T
    inv_z = 1.0 / z
    xn, yn = x * inv_z, y * inv_z
    zero = np.zeros_like(z)
    # (2, 6, k) → (k, 2, 6) → (2k, 6): rows u_1, v_1, u_2, v_2, ...
    J = focal_length * np.array([
        [-inv_z, zero, xn * inv_z, xn * yn, -(1.0 + xn * xn), yn],
        [zero, -inv_z, yn * inv_z, 1.0 + yn * yn, -xn * yn, -xn]])
    return J.transpose(2, 0, 1).reshape(-1, 6)
