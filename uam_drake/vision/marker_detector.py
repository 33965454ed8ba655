"""Marker detection on camera images: the rig's ArUco corners as image
features, in the fixed order of :func:`uam_drake.vision.target.RigPoints`
(by marker id, then corner TL, TR, BR, BL).

Frames: T target rig, C camera optical frame.
"""

import functools
from dataclasses import dataclass

import cv2
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.sensors import ImageRgba8U

from uam_drake.leaf_system import LeafSystem
from uam_drake.vision.lens import distort, pixels_to_pinhole
from uam_drake.vision.target import ArucoDictionary, RigMarkerIds, RigPoints
from uam_drake.vision.upnp import UsableSubsets, supports_pose

# Markers with a corner closer than this to the image border are dropped [px].
BORDER_MARGIN = 2.0


@dataclass(frozen=True)
class FeatureDetection:
    """The result of :func:`detect_features`.

    Attributes:
        uv: (N, 2) pixel coordinates of every rig corner (0 where unseen).
        visible: (N,) bool, the corner was detected.
        valid: at least 6 visible corners, not collinear.
        ids: the rig marker ids detected, ascending.
    """

    uv: np.ndarray
    visible: np.ndarray
    valid: bool
    ids: tuple


CORNER_REFINEMENTS = ("edges", "subpix", "contour", "apriltag", "none")


def make_detector(corner_refinement: str = "edges"):
    """An ``ArucoDetector`` for the rig's dictionary. ``corner_refinement``:
    "edges" (OpenCV's cornerSubPix, then :func:`refine_corners` in
    :func:`detect_features`), or one of OpenCV's own: "subpix", "contour",
    "apriltag", "none"."""
    if corner_refinement not in CORNER_REFINEMENTS:
        raise ValueError(f"corner_refinement must be one of "
                         f"{CORNER_REFINEMENTS}, got '{corner_refinement}'")
    parameters = cv2.aruco.DetectorParameters()
    parameters.cornerRefinementMethod = {
        "edges": cv2.aruco.CORNER_REFINE_SUBPIX,
        "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
        "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
        "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
        "none": cv2.aruco.CORNER_REFINE_NONE}[corner_refinement]
    parameters.cornerRefinementWinSize = 3
    parameters.cornerRefinementMaxIterations = 10
    parameters.cornerRefinementMinAccuracy = 0.1
    # Two adaptive-threshold window sizes (3 and 23 px) instead of three:
    # 20 % faster, the same markers found on the rig renderings.
    parameters.adaptiveThreshWinSizeStep = 20
    return cv2.aruco.ArucoDetector(ArucoDictionary(), parameters)


# Corner k's sides: side k runs corner k → k+1, side k−1 ends at corner k.
_NEXT = np.array([1, 2, 3, 0])
_PREV = np.array([3, 0, 1, 2])
# (x, y) → (−y, x) is (x, y)[::-1] · _LEFT: the normal 90° to the left.
_LEFT = np.array([-1.0, 1.0])


@functools.lru_cache(maxsize=16)
def _profile_pattern(half_width: float, step: float, samples: int):
    """The constant sample pattern of :func:`refine_corners`: the fractions
    ``s`` (S,) of a side where the profiles cross it and the offsets
    ``t`` (P,) along each profile [px]. Read-only arrays."""
    s = np.linspace(0.15, 0.85, samples)
    t = np.arange(-half_width, half_width + 1e-9, step)
    for array in (s, t):
        array.flags.writeable = False
    return s, t


