"""Uncalibrated perspective-n-point (docs/equations.md §1, Eqs. 1–4), with
an optional Gauss–Newton refinement and an in-loop focal-length filter
(beyond the paper).

Frames: T target (the 3-D points are given there), C camera optical frame.
"""

from dataclasses import dataclass

import math

import numpy as np

from uam_drake import linalg
from uam_drake.geometry import exp_so3
from uam_drake.vision.config import FocalFilterConfig

# Relative spread below which a point set counts as planar / collinear: the
# ratio of the smallest (middle) to the largest principal standard deviation.
_FLAT_TOLERANCE = 1e-6
MIN_POINTS = 6
# The six control-point pairs (j, k), j < k, of Eq. 4.
_PAIRS = np.array([(j, k) for j in range(4) for k in range(j + 1, 4)])
_PAIR_J, _PAIR_K = _PAIRS[:, 0].copy(), _PAIRS[:, 1].copy()


@dataclass(frozen=True)
class UpnpSolution:
    """The result of :func:`solve_upnp` (or :func:`refine_upnp`).

    Attributes:
        focal_length: α [px], Eq. 4.
        beta: β, the scale of the null vector (sign chosen so that z > 0).
        control_points_T: (4, 3) control points c^w_j in T [m].
        control_points_C: (4, 3) control points c_j in C [m], Eq. 3.
        points_C: (N, 3) target points in C [m].
        barycentric: (N, 4) coordinates a_ij, rows sum to 1.
        null_vector: (12,) unit right singular vector v of M for its
            smallest singular value (Eq. 3).
        singular_values: (12,) singular values of M, descending.
        reprojection_rms: RMS pixel residual of ``points_C`` projected with
            ``focal_length`` against the measured pixels.
        focal_variance: variance of α [px²] from the refinement's
            Gauss–Newton covariance (NaN for the raw linear solution; inf
            when the view does not measure α).
        refined: whether :func:`refine_upnp` produced it.
        focal_observable: false when the view does not measure α (a
            planar target seen face-on, :mod:`uam_drake.vision.planar_pose`):
            ``focal_length`` is then the α the pose was computed with.
        plane_tilt: for a planar target, the angle between its normal and
            the optical axis [rad] (0: face-on); NaN otherwise.
    """

    focal_length: float
    beta: float
    control_points_T: np.ndarray
    control_points_C: np.ndarray
    points_C: np.ndarray
    barycentric: np.ndarray
    null_vector: np.ndarray
    singular_values: np.ndarray
    reprojection_rms: float
    focal_variance: float = float("nan")
    refined: bool = False
    focal_observable: bool = True
    plane_tilt: float = float("nan")


@dataclass(frozen=True)
class UpnpTarget:
    """The target-only part of UPnP, computed once per point set: the points,
    their EPnP control points and barycentric coordinates
    (docs/equations.md §1.1).

    Build it with :func:`prepare_target`; pass it to :func:`solve_upnp` in
    place of ``p_T`` to skip that work in a loop. ``m_fixed`` and
    ``barycentric_rows`` are the pixel-independent parts of M (Eq. 2), from
    :func:`m_fixed_part`. ``planar``: the points are coplanar (a subset
    from :func:`subset_target` with ``planar=True``): UPnP cannot use
    them, the plane-based fit of :mod:`uam_drake.vision.planar_pose` can."""

    p_T: np.ndarray
    control_points_T: np.ndarray
    barycentric: np.ndarray
    pair_distances_squared: np.ndarray
    m_fixed: np.ndarray
    barycentric_rows: np.ndarray
    planar: bool = False


def prepare_target(p_T) -> UpnpTarget:
    """Validates the target points (N ≥ 6, finite, non-planar) and computes
    the control points and barycentric coordinates. Raises ValueError."""
    if isinstance(p_T, UpnpTarget):
        return p_T
    p_T = np.array(p_T, dtype=float)
    if p_T.ndim != 2 or p_T.shape[1] != 3:
        raise ValueError(f"p_T must have shape (N, 3); got {p_T.shape}")
    if p_T.shape[0] < MIN_POINTS:
        raise ValueError(
            f"too few points: uncalibrated PnP needs at least {MIN_POINTS} "
            f"non-coplanar points, got {p_T.shape[0]}")
    if not np.all(np.isfinite(p_T)):
        raise ValueError("p_T contains NaN or inf")
    c_T = control_points(p_T)
    a = barycentric_coordinates(p_T, c_T)
    d = np.sum((c_T[_PAIR_J] - c_T[_PAIR_K]) ** 2, axis=1)
    return _make_target(p_T, c_T, a, d)


