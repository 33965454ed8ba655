"""Stability of the task hierarchy (MATH.md §6, corrected Eq. 29), in plain
numpy: the closed-loop matrix of the stacked task errors, its eigenvalues,
and the independence and orthogonality conditions between levels.

With q̇ = Σ_k T_k Λ_k σ̃_k, σ̃_k = −σ_k and T_k = N_{0|…|k−1} J_k^# (the
level's term of Eq. 24), the errors obey σ̇_i = J_i q̇ + (ϖ terms), so

    σ̇ = A σ,   A_ik = −J_i T_k Λ_k,

which is block lower-triangular (J_i T_k = 0 for k > i). For two levels
this is the corrected Eq. 29: A = [[−Λ0, 0], [−J1 J0⁺ Λ0, −J1 N0 J1⁺ Λ1]].
The paper's printed (2,2) block −Λ1 assumes J1 N0 J1⁺ = I, which holds
only for orthogonal tasks (J0 J1ᵀ = 0).
"""

from dataclasses import dataclass

import numpy as np

from uam_drake.control.hierarchy import nullspace_projector, pinv, \
    weighted_pinv


@dataclass(frozen=True)
class HierarchyStability:
    """The closed-loop matrix of a stack and its verdicts.

    Attributes:
        A: (r, r) closed-loop matrix of the stacked errors, r = Σ r_i.
        eigenvalues: its eigenvalues.
        max_real_eigenvalue: the largest real part.
        hurwitz: every eigenvalue has a negative real part.
        nullities: dim N_{0|…|i} after each level.
        orthogonality: ‖J_i J_{0|…|i−1}⁺‖ for each level i ≥ 1 (0 for
            mutually orthogonal tasks).
        independence: ‖J_i J_{0|…|i−1}⁺ J̄_{0|…|i−1}‖ for each level i ≥ 1,
            the coupling of the uncontrolled ϖ (NaN where no J̄ is given).
    """

    A: np.ndarray
    eigenvalues: np.ndarray
    max_real_eigenvalue: float
    hurwitz: bool
    nullities: list
    orthogonality: list
    independence: list


def level_terms(jacobians, top_weight=None):
    """T_k = N_{0|…|k−1} J_k^# for each level (J_0^# weighted by
    ``top_weight``, the W of Eq. 18, when given) and the nullities."""
    n = jacobians[0].shape[1]
    N = np.eye(n)
    terms, nullities = [], []
    stacked = []
    for k, J in enumerate(jacobians):
        J = np.atleast_2d(J)
        inverse = (weighted_pinv(J, top_weight) if k == 0 and
                   top_weight is not None else pinv(J))
        terms.append(N @ inverse)
        stacked.append(J)
        N = nullspace_projector(np.vstack(stacked))
        nullities.append(int(round(np.trace(N))))
    return terms, nullities


def analyze_hierarchy(jacobians, gains, *, bar_jacobians=None,
                      top_weight=None) -> HierarchyStability:
    """The closed-loop matrix A of the stack (highest priority first) with
    the gains Λ_k (scalars or matrices), and the conditions of §6."""
    jacobians = [np.atleast_2d(np.asarray(J, dtype=float))
                 for J in jacobians]
    sizes = [J.shape[0] for J in jacobians]
    gains = [np.asarray(g, dtype=float) * np.eye(r) if np.ndim(g) == 0
             else np.asarray(g, dtype=float) for g, r in zip(gains, sizes)]
    terms, nullities = level_terms(jacobians, top_weight)
    offsets = np.concatenate(([0], np.cumsum(sizes)))
    A = np.zeros((offsets[-1], offsets[-1]))
    for i, J in enumerate(jacobians):
        for k, (T, L) in enumerate(zip(terms, gains)):
            A[offsets[i]:offsets[i + 1], offsets[k]:offsets[k + 1]] = \
                -J @ T @ L
    eigenvalues = np.linalg.eigvals(A)
    orthogonality, independence = [], []
    for i in range(1, len(jacobians)):
        above = np.vstack(jacobians[:i])
        coupling = jacobians[i] @ pinv(above)
        orthogonality.append(float(np.linalg.norm(coupling)))
        if bar_jacobians is not None:
            bar = np.vstack([np.atleast_2d(b) for b in bar_jacobians[:i]])
            independence.append(float(np.linalg.norm(coupling @ bar)))
        else:
            independence.append(float("nan"))
    max_real = float(np.max(eigenvalues.real))
    return HierarchyStability(
        A=A, eigenvalues=eigenvalues, max_real_eigenvalue=max_real,
        hurwitz=bool(max_real < 0.0), nullities=nullities,
        orthogonality=orthogonality, independence=independence)


def paper_eq29_matrix(J0, J1, gain0, gain1) -> np.ndarray:
    """The printed Eq. 29 (its (2,2) block −Λ1), for comparison."""
    J0, J1 = np.atleast_2d(J0), np.atleast_2d(J1)
    r0, r1 = J0.shape[0], J1.shape[0]
    L0 = gain0 * np.eye(r0) if np.ndim(gain0) == 0 else gain0
    L1 = gain1 * np.eye(r1) if np.ndim(gain1) == 0 else gain1
    return np.block([[-L0, np.zeros((r0, r1))],
                     [-J1 @ pinv(J0) @ L0, -L1]])
