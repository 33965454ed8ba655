"""Pinhole projection and the calibration-free image Jacobian (MATH.md §2).

Camera frame C: z out of the lens, x right, y down (Drake's and OpenCV's
convention). Square pixels, zero skew, known principal point (u0, v0), focal
length ``focal_length`` in pixels.
"""

import numpy as np


def _as_points(points_C) -> np.ndarray:
    points_C = np.asarray(points_C, dtype=float)
    if points_C.ndim == 1 and points_C.size == 3:
        points_C = points_C.reshape(1, 3)
    if points_C.ndim != 2 or points_C.shape[1] != 3:
        raise ValueError(
            f"points_C must have shape (k, 3); got {points_C.shape}")
    if not np.all(np.isfinite(points_C)):
        raise ValueError("points_C contains NaN or inf")
    if np.any(points_C[:, 2] <= 0.0):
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
    u0, v0 = np.asarray(principal_point, dtype=float).reshape(2)
    z = points_C[:, 2]
    return np.column_stack((focal_length * points_C[:, 0] / z + u0,
                            focal_length * points_C[:, 1] / z + v0))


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
    xn, yn = x / z, y / z
    k = points_C.shape[0]
    J = np.empty((2 * k, 6))
    a = focal_length
    J[0::2, 0] = -a / z
    J[0::2, 1] = 0.0
    J[0::2, 2] = a * xn / z
    J[0::2, 3] = a * xn * yn
    J[0::2, 4] = -a * (1.0 + xn * xn)
    J[0::2, 5] = a * yn
    J[1::2, 0] = 0.0
    J[1::2, 1] = -a / z
    J[1::2, 2] = a * yn / z
    J[1::2, 3] = a * (1.0 + yn * yn)
    J[1::2, 4] = -a * xn * yn
    J[1::2, 5] = -a * xn
    return J