def _make_target(p_T, c_T, a, d, planar=False) -> UpnpTarget:
    """The UpnpTarget of these arrays, with M's fixed parts, all
    read-only."""
    m_fixed, rows = m_fixed_part(a)
    for array in (p_T, c_T, a, d, m_fixed, rows):
        array.setflags(write=False)
    return UpnpTarget(p_T=p_T, control_points_T=c_T, barycentric=a,
                      pair_distances_squared=d, m_fixed=m_fixed,
                      barycentric_rows=rows, planar=planar)


def subset_target(target: UpnpTarget, mask, *, planar: bool = False
                  ) -> UpnpTarget:
    """The visible subset of a prepared target, keeping the full set's
    control points (so features stay continuous when points drop out).

    Raises ValueError if fewer than 6 points remain, they are collinear,
    or they are coplanar and ``planar`` is false; with ``planar`` a
    coplanar subset is returned marked ``planar`` (for the plane-based
    fit)."""
    mask = np.asarray(mask, dtype=bool).reshape(-1)
    if mask.size != target.p_T.shape[0]:
        raise ValueError(f"mismatched shapes: mask of {mask.size} for "
                         f"{target.p_T.shape[0]} target points")
    if mask.all():
        return target
    count = int(mask.sum())
    if count < MIN_POINTS:
        raise ValueError(
            f"too few points: uncalibrated PnP needs at least {MIN_POINTS} "
            f"non-coplanar points, got {count} visible")
    p_T = target.p_T[mask]
    shape = point_set_shape(p_T)
    if shape != "spatial" and not (planar and shape == "planar"):
        control_points(p_T)  # raises, saying which
    return _make_target(p_T, target.control_points_T,
                        target.barycentric[mask],
                        target.pair_distances_squared,
                        planar=shape == "planar")


def _validate(p_T, uv, principal_point):
    target = prepare_target(p_T)
    return (target,) + validate_pixels(target, uv, principal_point)


def validate_pixels(target: UpnpTarget, uv, principal_point):
    """(uv (N, 2), principal point (2,)) checked against the target's N
    points; raises ValueError naming what is wrong."""
    n = target.p_T.shape[0]
    uv = np.asarray(uv, dtype=float)
    pp = np.asarray(principal_point, dtype=float)
    if uv.ndim == 1 and uv.size == 2 * n:
        uv = uv.reshape(-1, 2)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValueError(f"uv must have shape (N, 2); got {uv.shape}")
    if uv.shape[0] != n:
        raise ValueError(
            f"mismatched shapes: {n} target points but "
            f"{uv.shape[0]} pixel measurements")
    if pp.size != 2:
        raise ValueError(
            f"principal_point must have 2 entries; got shape {pp.shape}")
    if not math.isfinite(uv.sum()):
        raise ValueError("uv contains NaN or inf")
    if not math.isfinite(pp.sum()):
        raise ValueError("principal_point contains NaN or inf")
    return uv, pp.reshape(2)


def principal_axes(p_T: np.ndarray):
    """(centroid (3,), axes (3, 3) with the principal directions as
    columns, largest spread first, spread (3,) their standard deviations
    [m])."""
    centroid = p_T.mean(axis=0)
    centered = p_T - centroid
    eigenvalues, eigenvectors = np.linalg.eigh(centered.T @ centered)
    spread = np.sqrt(np.maximum(eigenvalues[::-1], 0.0) / p_T.shape[0])
    return centroid, eigenvectors[:, ::-1], spread