def refine_corners(gray: np.ndarray, quads: np.ndarray, *,
                   half_width: float = 2.5, step: float = 0.5,
                   samples: int = 12, max_shift: float = 5.0,
                   lens=None) -> np.ndarray:
    """Sub-pixel corners from the marker edges (beyond OpenCV's refiners).

    ``cornerSubPix`` and the contour refiner leave ArUco corners 0.3–0.5 px
    inside the true ones (an L-corner is not the saddle they model), and
    for small markers ArUco's quad is now and then 2–4 px off. Here
    each side of each quad is re-located from ``samples`` intensity
    profiles across it (±``half_width`` px, bilinear, every ``step`` px):
    the
    white→black edge is the strongest falling step along the inward normal,
    refined by a parabola through the gradient peak; a line is fitted to
    the edge points by total least squares with two rounds of MAD outlier
    rejection, and each corner is the intersection of its two sides. A
    corner whose refinement is ill-conditioned or moves it more than
    ``max_shift`` px keeps its input value.

    A lens bends the sides: with ``lens`` = (α, (u0, v0), distortion) (the
    estimator's current estimate; docs/lens.md §2) the edge points are
    moved to the pinhole image, where the sides are straight, before the
    lines are fitted, and the corners moved back through the lens. Without
    it a line fitted to a curved side puts the corner off by up to a
    pixel near the image's edge on a strong lens, the same way every
    frame.

    All markers and sides are processed at once (arrays over marker, side,
    sample[, offset]): a fixed number of array operations per image.

    Args:
        gray: (H, W) uint8 image.
        quads: (M, 4, 2) corners in OpenCV's order (clockwise in the image).
    Returns:
        (M, 4, 2) refined corners.
    """
    quads = np.asarray(quads, dtype=float).reshape(-1, 4, 2)
    m = len(quads)
    if m == 0:
        return quads
    s, t = _profile_pattern(half_width, step, samples)
    d = quads[:, _NEXT] - quads                  # side k: corner k → k+1
    length = np.sqrt((d * d).sum(axis=2, keepdims=True))
    d = d / np.maximum(length, 1e-9)
    inward = d[..., ::-1] * _LEFT
    base = quads[:, :, None, :] + s[:, None] * (length * d)[:, :, None, :]
    # Profile samples, coordinate first: (2, M, 4, S, P).
    points = (base.transpose(3, 0, 1, 2)[..., None]
              + t * inward.transpose(2, 0, 1)[..., None, None])
    # Sample a float copy of just the region the profiles cover.
    h, w = gray.shape
    flat = points.reshape(2, -1)
    lo = np.floor(flat.min(axis=1)).astype(int) - 1
    hi = np.ceil(flat.max(axis=1)).astype(int) + 2
    x0, y0 = max(lo[0], 0), max(lo[1], 0)
    x1, y1 = min(max(hi[0], x0 + 1), w), min(max(hi[1], y0 + 1), h)
    region = gray[y0:y1, x0:x1].astype(np.float32)
    maps = (points - np.array((x0, y0)).reshape(2, 1, 1, 1, 1)).astype(
        np.float32)
    map_x, map_y = maps[0].reshape(-1, len(t)), maps[1].reshape(-1, len(t))
    profile = cv2.remap(region, map_x, map_y, cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REPLICATE)
    falling = profile[:, :-1] - profile[:, 1:]   # white outside → black
    n = falling.shape[1]
    i = np.minimum(np.maximum(falling.argmax(axis=1), 1), n - 2)
    k = np.arange(0, falling.size, n) + i        # flat index of the peak
    flat = falling.ravel()
    a, b, c = flat[k - 1], flat[k], flat[k + 1]
    den = a - 2.0 * b + c
    safe = np.abs(den) > 1e-9
    offset = np.minimum(np.maximum(
        np.where(safe, 0.5 * (a - c) / np.where(safe, den, 1.0), 0.0),
        -0.5), 0.5)
    depth = t[0] + (i + 0.5 + offset) * step
    edge = base + depth.reshape(m, 4, samples, 1) * inward[:, :, None, :]
    strength = b.reshape(m, 4, samples)
    good = strength > np.maximum(0.3 * strength.max(axis=2, keepdims=True),
                                 10.0)
    if lens is not None:
        focal, pp, distortion = lens
        edge = pixels_to_pinhole(edge.reshape(-1, 2), focal, pp, distortion,
                                 tolerance=1e-5).reshape(edge.shape)
        good &= np.isfinite(edge).all(axis=-1)
        edge = np.where(np.isfinite(edge), edge, 0.0)
    rows = np.arange(0, 4 * m * samples, samples).reshape(m, 4)
    u = np.empty((m, 4, 2))                      # side directions
    ux, uy = u[..., 0], u[..., 1]
    for _ in range(2):
        weight = good.astype(float)
        kept = weight.sum(-1)
        center = (weight[..., None] * edge).sum(2) / np.maximum(
            kept, 1.0)[..., None]
        D = edge - center[:, :, None, :]
        Dx, Dy = D[..., 0], D[..., 1]
        sxx = (weight * Dx ** 2).sum(-1)
        syy = (weight * Dy ** 2).sum(-1)
        sxy = (weight * Dx * Dy).sum(-1)
        theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
        np.cos(theta, out=ux)
        np.sin(theta, out=uy)
        residual = np.abs(Dy * ux[..., None] - Dx * uy[..., None])
        # Median of the kept residuals per side (lower median).
        ranked = np.sort(np.where(good, residual, np.inf), axis=-1)
        middle = np.maximum(kept.astype(int) - 1, 0) // 2
        mad = ranked.ravel()[rows + middle]
        mad = np.where(np.isfinite(mad), mad, 0.0)
        good &= residual < (3.0 * 1.4826 * mad + 0.05)[..., None]
    fitted = good.sum(-1) >= 4
    # Corner k = side k−1 ∩ side k: c1 + α u1 = c2 + β u2 (Cramer).
    c1, u1 = center[:, _PREV], u[:, _PREV]
    u1x, u1y = u1[..., 0], u1[..., 1]
    det = -u1x * uy + ux * u1y
    rhs = center - c1
    well = np.abs(det) > 1e-3
    alpha = ((-rhs[..., 0] * uy + ux * rhs[..., 1])
             / np.where(well, det, 1.0))
    corner = c1 + alpha[..., None] * u1
    if lens is not None:
        pp = np.asarray(pp, dtype=float).reshape(2)
        corner = (focal * distort((corner.reshape(-1, 2) - pp) / focal,
                                  distortion) + pp).reshape(corner.shape)
    shift = corner - quads
    use = (fitted & fitted[:, _PREV] & well
           & (np.sqrt((shift * shift).sum(-1)) <= max_shift))
    return np.where(use[..., None], corner, quads)


