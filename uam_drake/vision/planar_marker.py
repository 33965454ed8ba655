"""The paper's own feature mode: one planar marker plus virtual 3-D
features placed off its plane, projected through the detected marker pose.

**What it needs, and what that costs.** A single planar marker gives only
coplanar points, which uncalibrated PnP cannot use
(docs/equations.md §1.1). The paper therefore estimates the marker's pose
— and that needs intrinsics — and projects virtual points above the marker
into the image. Here the pose comes from ``cv2.solvePnP`` (IPPE_SQUARE)
with an *intrinsic guess*
(focal α0 and the principal point). The virtual image is then the image of
a camera with focal α0 by construction, so UPnP on it returns α ≈ α0
whatever the true focal length: this mode cannot see a focal-length error.
The non-planar rig (``vision.feature_source: rendered``) needs no
intrinsics anywhere.
"""

import cv2
import numpy as np

from uam_drake.vision.marker_detector import (
    ImageFeatureSystem, make_detector, to_gray)
from uam_drake.vision.target import RigMarkers


def virtual_points_M(side: float) -> np.ndarray:
    """(8, 3) virtual features in the marker frame M: the four corners and
    a half-size square raised by side/2 out of the face (z_M)."""
    corners = 0.5 * side * np.array([[-1, 1, 0], [1, 1, 0], [1, -1, 0],
                                     [-1, -1, 0]], dtype=float)
    raised = 0.5 * corners
    raised[:, 2] = 0.5 * side
    return np.vstack((corners, raised))


def marker_by_id(marker_id: int):
    for marker in RigMarkers():
        if marker.id == marker_id:
            return marker
    raise ValueError(f"the rig has no marker {marker_id}")


def virtual_points_T(marker_id: int) -> np.ndarray:
    """(8, 3) the virtual features of ``marker_id`` in the rig frame T."""
    marker = marker_by_id(marker_id)
    return (marker.R_TM @ virtual_points_M(marker.side).T).T + marker.p_TM


def planar_marker_features(image, marker_id: int, focal_guess: float,
                           principal_point, *, detector=None):
    """Detects ``marker_id``, estimates its pose with the intrinsic guess
    and projects the virtual features. Returns (uv (8, 2), valid)."""
    marker = marker_by_id(marker_id)
    gray = to_gray(image)
    detector = detector or make_detector("subpix")
    corners, ids, _ = detector.detectMarkers(gray)
    uv = np.zeros((8, 2))
    if ids is None:
        return uv, False
    ids = ids.ravel()
    hits = np.flatnonzero(ids == marker_id)
    if len(hits) != 1:
        return uv, False
    quad = corners[hits[0]].reshape(4, 2).astype(np.float64)
    u0, v0 = principal_point
    K = np.array([[focal_guess, 0, u0], [0, focal_guess, v0], [0, 0, 1.0]])
    object_points = virtual_points_M(marker.side)[:4]
    ok, rvec, tvec = cv2.solvePnP(object_points, quad, K, None,
                                  flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not ok or not np.all(np.isfinite(tvec)):
        return uv, False
    R = cv2.Rodrigues(rvec)[0]
    p_C = virtual_points_M(marker.side) @ R.T + tvec.reshape(3)
    if np.any(p_C[:, 2] <= 1e-3):
        return uv, False
    uv = focal_guess * p_C[:, :2] / p_C[:, 2:3] + np.array([u0, v0])
    return uv, True


class PlanarMarkerFeatures(ImageFeatureSystem):
    """The paper's feature mode as a system (see the module docstring for
    what it needs).

    .. pydrake_system::

        name: PlanarMarkerFeatures
        input_ports:
        - rgb_image
        output_ports:
        - features
        - visibility
        - features_valid

    Same ports as MarkerDetector, for the 8 virtual features of
    :func:`virtual_points_T` (``p_T``)."""

    def __init__(self, *, marker_id: int, focal_guess: float,
                 principal_point, width: int, height: int, period: float,
                 offset: float = 0.0):
        super().__init__(8, width=width, height=height, period=period,
                         offset=offset)
        self.set_name("PlanarMarkerFeatures")
        self._marker_id = marker_id
        self._focal = float(focal_guess)
        self._pp = tuple(float(x) for x in principal_point)
        self._detector = make_detector("subpix")
        self.p_T = virtual_points_T(marker_id)

    def _detect(self, image):
        uv, valid = planar_marker_features(
            image, self._marker_id, self._focal, self._pp,
            detector=self._detector)
        return uv, np.full(8, float(valid)), valid