def point_set_shape(p_T: np.ndarray) -> str:
    """"coincident", "collinear", "planar" or "spatial": the shape of a
    point set by the ratios of its principal spreads (the test of
    :func:`control_points`)."""
    spread = principal_axes(p_T)[2]
    if spread[0] <= 0.0:
        return "coincident"
    if spread[1] <= _FLAT_TOLERANCE * spread[0]:
        return "collinear"
    if spread[2] <= _FLAT_TOLERANCE * spread[0]:
        return "planar"
    return "spatial"


def control_points(p_T: np.ndarray) -> np.ndarray:
    """EPnP control points: the centroid plus the principal axes scaled by
    their standard deviations (docs/equations.md §1.1). Raises ValueError
    for planar or collinear sets."""
    centroid, eigenvectors, spread = principal_axes(p_T)
    if spread[0] <= 0.0:
        raise ValueError("degenerate points: all target points coincide")
    if spread[1] <= _FLAT_TOLERANCE * spread[0]:
        raise ValueError("collinear points: the target points lie on a line;"
                         " uncalibrated PnP needs a non-planar set")
    if spread[2] <= _FLAT_TOLERANCE * spread[0]:
        raise ValueError("planar points: the target points are coplanar;"
                         " uncalibrated PnP needs a non-planar set")
    c_T = np.empty((4, 3))
    c_T[0] = centroid
    c_T[1:] = centroid + (eigenvectors * spread).T
    return c_T


def spans_space(p_T: np.ndarray, visible: np.ndarray) -> bool:
    """Whether the visible points of ``p_T`` (N, 3) are enough for the
    uncalibrated PnP: at least MIN_POINTS of them, neither coincident,
    collinear nor coplanar (the test of :func:`control_points`)."""
    return (np.count_nonzero(visible) >= MIN_POINTS
            and point_set_shape(p_T[visible]) == "spatial")


def supports_pose(p_T: np.ndarray, visible: np.ndarray) -> bool:
    """Whether the visible points of ``p_T`` (N, 3) are enough for the
    servo's estimator: at least MIN_POINTS of them, neither coincident
    nor collinear. Coplanar points count: one face of the rig still gives
    the pose, and α unless it is seen face-on
    (:mod:`uam_drake.vision.planar_pose`)."""
    return (np.count_nonzero(visible) >= MIN_POINTS
            and point_set_shape(p_T[visible]) in ("planar", "spatial"))


class UsableSubsets:
    """``usable(visible)``: :func:`supports_pose` of one fixed point set
    p_T, cached per visibility mask (a camera sees few distinct masks).
    The test is invariant under rigid motions, so p_T serves for the same
    points in any frame."""

    def __init__(self, p_T: np.ndarray):
        self._p_T = np.asarray(p_T, dtype=float)
        self._cache = {}

    def __call__(self, visible: np.ndarray) -> bool:
        key = np.asarray(visible, dtype=bool).tobytes()
        if key not in self._cache:
            self._cache[key] = supports_pose(
                self._p_T, np.frombuffer(key, dtype=bool))
        return self._cache[key]


def barycentric_coordinates(p_T: np.ndarray, c_T: np.ndarray) -> np.ndarray:
    """Solves [c1 c2 c3 c4; 1 1 1 1] a_i = [p_i; 1] for every point
    (docs/equations.md §1.1)."""
    C = np.vstack((c_T.T, np.ones((1, 4))))
    P = np.vstack((p_T.T, np.ones((1, p_T.shape[0]))))
    return np.linalg.solve(C, P).T


def m_fixed_part(barycentric: np.ndarray) -> tuple:
    """The pixel-independent parts of M (Eq. 2): M with its z columns zero
    (a_ij in the x_j columns of row 2i and the y_j columns of row 2i+1),
    and the (2N, 4) barycentric rows repeated per pixel coordinate (row 2i
    and 2i+1 are a_i), the factors of the z columns."""
    n = barycentric.shape[0]
    M = np.zeros((2 * n, 12))
    M[0::2, 0::3] = barycentric
    M[1::2, 1::3] = barycentric
    return M, np.repeat(barycentric, 2, axis=0)


