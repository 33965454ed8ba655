"""The station contract: what the simulated station (``uam_drake.plant``)
and the hardware station (``uam_drake.hardware``) both expose to the
controller half, and when the controller half samples them (see
docs/design.md §2 and §4).

Ports (by name; both stations):

| port | dir | size | meaning |
|---|---|---|---|
| ``base_velocity_command`` | in | 4 | ν_x, ν_y, ν_z [m/s] in B, ω_z [rad/s] |
| ``arm_velocity_command`` | in | 6 | q̇_1…q̇_6 [rad/s] |
| ``camera.rgb_image`` | out | ImageRgba8U | the on-arm camera |
| ``base_attitude`` | out | 3 | roll, pitch, yaw [rad] of B in W |
| ``base_angular_velocity`` | out | 3 | gyro ω of B in B |
| ``base_position`` | out | 3 | odometry p_WB |
| ``arm_position`` | out | 6 | measured q_a |
| ``obstacle_vectors`` | out | 3k | B's origin to the k nearest obstacle points, in B (:func:`nearest_obstacle_vectors`) |

The simulated station adds ground truth under :data:`GROUND_TRUTH_PREFIX`,
the hardware station its status under :data:`HARDWARE_PREFIX`; neither
belongs to the contract.

Timing: the camera samples at t_k; the detector, the estimator, the
controller and the supervisor update at t_k + 1, 2, 3, 4 ms, so a frame's
command reaches the station within the same camera period (a pipelined
chain rather than four stacked zero-order holds).
"""

import numpy as np

CONTRACT_INPUTS = {"base_velocity_command": 4, "arm_velocity_command": 6}
CONTRACT_OUTPUTS = {"camera.rgb_image": None, "base_attitude": 3,
                    "base_angular_velocity": 3, "base_position": 3,
                    "arm_position": 6, "obstacle_vectors": None}
GROUND_TRUTH_PREFIX = "ground_truth."
# The hardware station's extra ports (``hardware.status``).
HARDWARE_PREFIX = "hardware."

# Update offsets within a camera period [s].
DETECTOR_OFFSET = 0.001
ESTIMATOR_OFFSET = 0.002
CONTROLLER_OFFSET = 0.003
SUPERVISOR_OFFSET = 0.004


def ContractPorts(system) -> dict:
    """{name: size or None (abstract)} of ``system``'s contract ports: all
    its ports but the ``ground_truth.`` and ``hardware.`` ones."""
    ports = {}
    for i in range(system.num_input_ports()):
        port = system.get_input_port(i)
        ports[port.get_name()] = port.size()
    for i in range(system.num_output_ports()):
        port = system.get_output_port(i)
        if port.get_name().startswith((GROUND_TRUTH_PREFIX,
                                       HARDWARE_PREFIX)):
            continue
        ports[port.get_name()] = (
            port.size() if port.get_data_type().name == "kVectorValued"
            else None)
    return ports


def nearest_obstacle_vectors(p_WB, R_WB, nearest_points_W, k: int,
                             none_distance: float) -> np.ndarray:
    """The ``obstacle_vectors`` convention: the k vectors from B's origin
    to the nearest obstacle points, expressed in B, nearest first; missing
    ones are ``none_distance`` along x_B (an obstacle "out of range").
    Returns (3k,)."""
    vectors = [R_WB.T @ (p - p_WB) for p in nearest_points_W]
    vectors.sort(key=np.linalg.norm)
    out = np.tile([none_distance, 0.0, 0.0], (k, 1))
    for i, v in enumerate(vectors[:k]):
        if np.linalg.norm(v) < none_distance:
            out[i] = v
    return out.reshape(-1)
