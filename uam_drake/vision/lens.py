"""The lens: OpenCV's five-coefficient distortion model
(docs/lens.md §1) on normalized image coordinates, in plain numpy.

A point p_C = (X, Y, Z) in the camera optical frame C has normalized
coordinates x = X/Z, y = Y/Z; with r² = x² + y² the lens moves them to

    x_d = x (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2 x²)
    y_d = y (1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2 y²) + 2 p2 x y

and the pixel is (u, v) = α (x_d, y_d) + (u0, v0), pixel centres at
integers. The coefficients are ordered as OpenCV orders them,
``[k1, k2, p1, p2, k3]``; ``cv2.projectPoints`` is the reference the tests
hold these functions to.
"""

import functools
import math

import numpy as np

# Entries of a distortion vector, in OpenCV's order.
DISTORTION_SIZE = 5
NO_DISTORTION = (0.0, 0.0, 0.0, 0.0, 0.0)


def as_distortion(distortion) -> np.ndarray:
    """``distortion`` as a float (5,) array; None is no distortion. Raises
    ValueError for another length or a non-finite entry."""
    if distortion is None:
        return np.zeros(DISTORTION_SIZE)
    d = np.asarray(distortion, dtype=float).reshape(-1)
    if d.size != DISTORTION_SIZE:
        raise ValueError(f"a distortion has {DISTORTION_SIZE} entries "
                         f"[k1, k2, p1, p2, k3], got {d.size}")
    if not np.isfinite(d).all():
        raise ValueError("the distortion contains NaN or inf")
    return d


def distort(xy: np.ndarray, distortion) -> np.ndarray:
    """Normalized undistorted (N, 2) coordinates to distorted ones."""
    k1, k2, p1, p2, k3 = as_distortion(distortion)
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xy_d = np.empty_like(xy, dtype=float)
    xy_d[:, 0] = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    xy_d[:, 1] = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return xy_d


def distortion_partials(x: np.ndarray, y: np.ndarray, d):
    """The distorted coordinates of (x, y) (1-D arrays) and the four
    entries of d (x_d, y_d) / d (x, y), plus r² and r⁴ for the
    coefficients' columns."""
    k1, k2, p1, p2, k3 = d
    xx, yy, xy2 = x * x, y * y, 2.0 * x * y
    r2 = xx + yy
    r4 = r2 * r2
    radial = 1.0 + k1 * r2 + k2 * r4 + k3 * r4 * r2
    # d radial / d r², doubled.
    slope2 = 2.0 * k1 + 4.0 * k2 * r2 + 6.0 * k3 * r4
    x_d = x * radial + p1 * xy2 + p2 * (r2 + 2.0 * xx)
    y_d = y * radial + p1 * (r2 + 2.0 * yy) + p2 * xy2
    cross = xy2 * 0.5 * slope2 + 2.0 * (p1 * x + p2 * y)
    dxx = radial + xx * slope2 + 2.0 * p1 * y + 6.0 * p2 * x
    dyy = radial + yy * slope2 + 6.0 * p1 * y + 2.0 * p2 * x
    return x_d, y_d, dxx, cross, dyy, r2, r4, xy2


def undistort(xy_d: np.ndarray, distortion, *, iterations: int = 20,
              tolerance: float = 1e-10) -> np.ndarray:
    """The inverse of :func:`distort`: Newton's method on the 2×2 system of
    each point, started at the distorted coordinates. Within the radius
    where the radial map still increases (:func:`fold_radius`) it converges
    to the one undistorted point; a point whose iteration does not settle
    is NaN."""
    d = as_distortion(distortion)
    xy_d = np.asarray(xy_d, dtype=float).reshape(-1, 2)
    if not d.any():
        return xy_d.copy()
    target_x, target_y = xy_d[:, 0], xy_d[:, 1]
    # Start from the radial map inverted to first order (x = x_d / radial
    # at x_d): one Newton step closer than x_d itself.
    k1, k2, _, _, k3 = d
    r2 = target_x * target_x + target_y * target_y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    radial = np.where(radial > 0.1, radial, 1.0)
    x, y = target_x / radial, target_y / radial
    misfit = np.full(len(x), np.inf)
    for _ in range(iterations):
        x_d, y_d, a, b, e, *_ = distortion_partials(x, y, d)
        f_x = x_d - target_x
        f_y = y_d - target_y
        misfit = np.maximum(np.abs(f_x), np.abs(f_y))
        det = a * e - b * b
        x -= (e * f_x - b * f_y) / det
        y -= (a * f_y - b * f_x) / det
        # Newton converges quadratically: once the misfit before this
        # step is below the tolerance, the step leaves it far smaller.
        if not misfit.max() > tolerance:
            break
    xy = np.stack([x, y], axis=1)
    xy[~(misfit <= max(tolerance, 1e-9))] = np.nan
    return xy