def _fill_m(m_fixed: np.ndarray, barycentric_rows: np.ndarray,
            uv: np.ndarray, principal_point: np.ndarray) -> np.ndarray:
    """M of Eq. 2 from its fixed parts: the z_j/α column of row 2i is
    a_ij (u0 − u_i), of row 2i+1 a_ij (v0 − v_i)."""
    M = m_fixed.copy()
    M[:, 2::3] = barycentric_rows * (principal_point - uv).reshape(-1, 1)
    return M


def build_m(barycentric: np.ndarray, uv: np.ndarray,
            principal_point: np.ndarray) -> np.ndarray:
    """The 2N×12 matrix M of Eq. 2, unknowns [x_j, y_j, z_j/α] per control
    point j."""
    return _fill_m(*m_fixed_part(barycentric), uv, principal_point)


def _null_vector(M: np.ndarray):
    """The unit right singular vector of M for its smallest singular value,
    and the singular values (descending).

    Uses the eigenvectors of MᵀM (12×12, several times cheaper than an SVD
    of M at this size) when the two smallest eigenvalues are well separated
    relative to the largest, so its error (≈ ε λ_max / (λ_2 − λ_1)) stays
    below 1e-8, far under any pixel-noise effect; otherwise (near-degenerate
    sets, N = 6) falls back to the SVD of M."""
    eigenvalues, eigenvectors = linalg.eigh(M.T @ M)
    if eigenvalues[1] - eigenvalues[0] > 1e-8 * eigenvalues[-1]:
        return (eigenvectors[:, 0],
                np.sqrt(np.maximum(eigenvalues[::-1], 0.0)))
    _, singular_values, Vt = linalg.svd(M)
    return Vt[-1], singular_values


def solve_upnp(p_T, uv, principal_point) -> UpnpSolution:
    """Uncalibrated PnP, Eqs. 1–4: pose up to the control points and focal
    length from N ≥ 6 non-coplanar 2-D/3-D correspondences.

    Args:
        p_T: (N, 3) target points in T [m], or a :class:`UpnpTarget`.
        uv: (N, 2) (or (2N,)) measured pixels, same order.
        principal_point: (u0, v0) [px].
    Returns:
        UpnpSolution.
    Raises:
        ValueError: too few points, planar / collinear / coincident points,
            NaN or inf, mismatched shapes, an unobservable focal length (no
            depth relief in the estimate), or a solution that puts target
            points on or behind the camera plane. The message says which.
    """
    target, uv, pp = _validate(p_T, uv, principal_point)
    if target.planar:
        raise ValueError("planar points: the target points are coplanar; "
                         "uncalibrated PnP needs a non-planar set (fit a "
                         "plane with uam_drake.vision.planar_pose)")
    c_T, a = target.control_points_T, target.barycentric
    M = _fill_m(target.m_fixed, target.barycentric_rows, uv, pp)
    v, singular_values = _null_vector(M)
    V = v.reshape(4, 3)  # row j: (v_xj, v_yj, v_zj)
    diff = V[_PAIR_J] - V[_PAIR_K]
    diff *= diff
    # Rows of L (Eq. 4): [(Δv_x)² + (Δv_y)², (Δv_z)²].
    l1 = diff[:, 0] + diff[:, 1]
    l2 = diff[:, 2]
    d = target.pair_distances_squared
    # Least squares L b = d through the 2×2 normal equations.
    s11, s12, s22 = l1 @ l1, l1 @ l2, l2 @ l2
    r1, r2 = l1 @ d, l2 @ d
    det = s11 * s22 - s12 * s12
    if not det > 1e-12 * (s11 * s22):
        raise ValueError(
            "focal length unobservable: the estimate has no depth relief "
            "(L in L b = d is rank deficient); the target is too far or "
            "too flat")
    b1 = (s22 * r1 - s12 * r2) / det
    b2 = (s11 * r2 - s12 * r1) / det
    if not (math.isfinite(b1) and math.isfinite(b2) and b1 != 0.0
            and b2 != 0.0):
        raise ValueError(
            "focal length unobservable: the estimate has no depth relief "
            f"(L b = d gave b = [{b1}, {b2}]); the target is too far or "
            "too flat")
    alpha = math.sqrt(abs(b2) / abs(b1))
    # Sign rule of docs/equations.md §1.4: points in front of the camera.
    depth_sum = float((a @ V[:, 2]).sum())
    if depth_sum == 0.0:
        raise ValueError("points behind the camera: the solution's depths "
                         "sum to zero")
    beta = math.copysign(math.sqrt(abs(b1)), depth_sum)
    c_C = V * np.array([beta, beta, alpha * beta])
    p_C = a @ c_C
    if not p_C[:, 2].min() > 0.0:
        raise ValueError(
            "points behind the camera: the UPnP solution places "
            f"{int(np.sum(~(p_C[:, 2] > 0.0)))} of {len(p_C)} target points "
            "on or behind the camera plane (inconsistent or very noisy "
            "correspondences)")
    if not (math.isfinite(alpha) and alpha > 0.0):
        raise ValueError(f"non-finite focal length estimate {alpha}")
    return UpnpSolution(
        focal_length=alpha, beta=beta, control_points_T=c_T,
        control_points_C=c_C, points_C=p_C, barycentric=a, null_vector=v,
        singular_values=singular_values,
        reprojection_rms=_reprojection_rms(p_C, alpha, pp, uv))


