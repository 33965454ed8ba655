"""Dryden turbulence, MIL-F-8785C low-altitude form, as plain numpy
functions: the intensities and scale lengths, the power spectral densities
and their shaping filters, discretized exactly (docs/equations.md
§10). The system that samples them is
:class:`uam_drake.plant.wind.DrydenWind`.

Axes: u along the mean wind (horizontal), v across it (horizontal), w
vertical. The turbulence is frozen and carried past the (nearly still)
vehicle by the mean wind, so the filters' speed V is the mean wind speed
(Taylor's hypothesis).
"""

from dataclasses import dataclass

import numpy as np

FEET = 0.3048


def dryden_parameters(altitude: float, w20: float):
    """(σ_u, σ_v, σ_w) [m/s] and (L_u, L_v, L_w) [m] at ``altitude`` [m]
    for the wind speed ``w20`` at 20 ft [m/s]: with h in feet,
    L_w = h, L_u = L_v = h / (0.177 + 0.000823 h)^1.2, σ_w = 0.1 W20,
    σ_u = σ_v = σ_w / (0.177 + 0.000823 h)^0.4."""
    h = altitude / FEET
    k = 0.177 + 0.000823 * h
    sigma_w = 0.1 * w20
    sigma_uv = sigma_w / k ** 0.4
    length_uv = h / k ** 1.2 * FEET
    return ((sigma_uv, sigma_uv, sigma_w),
            (length_uv, length_uv, altitude))


def dryden_psd(omega, sigma: float, length: float, speed: float,
               longitudinal: bool) -> np.ndarray:
    """The one-sided power spectral density Φ(ω) [(m/s)² s/rad] of one
    turbulence component at temporal frequencies ω [rad/s] (∫₀^∞ Φ dω =
    σ²): longitudinal Φ_u = σ² (2L/πV) / (1 + (Lω/V)²); lateral and
    vertical Φ = σ² (L/πV) (1 + 3(Lω/V)²) / (1 + (Lω/V)²)²."""
    x = length * np.asarray(omega, dtype=float) / speed
    if longitudinal:
        return sigma ** 2 * 2.0 * length / (np.pi * speed) / (1.0 + x * x)
    return (sigma ** 2 * length / (np.pi * speed) * (1.0 + 3.0 * x * x)
            / (1.0 + x * x) ** 2)


def shaping_filter(sigma: float, length: float, speed: float,
                   longitudinal: bool):
    """(A, B, C) of the filter whose output, driven by unit-intensity white
    noise, has :func:`dryden_psd`: with T = L/V, σ √(2T) / (1 + Ts)
    (longitudinal) or σ √T (1 + √3 T s) / (1 + Ts)²."""
    T = length / speed
    if longitudinal:
        return (np.array([[-1.0 / T]]), np.array([[1.0]]),
                np.array([[sigma * np.sqrt(2.0 * T)]]) / T)
    A = np.array([[0.0, 1.0], [-1.0 / T ** 2, -2.0 / T]])
    B = np.array([[0.0], [1.0]])
    C = sigma * np.sqrt(T) / T ** 2 * np.array([[1.0, np.sqrt(3.0) * T]])
    return A, B, C


def expm(M) -> np.ndarray:
    """Matrix exponential by scaling and squaring of the Taylor series
    (for the filters' small matrices)."""
    M = np.asarray(M, dtype=float)
    norm = np.abs(M).sum(axis=1).max()
    s = max(0, int(np.ceil(np.log2(norm / 0.25))) if norm > 0 else 0)
    X = M / 2.0 ** s
    E, term = np.eye(len(M)), np.eye(len(M))
    for k in range(1, 20):
        term = term @ X / k
        E = E + term
    for _ in range(s):
        E = E @ E
    return E


def discretize(A, B, dt: float):
    """(A_d, Q_d): the exact discrete transition and process-noise
    covariance over ``dt`` of ẋ = A x + B n, n unit-intensity white noise
    (Van Loan's block exponential)."""
    n = len(A)
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = B @ B.T
    M[n:, n:] = A.T
    G = expm(M * dt)
    A_d = G[n:, n:].T
    Q_d = A_d @ G[:n, n:]
    return A_d, 0.5 * (Q_d + Q_d.T)


def stationary_covariance(A_d, Q_d, iterations: int = 200) -> np.ndarray:
    """P = A_d P A_dᵀ + Q_d (the discrete Lyapunov equation, by doubling)."""
    P, A = Q_d.copy(), A_d.copy()
    for _ in range(iterations):
        P = P + A @ P @ A.T
        A = A @ A
        if np.abs(A).max() < 1e-18:
            break
    return P


@dataclass
class DrydenFilters:
    """The three components' discrete filters over one period: block
    diagonal ``A_d`` (5×5: u 1, v 2, w 2), the noise factor ``L`` (Q_d =
    L Lᵀ), the output map ``C`` (3×5) and the stationary covariance
    ``P``."""

    A_d: np.ndarray
    L: np.ndarray
    C: np.ndarray
    P: np.ndarray

    def initial_state(self, rng) -> np.ndarray:
        """A draw from the stationary distribution."""
        return np.linalg.cholesky(self.P) @ rng.standard_normal(5)

    def step(self, x, rng) -> np.ndarray:
        return self.A_d @ x + self.L @ rng.standard_normal(5)

    def sample(self, n: int, rng) -> np.ndarray:
        """(n, 3) turbulence [u, v, w] at n successive periods."""
        x = self.initial_state(rng)
        out = np.empty((n, 3))
        for k in range(n):
            out[k] = self.C @ x
            x = self.step(x, rng)
        return out


def dryden_filters(altitude: float, w20: float, speed: float,
                   dt: float) -> DrydenFilters:
    """The discrete Dryden filters for :func:`dryden_parameters` at
    ``altitude`` and ``w20``, carried at ``speed`` [m/s], period ``dt``."""
    sigmas, lengths = dryden_parameters(altitude, w20)
    A_d = np.zeros((5, 5))
    Q_d = np.zeros((5, 5))
    C = np.zeros((3, 5))
    start = 0
    for axis, (sigma, length) in enumerate(zip(sigmas, lengths)):
        A, B, Cc = shaping_filter(sigma, length, speed, axis == 0)
        n = len(A)
        block = slice(start, start + n)
        A_d[block, block], Q_d[block, block] = discretize(A, B, dt)
        C[axis, block] = Cc[0]
        start += n
    P = stationary_covariance(A_d, Q_d)
    return DrydenFilters(A_d=A_d, L=np.linalg.cholesky(Q_d), C=C, P=P)