def project(p_C: np.ndarray, focal_length: float, principal_point,
            distortion) -> np.ndarray:
    """Pixels (N, 2) of points p_C (N, 3) in front of the camera through
    the lens (the model of this module's docstring)."""
    p_C = np.asarray(p_C, dtype=float).reshape(-1, 3)
    xy = p_C[:, :2] / p_C[:, 2:3]
    return (focal_length * distort(xy, distortion)
            + np.asarray(principal_point, dtype=float).reshape(2))


def pixels_to_normalized(uv, focal_length: float, principal_point,
                         distortion, *, tolerance: float = 1e-10
                         ) -> np.ndarray:
    """The undistorted normalized coordinates (N, 2) of measured pixels
    (``tolerance``: of :func:`undistort`, in normalized units)."""
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    xy_d = (uv - np.asarray(principal_point, dtype=float).reshape(2)) \
        / focal_length
    return undistort(xy_d, distortion, tolerance=tolerance)


def pixels_to_pinhole(uv, focal_length: float, principal_point,
                      distortion, *, tolerance: float = 1e-10
                      ) -> np.ndarray:
    """Measured pixels moved to where an ideal pinhole with the same α and
    principal point would see them (the lens removed)."""
    pp = np.asarray(principal_point, dtype=float).reshape(2)
    return focal_length * pixels_to_normalized(
        uv, focal_length, pp, distortion, tolerance=tolerance) + pp


def fold_radius(distortion) -> float:
    """The smallest undistorted normalized radius at which the radial map
    r ↦ r (1 + k1 r² + k2 r⁴ + k3 r⁶) stops increasing (its derivative
    1 + 3 k1 r² + 5 k2 r⁴ + 7 k3 r⁶ reaches zero), or inf when it never
    does. Beyond it two scene directions share one pixel: the polynomial
    no longer describes a lens there. Remembered per lens (a camera
    asks every frame)."""
    return _fold_radius(tuple(as_distortion(distortion).tolist()))


@functools.lru_cache(maxsize=64)
def _fold_radius(distortion: tuple) -> float:
    k1, k2, _, _, k3 = distortion
    coefficients = [7.0 * k3, 5.0 * k2, 3.0 * k1, 1.0]
    while coefficients and coefficients[0] == 0.0:
        coefficients.pop(0)
    if len(coefficients) <= 1:
        return math.inf
    roots = np.roots(coefficients)
    squares = [r.real for r in roots
               if abs(r.imag) <= 1e-12 * max(1.0, abs(r)) and r.real > 0.0]
    return math.sqrt(min(squares)) if squares else math.inf


def radial_distorted_radius(r: float, distortion) -> float:
    """r (1 + k1 r² + k2 r⁴ + k3 r⁶): where the lens puts radius r."""
    k1, k2, _, _, k3 = as_distortion(distortion)
    r2 = r * r
    return r * (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3)))


def image_corner_radius(width: int, height: int, focal_length: float,
                        principal_point) -> float:
    """The largest normalized (distorted) radius of the image's corner
    pixels about the principal point."""
    u0, v0 = (float(c) for c in principal_point)
    corners = np.array([[0.0, 0.0], [width - 1.0, 0.0], [0.0, height - 1.0],
                        [width - 1.0, height - 1.0]])
    return float(np.hypot(corners[:, 0] - u0, corners[:, 1] - v0).max()
                 / focal_length)