def _reprojection_rms(p_C, alpha, pp, uv) -> float:
    residual = alpha * p_C[:, :2] / p_C[:, 2:3] + pp - uv
    return math.sqrt(float(np.einsum("ij,ij->", residual, residual))
                     / len(residual))


def fit_rigid_transform(p_A: np.ndarray, p_B: np.ndarray):
    """Least-squares rotation and translation with p_B ≈ R p_A + t (Kabsch).

    Returns (R_BA (3, 3), p_BA (3,))."""
    mean_A = p_A.sum(axis=0) / len(p_A)  # p_A.mean(axis=0), faster
    mean_B = p_B.sum(axis=0) / len(p_B)
    H = (p_A - mean_A).T @ (p_B - mean_B)
    U, _, Vt = linalg.svd(H, full_matrices=True)
    sign = _sign_of_det3(Vt.T @ U.T)  # ±1: Vt.T @ U.T is orthogonal
    D = _REFLECT if sign < 0.0 else _KEEP if sign > 0.0 else np.diag(
        [1.0, 1.0, sign])
    R = Vt.T @ D @ U.T
    return R, mean_B - R @ mean_A


_KEEP = np.eye(3)
_REFLECT = np.diag([1.0, 1.0, -1.0])
_KEEP.setflags(write=False)
_REFLECT.setflags(write=False)


def _sign_of_det3(m: np.ndarray) -> float:
    """np.sign(det(m)) of a 3×3 matrix by cofactors (1, −1, 0 or NaN); for
    an orthogonal m (det ±1) the same as through np.linalg.det."""
    (a, b, c), (d, e, f), (g, h, i) = m.tolist()
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    return 1.0 if det > 0.0 else -1.0 if det < 0.0 else det


