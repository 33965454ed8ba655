"""Screening a fitted frame for false detections: the per-point
reprojection residuals of a fit and the points they condemn. A wrong
corner (a mis-fitted quad, a look-alike marker) cannot be explained by the
pose and intrinsics that explain the others, so it keeps a residual far
above theirs after the fit."""

import numpy as np

from uam_drake.vision import lens

# A point is an outlier only with a residual this many times the median.
MEDIAN_FACTOR = 5.0
# ... and at least this fraction of the largest: the worst group goes
# first, since an outlier drags the fit and inflates the others'.
WORST_FRACTION = 0.5
# Lowest bound a measured corner noise can set [px]: a detector's corners
# on a sharp marker wander by a few tenths of a pixel at grazing views.
OUTLIER_FLOOR = 1.5


def screening_threshold(threshold: float, pixel_std: float | None,
                        noise_factor: float) -> float:
    """The residual bound [px] of :func:`outlier_points`: ``threshold``,
    lowered to ``noise_factor`` times the measured corner noise
    ``pixel_std`` [px] (not below OUTLIER_FLOOR) when there is one. A
    fixed bound must allow for the worst noise a scenario may have; the
    measured one catches a quad off by pixels on a steady detector.
    0 for either switches that part off."""
    if threshold <= 0.0:
        return 0.0
    if pixel_std is None or noise_factor <= 0.0 or not np.isfinite(pixel_std):
        return float(threshold)
    return float(min(threshold, max(OUTLIER_FLOOR,
                                    noise_factor * float(pixel_std))))


def reprojection_residuals(points_C, uv, focal_length: float,
                           principal_point, distortion=None) -> np.ndarray:
    """(N,) pixel distance between the measured pixels ``uv`` (N, 2) and
    the fitted points ``points_C`` (N, 3, in C) projected through α, the
    principal point and the lens (none: a pinhole); inf for a point on or
    behind the camera plane."""
    points_C = np.asarray(points_C, dtype=float).reshape(-1, 3)
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    front = points_C[:, 2] > 0.0
    residuals = np.full(len(uv), np.inf)
    if front.any():
        d = lens.as_distortion(np.zeros(5) if distortion is None
                               else distortion)
        projected = lens.project(points_C[front], focal_length,
                                 principal_point, d)
        residuals[front] = np.linalg.norm(projected - uv[front], axis=1)
    return residuals


def outlier_points(residuals, threshold: float) -> np.ndarray:
    """(N,) bool: the points to leave out, those whose residual [px] is
    over ``threshold``, over MEDIAN_FACTOR times the median residual and at
    least WORST_FRACTION of the largest; none when ``threshold`` is 0."""
    r = np.asarray(residuals, dtype=float)
    if threshold <= 0.0 or r.size == 0:
        return np.zeros(r.shape, dtype=bool)
    finite = np.where(np.isfinite(r), r, np.finfo(float).max)
    worst = finite.max()
    bound = max(threshold, MEDIAN_FACTOR * float(np.median(finite)),
                WORST_FRACTION * worst)
    return finite > bound