def to_gray(image) -> np.ndarray:
    """An 8-bit grey image from an ImageRgba8U or an (H, W[, 3|4]) uint8
    array (RGB or RGBA). Raises ValueError for other types or shapes."""
    if isinstance(image, ImageRgba8U):
        image = np.asarray(image.data)
    if not isinstance(image, np.ndarray):
        raise ValueError(f"image must be an ImageRgba8U or a numpy array, "
                         f"got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise ValueError(f"image must be uint8, got {image.dtype}")
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_RGBA2GRAY)
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    raise ValueError(f"image must be (H, W), (H, W, 3) or (H, W, 4); "
                     f"got shape {image.shape}")


@functools.cache
def _rig_defaults() -> tuple:
    """The rig's marker ids and points (RigMarkerIds, RigPoints), built
    once; the points are read-only."""
    p_T = RigPoints()
    p_T.flags.writeable = False
    return tuple(RigMarkerIds()), p_T


@functools.cache
def _rig_usable() -> UsableSubsets:
    """:class:`UsableSubsets` of the rig's points (detect_features' default
    target)."""
    return UsableSubsets(_rig_defaults()[1])


def detect_features(image, *, detector=None, marker_ids=None,
                    p_T=None, refine: bool = True,
                    lens=None) -> FeatureDetection:
    """Detects the rig's markers in ``image`` and returns every corner.

    Only ids of the rig count; an id seen twice in one image (a reflection,
    a second rig) is dropped as ambiguous, so a wrong id never reaches the
    estimator; a marker touching the image border is dropped (its corners
    there are the border's). ``valid`` needs ≥ 6 detected corners, not
    collinear in T (one face of the rig alone is enough: the estimator
    fits it as a plane). With ``refine``
    the corners go through :func:`refine_corners`. For the rig's own
    points the test is cached per visibility mask (:class:`UsableSubsets`).
    ``lens``: the lens the refinement straightens the sides through
    (:func:`refine_corners`).
    """
    gray = to_gray(image)
    detector = detector or make_detector()
    default_ids, default_p_T = _rig_defaults()
    marker_ids = default_ids if marker_ids is None else marker_ids
    p_T = default_p_T if p_T is None else p_T
    index = {marker_id: i for i, marker_id in enumerate(marker_ids)}
    n = 4 * len(marker_ids)
    uv = np.zeros((n, 2))
    visible = np.zeros(n, dtype=bool)
    corners, ids, _ = detector.detectMarkers(gray)
    found = []
    if ids is not None:
        quads = np.array(corners).reshape(-1, 4, 2)
        quads = (refine_corners(gray, quads, lens=lens) if refine
                 else quads.astype(float))
        ids = ids.ravel().tolist()
        # A marker cut by the image border has its border corners on the
        # image edge, not on the marker: drop it (and non-finite corners).
        h, w = gray.shape
        inside = (np.isfinite(quads).all(axis=(1, 2))
                  & (quads.min(axis=(1, 2)) >= BORDER_MARGIN)
                  & (quads[..., 0].max(axis=1) <= w - 1 - BORDER_MARGIN)
                  & (quads[..., 1].max(axis=1) <= h - 1 - BORDER_MARGIN))
        keep = [j for j, marker_id in enumerate(ids)
                if marker_id in index and ids.count(marker_id) == 1
                and inside[j]]
        if keep:
            found = [ids[j] for j in keep]
            slots = [index[marker_id] for marker_id in found]
            uv.reshape(-1, 4, 2)[slots] = quads[keep]
            visible.reshape(-1, 4)[slots] = True
    if p_T is default_p_T:
        valid = _rig_usable()(visible)
    else:
        valid = supports_pose(np.asarray(p_T, dtype=float), visible)
    return FeatureDetection(uv=uv, visible=visible, valid=valid,
                            ids=tuple(sorted(found)))