def refine_upnp(p_T, uv, principal_point, solution: UpnpSolution = None, *,
                iterations: int = 10, tolerance: float = 1e-7
                ) -> UpnpSolution:
    """Gauss–Newton refinement of (pose of T in C, α) on the reprojection
    error of all N points, started from the linear UPnP solution.

    The pose is initialized by fitting a rigid transform to the UPnP points in
    C. The returned solution carries the refined points and control points in
    C (a rigid image of the target), the refined α and its variance from the
    Gauss–Newton covariance σ² (JᵀJ)⁻¹, with σ² the residual variance.
    Iterates until the relative step is below ``tolerance`` or for
    ``iterations`` steps. Raises ValueError as :func:`solve_upnp`, and if the
    refinement leaves points behind the camera or does not give a finite α.
    """
    target, uv, pp = _validate(p_T, uv, principal_point)
    if solution is None:
        solution = solve_upnp(target, uv, pp)
    p_T = target.p_T
    R, t = fit_rigid_transform(p_T, solution.points_C)
    alpha = solution.focal_length
    n = p_T.shape[0]
    # Rows of J (2N × 7, columns δθ, δt, δα): u_i at 2i, v_i at 2i+1;
    # Jp[i, 0] and Jp[i, 1] are views of those two rows, written in place
    # (out=) to save temporaries. The entries that are always zero
    # (∂u/∂δt_y, ∂v/∂δt_x) are set once.
    J = np.zeros((2 * n, 7))
    Jp = J.reshape(n, 2, 7)
    normalized = Jp[:, :, 6]  # (x/z, y/z) = ∂(u, v)/∂δα
    depth_rows = Jp[:, :, 5]  # (∂u/∂z, ∂v/∂z) = ∂(u, v)/∂δt_z
    JtJ = np.eye(7)
    for _ in range(iterations):
        q = p_T @ R.T
        p_C = q + t
        if np.fmin.reduce(p_C[:, 2]) <= 0.0:  # any z <= 0 (NaN ignored)
            break
        inv_z = 1.0 / p_C[:, 2]
        np.multiply(p_C[:, :2], inv_z[:, None], out=normalized)
        residual = alpha * normalized
        residual += pp
        residual -= uv
        residual = residual.reshape(-1)
        # d(pixel)/d(p_C): u: (a/z, 0, −a x/z²), v: (0, a/z, −a y/z²).
        # p_C = Exp(δθ) R p_T + t + δt: ∂p_C/∂δθ = −[q]×, so the rotation
        # columns are q × (d pixel/d p_C), written out for the zero entries.
        a_z = np.multiply(alpha, inv_z, out=Jp[:, 0, 3])  # ∂u/∂δt_x
        Jp[:, 1, 4] = a_z  # ∂v/∂δt_y
        np.multiply(-a_z[:, None], normalized, out=depth_rows)
        qa = q * a_z[:, None]
        # q_xy_dz[i, a, b] = q_a ∂(u, v)_b/∂z of point i, a in (x, y).
        q_xy_dz = q[:, :2, None] * depth_rows[:, None, :]
        Jp[:, 0, 0] = q_xy_dz[:, 1, 0]
        np.subtract(qa[:, 2], q_xy_dz[:, 0, 0], out=Jp[:, 0, 1])
        np.negative(qa[:, 1], out=Jp[:, 0, 2])
        np.subtract(q_xy_dz[:, 1, 1], qa[:, 2], out=Jp[:, 1, 0])
        np.negative(q_xy_dz[:, 0, 1], out=Jp[:, 1, 1])
        Jp[:, 1, 2] = qa[:, 0]
        JtJ = J.T @ J
        # JᵀJ + 1e-12 diag(JᵀJ) + 1e-300 I, entry by entry.
        damped = JtJ + 0.0
        diagonal = JtJ.diagonal()
        damped.flat[::8] = diagonal + 1e-12 * diagonal + 1e-300
        step = -linalg.solve(damped, J.T @ residual)
        R = exp_so3(step[0:3]) @ R
        t = t + step[3:6]
        alpha = alpha + step[6]
        s = step.tolist()
        if (all(abs(x) <= tolerance for x in s[0:3])
                and np.abs(step[3:6]).max() <= tolerance * np.abs(t).max()
                and abs(s[6]) <= tolerance * abs(alpha)):
            break
    p_C = p_T @ R.T + t
    if not (math.isfinite(alpha) and alpha > 0.0
            and np.isfinite(p_C).all()):
        raise ValueError("refinement diverged: non-finite or non-positive "
                         f"focal length {alpha}")
    if np.fmin.reduce(p_C[:, 2]) <= 0.0:
        raise ValueError("points behind the camera after refinement")
    rms = _reprojection_rms(p_C, alpha, pp, uv)
    dof = max(2 * n - 7, 1)
    sigma2 = rms**2 * 2 * n / dof
    try:
        focal_variance = float(linalg.inv(JtJ)[6, 6] * sigma2)
    except np.linalg.LinAlgError:
        focal_variance = float("inf")
    c_C = solution.control_points_T @ R.T + t
    return UpnpSolution(
        focal_length=float(alpha), beta=solution.beta,
        control_points_T=solution.control_points_T, control_points_C=c_C,
        points_C=p_C, barycentric=solution.barycentric,
        null_vector=solution.null_vector,
        singular_values=solution.singular_values, reprojection_rms=rms,
        focal_variance=focal_variance, refined=True,
        plane_tilt=solution.plane_tilt)


