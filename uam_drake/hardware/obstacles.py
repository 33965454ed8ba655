"""Obstacle vectors on hardware: there is no obstacle sensor, so the
scenario's static obstacles (``station.obstacles``, in W) are queried
against the odometry, with the simulated station's convention
(:func:`uam_drake.contract.nearest_obstacle_vectors`: nearest first,
missing ones ``obstacle_range`` along x_B).

The nearest point of a shape to a point is its surface point (as
SceneGraph's signed-distance query reports it, also from inside)."""

import numpy as np

from uam_drake.contract import nearest_obstacle_vectors


def _nearest_on_box(p, half):
    inside = np.all(np.abs(p) <= half)
    if not inside:
        return np.clip(p, -half, half)
    # Inside: the nearest face.
    gaps = half - np.abs(p)
    axis = int(np.argmin(gaps))
    q = p.copy()
    q[axis] = np.copysign(half[axis], p[axis] if p[axis] != 0 else 1.0)
    return q


def _nearest_on_sphere(p, radius):
    n = np.linalg.norm(p)
    direction = p / n if n > 1e-12 else np.array([1.0, 0.0, 0.0])
    return radius * direction


def _nearest_on_cylinder(p, radius, length):
    half = 0.5 * length
    r = np.hypot(p[0], p[1])
    radial = (p[:2] / r) if r > 1e-12 else np.array([1.0, 0.0])
    inside = r <= radius and abs(p[2]) <= half
    if not inside:
        rr = min(r, radius)
        return np.array([*(rr * radial), np.clip(p[2], -half, half)])
    if radius - r < half - abs(p[2]):
        return np.array([*(radius * radial), p[2]])
    return np.array([p[0], p[1], np.copysign(half, p[2] if p[2] != 0
                                             else 1.0)])


def nearest_obstacle_point(p_W, obstacle) -> np.ndarray:
    """The point of ``obstacle`` (an ObstacleConfig) nearest to ``p_W``,
    in W."""
    X_WG = obstacle.pose.ToRigidTransform()
    p_G = X_WG.inverse().multiply(np.asarray(p_W, float))
    size = np.asarray(obstacle.size, float)
    if obstacle.shape == "box":
        q_G = _nearest_on_box(p_G, 0.5 * size)
    elif obstacle.shape == "sphere":
        q_G = _nearest_on_sphere(p_G, size[0])
    else:
        q_G = _nearest_on_cylinder(p_G, size[0], size[1])
    return X_WG.multiply(q_G)


def obstacle_vectors(p_WB, R_WB, obstacles, k: int, none_distance: float
                     ) -> np.ndarray:
    """(3k,) vectors from B's origin to the k nearest obstacle points, in
    B. With no obstacles configured every vector is "none"; with obstacles
    but no odometry (non-finite ``p_WB`` or ``R_WB``) they are NaN (the
    controller then faults rather than fly blind)."""
    if not obstacles:
        return nearest_obstacle_vectors(np.zeros(3), np.eye(3), [], k,
                                        none_distance)
    p_WB = np.asarray(p_WB, float)
    R_WB = np.asarray(R_WB, float)
    if not (np.all(np.isfinite(p_WB)) and np.all(np.isfinite(R_WB))):
        return np.full(3 * k, np.nan)
    points = [nearest_obstacle_point(p_WB, o) for o in obstacles]
    return nearest_obstacle_vectors(p_WB, R_WB, points, k, none_distance)