class ImageFeatureSystem(LeafSystem):
    """Base of the image feature sources: an ``rgb_image`` input and the
    ``features`` (2N), ``visibility`` (N), ``features_valid`` (1) outputs as
    discrete state, updated every ``period`` at ``offset``. Subclasses
    implement ``_detect(image) -> (uv (N, 2), visible (N,), valid)``. An
    image of the wrong type or size raises ValueError on the first frame.
    """

    def __init__(self, num_points: int, *, width: int, height: int,
                 period: float, offset: float):
        super().__init__()
        self._size = (int(width), int(height))
        self._image = self.DeclareAbstractInputPort(
            "rgb_image", AbstractValue.Make(ImageRgba8U(width, height)))
        self._index = {}
        for name, size in (("features", 2 * num_points),
                           ("visibility", num_points), ("features_valid", 1)):
            self._index[name] = self.DeclareDiscreteState(size)
            self.DeclareStateOutputPort(name, self._index[name])
        self.DeclarePeriodicDiscreteUpdateEvent(period, offset, self._update)
        self.DeclareForcedDiscreteUpdateEvent(self._update)

    def get_rgb_image_input_port(self):
        return self._image

    def _update(self, context, discrete_state):
        image = self._image.Eval(context)
        name = type(self).__name__
        if not isinstance(image, ImageRgba8U):
            raise ValueError(f"{name} needs an ImageRgba8U, got "
                             f"{type(image).__name__}")
        if (image.width(), image.height()) != self._size:
            raise ValueError(
                f"{name} configured for {self._size[0]}×{self._size[1]} "
                f"images, got {image.width()}×{image.height()}")
        uv, visible, valid = self._detect_frame(context, image)
        discrete_state.get_mutable_vector(self._index["features"]) \
            .SetFromVector(np.asarray(uv, dtype=float).reshape(-1))
        discrete_state.get_mutable_vector(self._index["visibility"]) \
            .SetFromVector(np.asarray(visible, dtype=float))
        discrete_state.get_mutable_vector(self._index["features_valid"]) \
            .SetFromVector([float(valid)])

    def _detect_frame(self, context, image):
        """The frame's detection; a subclass reading other inputs of
        ``context`` overrides this, one that needs only the image
        ``_detect``."""
        return self._detect(image)

    def _detect(self, image):
        raise NotImplementedError


class MarkerDetector(ImageFeatureSystem):
    """ArUco detection of the rig's corners, sampled at the camera rate.

    .. pydrake_system::

        name: MarkerDetector
        input_ports:
        - rgb_image
        - lens
        output_ports:
        - features
        - visibility
        - features_valid

    Input ``rgb_image`` (ImageRgba8U, ``width``×``height``); optional
    ``lens`` (8: α [px], u0, v0 [px], k1, k2, p1, p2, k3, the estimator's
    ``intrinsics``), through which the "edges" refinement straightens the
    markers' sides (unconnected, or no distortion: the pinhole). Outputs, the
    same as GroundTruthFeatures: ``features`` (2N) pixels of every rig
    corner in RigPoints order (0 for unseen ones), ``visibility`` (N),
    ``features_valid`` (1; at least 6 corners seen, not collinear). A zero-
    order hold of the discrete state, updated every ``period`` at
    ``offset`` [s] (just after the camera's tick). An image of the wrong
    size or type raises ValueError on the first frame.
    """

    def __init__(self, *, width: int, height: int, period: float,
                 corner_refinement: str = "edges", offset: float = 0.0):
        self._ids, self._p_T = _rig_defaults()
        super().__init__(len(self._p_T), width=width, height=height,
                         period=period, offset=offset)
        self.set_name("MarkerDetector")
        self._detector = make_detector(corner_refinement)
        self._refine = corner_refinement == "edges"
        self._lens = self.DeclareVectorInputPort("lens", 8)

    def get_lens_input_port(self):
        return self._lens

    def _lens_estimate(self, context):
        """(α, pp, distortion) from the ``lens`` input, or None when it is
        unconnected, not finite or without distortion."""
        if not self._refine or not self._lens.HasValue(context):
            return None
        value = self._lens.Eval(context)
        if not (np.isfinite(value).all() and value[0] > 0.0
                and np.any(value[3:] != 0.0)):
            return None
        return float(value[0]), value[1:3].copy(), value[3:].copy()

    def _detect_frame(self, context, image):
        detection = detect_features(image, detector=self._detector,
                                    marker_ids=self._ids, p_T=self._p_T,
                                    refine=self._refine,
                                    lens=self._lens_estimate(context))
        return detection.uv, detection.visible, detection.valid


def ConnectLensToDetector(builder, estimator, detector):
    """The detector straightens the markers' sides through the
    estimator's current lens (``MarkerDetector``'s ``lens`` input; the
    estimate of the frame before, a state, so no loop within a frame)."""
    if detector.HasInputPort("lens") and estimator.HasOutputPort(
            "intrinsics"):
        builder.Connect(estimator.GetOutputPort("intrinsics"),
                        detector.GetInputPort("lens"))