@dataclass(frozen=True)
class FocalFilterState:
    """State of the focal-length filter: estimate α̂ [px], its variance
    [px²], the count of consecutive gated-out measurements, and the adapted
    process variance [px²/s] (0 until adapted)."""

    estimate: float
    variance: float
    rejections: int = 0
    process_variance: float = 0.0

    def to_vector(self) -> np.ndarray:
        return np.array([self.estimate, self.variance, self.rejections,
                         self.process_variance])

    @staticmethod
    def from_vector(x) -> "FocalFilterState":
        return FocalFilterState(float(x[0]), float(x[1]), int(round(x[2])),
                                float(x[3]))


def focal_filter_init(initial_focal_length: float,
                      config: FocalFilterConfig) -> FocalFilterState:
    """The filter's prior: α̂ = α0 with standard deviation
    ``config.initial_std_fraction``·α0."""
    if not (np.isfinite(initial_focal_length) and initial_focal_length > 0.0):
        raise ValueError(
            f"initial focal length must be positive; got {initial_focal_length}")
    return FocalFilterState(
        estimate=float(initial_focal_length),
        variance=float((config.initial_std_fraction
                        * initial_focal_length) ** 2))


def focal_filter_update(state: FocalFilterState, measurement: float,
                        measurement_variance: float = None, *, dt: float,
                        config: FocalFilterConfig) -> FocalFilterState:
    """One step of a scalar Kalman filter on α with adaptive process noise
    and innovation gating (beyond the paper).

    Model: α is a random walk. Its process variance per second is the larger
    of the floor (``process_std_fraction``·α̂)² and an adapted value matched
    to the innovations (covariance matching: an exponential average, rate
    ``adapt_rate``, of ν² − m (P + R), with ν clipped at the gate and m
    ``adapt_margin``, the power left to noise), so the filter
    smooths pixel noise when α is steady and passes α through when it truly
    varies frame to frame (optics vibration, zoom). Each frame measures α
    with variance ``measurement_variance`` (the refinement's covariance) or,
    when missing, (``measurement_std_fraction``·α_m)². An innovation beyond
    ``gate_sigma`` standard deviations is rejected; after ``reset_after``
    consecutive rejections the filter re-initializes on the newest
    measurement. A non-finite or non-positive measurement only predicts,
    and so does one of infinite variance (a view that does not measure α:
    a planar face seen face-on).
    """
    floor = (config.process_std_fraction * state.estimate) ** 2
    q = max(floor, state.process_variance)
    prior = state.variance
    variance = prior + q * dt
    if not (np.isfinite(measurement) and measurement > 0.0) or (
            measurement_variance == math.inf):
        return FocalFilterState(state.estimate, variance, state.rejections,
                                state.process_variance)
    if measurement_variance is None or not (
            np.isfinite(measurement_variance) and measurement_variance > 0.0):
        measurement_variance = (config.measurement_std_fraction
                                * measurement) ** 2
    innovation = measurement - state.estimate
    s = variance + measurement_variance
    gate = config.gate_sigma**2 * s
    clipped = min(innovation**2, gate)
    rho = config.adapt_rate
    # The signed excess is averaged (clipping each sample at 0 would bias
    # the estimate upward by about half the innovation variance); only the
    # average is kept non-negative.
    adapted = max((1.0 - rho) * state.process_variance + rho * (
        clipped - config.adapt_margin * (prior + measurement_variance))
        / dt, 0.0)
    if innovation**2 > gate:
        if state.rejections + 1 >= config.reset_after:
            return FocalFilterState(float(measurement),
                                    float(measurement_variance), 0, adapted)
        return FocalFilterState(state.estimate, variance,
                                state.rejections + 1, adapted)
    gain = variance / s
    return FocalFilterState(float(state.estimate + gain * innovation),
                            float((1.0 - gain) * variance), 0, adapted)