def folds_inside_image(width: int, height: int, focal_length: float,
                       principal_point, distortion) -> bool:
    """Whether the radial map folds back before it reaches the image's
    corners: some pixel of the image would then see two directions, a
    lens no camera has (the tangential terms, a few thousandths on real
    lenses, are left out of this test)."""
    r_fold = fold_radius(distortion)
    if math.isinf(r_fold):
        return False
    reach = radial_distorted_radius(r_fold, distortion)
    return not reach > image_corner_radius(width, height, focal_length,
                                           principal_point)


def distortion_canvas(width: int, height: int, focal_length: float,
                      principal_point, distortion, *, margin: int = 2):
    """The pinhole image that covers every pixel of the distorted image.

    Returns (canvas_width, canvas_height, (u0, v0) in the canvas): a
    pinhole render of that size and principal point, with the same α,
    holds the undistorted position of every pixel of the width × height
    distorted image (plus ``margin`` pixels for the interpolation)."""
    pp = np.asarray(principal_point, dtype=float).reshape(2)
    u = np.arange(width, dtype=float)
    v = np.arange(height, dtype=float)
    border = np.concatenate([
        np.stack([u, np.zeros_like(u)], 1),
        np.stack([u, np.full_like(u, height - 1.0)], 1),
        np.stack([np.zeros_like(v), v], 1),
        np.stack([np.full_like(v, width - 1.0), v], 1)])
    source = pixels_to_pinhole(border, focal_length, pp, distortion)
    if not np.isfinite(source).all():
        raise ValueError("the distortion cannot be inverted at the image "
                         "border (its radial map folds inside the image)")
    low = np.minimum(np.floor(source.min(axis=0)) - margin, 0.0)
    high = np.maximum(np.ceil(source.max(axis=0)) + margin,
                      [width - 1.0, height - 1.0])
    size = (high - low + 1.0).astype(int)
    return int(size[0]), int(size[1]), tuple(pp - low)


def distortion_maps(width: int, height: int, focal_length: float,
                    principal_point, distortion, canvas_principal_point, *,
                    scale: int = 1):
    """The ``cv2.remap`` maps that turn a pinhole render (focal length
    ``scale`` α, principal point ``canvas_principal_point`` in its own
    pixels) into the image of the lens, sampled ``scale`` times finer: for
    every pixel of the (scale · height, scale · width) fine image, centred
    at (u, v) = ((U + ½)/scale − ½, (V + ½)/scale − ½) of the width ×
    height distorted image, the canvas pixel that the lens shows there.
    Returns (map_x, map_y) float32 arrays of shape (scale · height,
    scale · width)."""
    pp = np.asarray(principal_point, dtype=float).reshape(2)
    u, v = np.meshgrid((np.arange(scale * width) + 0.5) / scale - 0.5,
                       (np.arange(scale * height) + 0.5) / scale - 0.5)
    uv = np.stack([u.ravel(), v.ravel()], axis=1)
    xy = pixels_to_normalized(uv, focal_length, pp, distortion)
    source = scale * focal_length * xy + np.asarray(
        canvas_principal_point, dtype=float).reshape(2)
    source = np.where(np.isfinite(source), source, -1.0)
    shape = (scale * height, scale * width)
    return (source[:, 0].reshape(shape).astype(np.float32),
            source[:, 1].reshape(shape).astype(np.float32))


def camera_pixel_error(uv, true_camera, estimated_camera) -> np.ndarray:
    """How far an estimated camera puts what the true one images: for each
    pixel ``uv`` (N, 2) of the true camera, the distance [px] from it to
    the pixel the estimated camera gives the same ray. Cameras are
    (α [px], (u0, v0) [px], distortion). It measures the intrinsics where
    they were used: coefficients that trade against each other (k1, k2
    and k3 over a small radius) can be off while their map is right."""
    focal, pp, distortion = true_camera
    xy = pixels_to_normalized(uv, focal, pp, distortion)
    focal_e, pp_e, distortion_e = estimated_camera
    seen = focal_e * distort(xy, distortion_e) \
        + np.asarray(pp_e, dtype=float).reshape(2)
    return np.linalg.norm(seen - np.asarray(uv, dtype=float).reshape(-1, 2),
                          axis=1)
