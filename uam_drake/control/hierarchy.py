"""Task-priority mathematics (Sec. IV, Eqs. 17–18, 20–27, 30–31, 34), plain
numpy.

Pseudo-inverses:

- :func:`pinv`: the right Moore–Penrose inverse (any rank, SVD);
- :func:`right_pinv`: Jᵀ(JJᵀ)⁻¹ for a full-row-rank J (Eq. 16);
- :func:`weighted_pinv`: J^# = W^{-1/2}(J W^{-1/2})⁺ = W⁻¹Jᵀ(JW⁻¹Jᵀ)⁻¹
  (Eqs. 17–18);
- :func:`activated_pinv`: the safety task's J_I^# = (J_I H)⁺ (Eq. 34 as
  docs/equations.md §7.2 reads it: H is singular, so H⁻¹ does not exist);
- :func:`damped_pinv`: a singularity-robust inverse (beyond the paper).
  Singular values σ ≥ ε are inverted exactly; below ε each is inverted as
  σ/(σ² + λ(σ)²) with λ(σ)² = λ_max²(1 − (σ/ε)²)², a damping that rises
  smoothly (C¹) from 0 at σ = ε to λ_max at σ = 0. It changes nothing away
  from singularities; near one, the task is no longer met exactly along the
  weak singular directions (a tracking error there) but the velocity stays
  bounded, ‖J⁺‖ ≲ 1/ε, where the Moore–Penrose inverse grows as 1/σ.

Projectors and the hierarchy:

- :func:`nullspace_projector`: N = I − J⁺J of a (possibly augmented,
  :func:`augmented_jacobian`, Eq. 27) Jacobian (Eqs. 26, 31);
- :func:`solve_hierarchy`: the η-level law of Eq. 24,
  q̇ = Σ_i N_{0|…|i−1} J_i^# σ̃_i − J̄_{0|…|η} ϖ, with per-level inverses
  (weighted, activated, damped) and the compensation of the uncontrolled ϖ
  either additive (Eq. 23 form; the paper's reduced N_I J_S^# J̄_S) or
  recursive (Eq. 25). It also reports, per level, the singular values and
  rank of the projected Jacobian J_i N_{0|…|i−1} and the null-space
  dimension of N_{0|…|i};
- :func:`hierarchical_velocity`: Eq. 24 without the ϖ term (the caller folds
  −J̄ϖ into the rates, as Eq. 15 does);
- :func:`weighted_sum_velocity`: the baseline of the paper's ref. [28]: the
  subtasks summed into one secondary task σ_Σ = Σ w_k σ_k,
  J_Σ = Σ w_k J_k, solved in the null space of the primary ones.

The projectors are computed level by level as
N_{0|…|i} = N_{0|…|i−1} − V_r V_rᵀ, with V_r the right singular vectors of
the projected Jacobian J_i N_{0|…|i−1} for its nonzero singular values. For
orthogonal projectors this is exactly I − J⁺_{0|…|i} J_{0|…|i} of Eq. 26 (the
null space of the augmented Jacobian is the intersection of the null spaces),
and it yields the diagnostics at no extra cost; the tests check it against
Eq. 26 literally. The projectors stay exact (undamped): Eq. 24 never inverts
a projected Jacobian, so only the task inverses need damping.
"""

import math
from dataclasses import dataclass, field

import numpy as np

from uam_drake.linalg import eigh, svd


# Relative cut-off of the undamped pseudo-inverse (singular values below
# RCOND × σ_max are treated as zero).
RCOND = 1e-12


@dataclass(frozen=True)
class Damping:
    """Parameters of :func:`damped_pinv`: threshold ε and largest damping
    λ_max, in the units of the Jacobian's singular values."""

    threshold: float = 1e-3
    max_damping: float = 1e-3


# ----------------------------------------------------------------------------
# Pseudo-inverses.

def _as_matrix(J) -> np.ndarray:
    J = np.asarray(J, dtype=float)
    if J.ndim == 1:
        J = J.reshape(1, -1)
    if J.ndim != 2:
        raise ValueError(f"a Jacobian must be a matrix, got shape {J.shape}")
    return J


def damping_factors(singular_values, damping: Damping | None,
                    rcond: float = RCOND) -> np.ndarray:
    """The inverse factors f_i with J⁺ = V diag(f) Uᵀ: 1/σ_i (zero below
    rcond·σ_max) without damping; σ_i/(σ_i² + λ(σ_i)²) with the smooth
    damping profile of :func:`damped_pinv`."""
    s = np.asarray(singular_values, dtype=float)
    if s.size == 0:
        return np.zeros(0)
    if damping is None or damping.max_damping == 0.0:
        cut = rcond * max(float(s.max()), 0.0)
        return np.divide(1.0, s, out=np.zeros_like(s), where=s > cut)
    ratio = np.minimum(s * (1.0 / damping.threshold), 1.0)
    lam2 = damping.max_damping ** 2 * (1.0 - ratio * ratio) ** 2
    return s / (s * s + lam2)


def _scalar_factor(s: float, damping: Damping | None) -> float:
    """damping_factors for one singular value s ≥ 0, on floats (the
    hierarchy's hot path for scalar tasks)."""
    if damping is None or damping.max_damping == 0.0:
        return 1.0 / s if s > 0.0 else 0.0
    ratio = min(s / damping.threshold, 1.0)
    lam2 = damping.max_damping ** 2 * (1.0 - ratio * ratio) ** 2
    return s / (s * s + lam2)


def _inverse_from_svd(J, damping, rcond):
    U, s, Vt = svd(J)
    return (Vt.T * damping_factors(s, damping, rcond)) @ U.T


def pinv(J, rcond: float = RCOND) -> np.ndarray:
    """Right Moore–Penrose pseudo-inverse J⁺ (n × r) of J (r × n), any rank
    (singular values below rcond·σ_max are dropped)."""
    return _inverse_from_svd(_as_matrix(J), None, rcond)


def right_pinv(J) -> np.ndarray:
    """J⁺ = Jᵀ(JJᵀ)⁻¹ (Eq. 16). Raises ValueError if J has not full row
    rank (numerically)."""
    J = _as_matrix(J)
    s = np.linalg.svd(J, compute_uv=False)
    if s.size < J.shape[0] or not s[-1] > RCOND * s[0]:
        raise ValueError("right_pinv needs a full-row-rank Jacobian "
                         f"(singular values {s})")
    return J.T @ np.linalg.inv(J @ J.T)


def damped_pinv(J, damping: Damping | None = None) -> np.ndarray:
    """Singularity-robust inverse: V diag(σ_i/(σ_i² + λ_i²)) Uᵀ with
    λ_i² = λ_max²(1 − (σ_i/ε)²)² for σ_i < ε and 0 otherwise (see the
    module docstring). Equals :func:`pinv` when every σ_i ≥ ε."""
    return _inverse_from_svd(_as_matrix(J), damping or Damping(), RCOND)


def _weight_root_inverse(weight, n):
    """W^{-1/2} as a vector (diagonal W given as (n,)) or a matrix."""
    w = np.asarray(weight, dtype=float)
    if w.shape == (n,):
        if not np.all(w > 0):
            raise ValueError("the weight W must be positive definite "
                             f"(diagonal {w})")
        return 1.0 / np.sqrt(w)
    if w.shape == (n, n):
        eigenvalues, vectors = np.linalg.eigh(0.5 * (w + w.T))
        if not eigenvalues[0] > 0:
            raise ValueError("the weight W must be positive definite")
        return (vectors / np.sqrt(eigenvalues)) @ vectors.T
    raise ValueError(f"the weight must be ({n},) or ({n}, {n}), "
                     f"got {w.shape}")


def weighted_pinv(J, weight, damping: Damping | None = None,
                  rcond: float = RCOND) -> np.ndarray:
    """J^# = W^{-1/2}(J W^{-1/2})⁺ (Eq. 17), which equals
    W⁻¹Jᵀ(JW⁻¹Jᵀ)⁻¹ (Eq. 18) for a full-row-rank J and stays defined
    otherwise. ``weight`` is W, positive definite: (n,) for a diagonal or
    (n, n). Minimizes the weighted norm q̇ᵀWq̇ among the solutions of
    J q̇ = ξ. With ``damping`` the inner inverse is :func:`damped_pinv`."""
    J = _as_matrix(J)
    root = _weight_root_inverse(weight, J.shape[1])
    if root.ndim == 1:
        return root[:, None] * _inverse_from_svd(J * root, damping, rcond)
    return root @ _inverse_from_svd(J @ root, damping, rcond)


def activated_pinv(J, activation, damping: Damping | None = None
                   ) -> np.ndarray:
    """J^# = (J H)⁺ with H = diag(activation) (Eq. 34 per
    docs/equations.md §7.2). For a binary H this equals H Jᵀ(J H Jᵀ)⁺;
    all-zero H gives 0."""
    J = _as_matrix(J)
    h = np.asarray(activation, dtype=float)
    if h.shape != (J.shape[1],):
        raise ValueError(f"activation must have {J.shape[1]} entries")
    return _inverse_from_svd(J * h, damping, RCOND)


def augmented_jacobian(jacobians) -> np.ndarray:
    """J_{0|…|i} = [J_0; …; J_i] (Eq. 27)."""
    return np.vstack([_as_matrix(J) for J in jacobians])


def nullspace_projector(J, rcond: float = RCOND) -> np.ndarray:
    """N = I − J⁺J (Eqs. 26, 31), the orthogonal projector onto null(J).
    Pass :func:`augmented_jacobian` for N_{0|…|i}."""
    J = _as_matrix(J)
    return np.eye(J.shape[1]) - pinv(J, rcond) @ J


# ----------------------------------------------------------------------------
# The hierarchy.

@dataclass
class LevelReport:
    """Diagnostics of one level i of the hierarchy.

    Attributes:
        singular_values: (r_i,) singular values of the projected Jacobian
            J_i N_{0|…|i−1}, descending.
        rank: its numerical rank (above rank_tolerance × ‖J_i‖_F).
        nullity: dim N_{0|…|i} = n − rank(J_{0|…|i}).
        contribution: (n,) this level's term N_{0|…|i−1} J_i^# σ̃_i.
    """

    singular_values: np.ndarray
    rank: int
    nullity: int
    contribution: np.ndarray


@dataclass
class HierarchyResult:
    """Result of :func:`solve_hierarchy`.

    Attributes:
        velocity: (n,) q̇.
        levels: one LevelReport per level, highest priority first.
        compensation: (n, p) J̄_{0|…|η} (zeros when no ϖ was given).
        projector: (n, n) N_{0|…|η}, the projector after the last level.
    """

    velocity: np.ndarray
    levels: list = field(default_factory=list)
    compensation: np.ndarray = None
    projector: np.ndarray = None


def level_inverse(J, weight=None, damping: Damping | None = None):
    """J_i^# of one level of :func:`solve_hierarchy` (a (r, n) matrix J):
    weighted by W = ``weight`` (Eq. 18; (n,) diagonal or (n, n)) or plain,
    damped with ``damping`` or not; fast path for one row. Computed once,
    it can be passed to several hierarchies that share the level (its
    ``inverses`` argument)."""
    r, n = J.shape
    root = None
    if weight is not None and 1 < r < n and np.ndim(weight) == 1:
        # Diagonal W, wide J: J^# = W⁻¹Jᵀ(J W⁻¹ Jᵀ)⁻¹ (Eq. 18) from the Gram
        # matrix of J W^{-1/2} (same factors as Eq. 17, no square roots).
        w = np.asarray(weight, dtype=float)
        if w.shape != (n,) or not w.min() > 0.0:
            raise ValueError("the weight W must be positive definite "
                             f"(diagonal {w})")
        w_inv = 1.0 / w
        WJt = J.T * w_inv[:, None]
        return WJt @ _gram_inverse_factor(J @ WJt, damping)
    if weight is not None:
        root = _weight_root_inverse(weight, n)
        Jt = J * root if root.ndim == 1 else J @ root
    else:
        Jt = J
    if r == 1:
        row = Jt[0]
        s = math.sqrt(float(row @ row))
        f = _scalar_factor(s, damping)
        inverse = (row * (f / s if s > 0.0 else 0.0)).reshape(n, 1)
    elif r < n:
        inverse = _inverse_from_gram(Jt, damping)
    else:
        inverse = _inverse_from_svd(Jt, damping, RCOND)
    if root is None:
        return inverse
    return root[:, None] * inverse if root.ndim == 1 else root @ inverse


def _inverse_from_gram(J, damping):
    """J⁺ (damped or not) of a wide J (r < n) from the eigen-decomposition
    of the r × r Gram matrix J Jᵀ = U Σ² Uᵀ: J⁺ = Jᵀ U diag(f_i/σ_i) Uᵀ
    with f of :func:`damping_factors` (f_i/σ_i = 1/(σ_i² + λ_i²) when
    damped). Cheaper than the SVD of J, and as accurate for the task inverse
    (the projectors use the SVD)."""
    return J.T @ _gram_inverse_factor(J @ J.T, damping)


def _gram_inverse_factor(G, damping):
    """U diag(f_i/σ_i) Uᵀ for the Gram matrix G = U diag(σ²) Uᵀ, i.e.
    (G)⁻¹ (pseudo-inverse), or the damped (G + U Λ² Uᵀ)⁻¹."""
    s2, U = eigh(G)
    s2 = np.maximum(s2, 0.0)
    if damping is None or damping.max_damping == 0.0:
        cut = (RCOND * math.sqrt(float(s2[-1]))) ** 2
        g = np.divide(1.0, s2, out=np.zeros_like(s2), where=s2 > cut)
    else:
        ratio2 = np.minimum(s2 * (1.0 / damping.threshold ** 2), 1.0)
        g = 1.0 / (s2 + damping.max_damping ** 2 * (1.0 - ratio2) ** 2)
    return (U * g) @ U.T


def _project(J, N, tolerance):
    """Singular values, rank and the rank-r right singular basis of J N
    (N None = identity)."""
    JN = J if N is None else J @ N
    if J.shape[0] == 1:
        scale = math.sqrt(float(J[0] @ J[0]))
        v = JN[0]
        s = math.sqrt(float(v @ v))
        rank = int(s > tolerance * scale and s > 0.0)
        basis = (v * (1.0 / s)).reshape(1, -1) if rank else None
        return np.array([s]), rank, basis
    scale = math.sqrt(float(np.vdot(J, J)))
    _, s, Vt = svd(JN)
    rank = int(np.count_nonzero(s > tolerance * scale)) if scale > 0 else 0
    return s, rank, Vt[:rank]


def solve_hierarchy(jacobians, rates, weights=None, *,
                    bar_jacobians=None, varpi=None,
                    compensation: str = "additive",
                    damping: Damping | None = None,
                    rank_tolerance: float = 1e-6,
                    check: bool = True,
                    inverses=None) -> HierarchyResult:
    """The η-level task-priority law of Eq. 24 with the ϖ compensation.

    q̇ = Σ_i N_{0|…|i−1} J_i^# σ̃_i − J̄_{0|…|η} ϖ, N_{0|…|−1} = I, with
    N_{0|…|i} the projector onto the null space of the augmented Jacobian
    (Eqs. 26–27) and J_i^# the plain (or ``weights[i]``-weighted, Eq. 18;
    damped with ``damping``) pseudo-inverse. For the safety task pass the
    activated row J_I H (docs/equations.md §7.1: then J_I^# = (J_I H)⁺ and
    every projector uses J_I H).

    Args:
        jacobians: list of (r_i, n) task Jacobians on the controlled DoF,
            highest priority first.
        rates: list of (r_i,) desired task rates σ̃_i (gains included).
        weights: None or a list (None or W_i: (n,) diagonal or (n, n)) of
            the weight matrix of each level's inverse.
        bar_jacobians: None or a list of (r_i, p) Jacobians J̄_i on the
            uncontrolled variables (None entries mean zero).
        varpi: (p,) the uncontrolled velocities ϖ (needs bar_jacobians).
        compensation: "additive": J̄ = Σ_i N_{0|…|i−1} J_i^# J̄_i (Eq. 23
            generalized; the same as folding −J̄_iϖ into σ̃_i) or
            "recursive": Eq. 25, J̄_{0|…|i} = N_{0|…|i−1} J_i^# J̄_i
            + (I − N_{0|…|i−1} J_i^# J_i) J̄_{0|…|i−1}.
        damping: None (Moore–Penrose) or the damped-inverse parameters.
        rank_tolerance: relative rank threshold of the projected Jacobians.
        check: verify that every value is finite (callers that already
            checked their inputs may skip it).
        inverses: None or a list with, per level, None or that level's
            J_i^# from :func:`level_inverse` (same J_i, weight and damping;
            used for the levels that are not an unweighted single row),
            so hierarchies sharing a task invert it once.

    Raises:
        ValueError: mismatched sizes, non-finite values or an unknown
            compensation.
    """
    if len(jacobians) != len(rates):
        raise ValueError(f"{len(jacobians)} Jacobians but {len(rates)} rates")
    if len(jacobians) == 0:
        raise ValueError("the hierarchy needs at least one task")
    if compensation not in ("additive", "recursive"):
        raise ValueError(f"unknown compensation '{compensation}'")
    Js = [_as_matrix(J) for J in jacobians]
    n = Js[0].shape[1]
    sigmas = []
    for i, (J, rate) in enumerate(zip(Js, rates)):
        rate = np.asarray(rate, dtype=float).reshape(-1)
        if J.shape[1] != n or rate.shape != (J.shape[0],):
            raise ValueError(f"level {i}: Jacobian {J.shape} and rate "
                             f"{rate.shape} do not match {n} DoF")
        if check and not math.isfinite(float(J.sum()) + float(rate.sum())):
            raise ValueError(f"level {i}: non-finite Jacobian or rate")
        sigmas.append(rate)
    if weights is None:
        weights = [None] * len(Js)
    if len(weights) != len(Js):
        raise ValueError("weights needs one entry per level")
    if inverses is not None and len(inverses) != len(Js):
        raise ValueError("inverses needs one entry per level")
    use_varpi = varpi is not None and bar_jacobians is not None
    if use_varpi:
        varpi = np.asarray(varpi, dtype=float).reshape(-1)
        p = varpi.size
        bars = []
        for i, (J, Jbar) in enumerate(zip(Js, bar_jacobians)):
            Jbar = (np.zeros((J.shape[0], p)) if Jbar is None
                    else _as_matrix(Jbar))
            if Jbar.shape != (J.shape[0], p):
                raise ValueError(f"level {i}: J̄ must be ({J.shape[0]}, {p})")
            bars.append(Jbar)
        if check and not np.isfinite(varpi).all():
            raise ValueError("non-finite ϖ")
        Jbar_acc = np.zeros((n, p))
    N = None                      # identity until a level has rank > 0
    q = np.zeros(n)
    total_rank = 0
    levels = []
    for i, (J, rate, weight) in enumerate(zip(Js, sigmas, weights)):
        if J.shape[0] == 1 and not np.count_nonzero(J):
            # A zero row (e.g. an inactive safety task, J_I H = 0):
            # J⁺ = 0, no contribution, N unchanged.
            levels.append(LevelReport(singular_values=np.zeros(1), rank=0,
                                      nullity=n - total_rank,
                                      contribution=np.zeros(n)))
            continue
        if J.shape[0] == 1 and weight is None:
            # Scalar task, fast path. N is symmetric, so N J_iᵀ is both
            # (J_i N)ᵀ (the projected Jacobian) and, scaled by f/‖J_i‖, the
            # column N J_i⁺.
            row = J[0]
            norm = math.sqrt(float(row @ row))
            Nj = row if N is None else N @ row
            f = _scalar_factor(norm, damping)
            column = Nj * (f / norm)                       # N J_i⁺
            term = column * float(rate[0])
            q += term
            if use_varpi:
                N_inverse = column.reshape(n, 1)
                if compensation == "additive":
                    Jbar_acc = Jbar_acc + N_inverse @ bars[i]
                else:
                    Jbar_acc = (N_inverse @ bars[i] + Jbar_acc
                                - N_inverse @ (J @ Jbar_acc))
            s_proj = math.sqrt(float(Nj @ Nj))
            rank = int(s_proj > rank_tolerance * norm and s_proj > 0.0)
            if rank:
                N = ((np.eye(n) if N is None else N)
                     - (Nj * (1.0 / (s_proj * s_proj)))[:, None] * Nj)
            total_rank += rank
            levels.append(LevelReport(
                singular_values=np.array([s_proj]), rank=rank,
                nullity=n - total_rank, contribution=term))
            continue
        inverse = (inverses[i] if inverses is not None
                   and inverses[i] is not None
                   else level_inverse(J, weight, damping))
        N_inverse = inverse if N is None else N @ inverse
        term = N_inverse @ rate
        q += term
        if use_varpi:
            if compensation == "additive":
                Jbar_acc = Jbar_acc + N_inverse @ bars[i]
            else:
                Jbar_acc = (N_inverse @ bars[i]
                            + Jbar_acc - N_inverse @ (J @ Jbar_acc))
        s, rank, basis = _project(J, N, rank_tolerance)
        if rank:
            N = (np.eye(n) if N is None else N) - basis.T @ basis
        total_rank += rank
        levels.append(LevelReport(singular_values=s, rank=rank,
                                  nullity=n - total_rank, contribution=term))
    if use_varpi:
        q = q - Jbar_acc @ varpi
    else:
        Jbar_acc = np.zeros((n, 0))
    return HierarchyResult(velocity=q, levels=levels,
                           compensation=Jbar_acc,
                           projector=np.eye(n) if N is None else N)


def hierarchical_velocity(jacobians, rates, weight=None, *,
                          level_weights=None,
                          damping: Damping | None = None) -> np.ndarray:
    """Eq. 24 without the ϖ term: q̇ = J_0^# σ̃_0 + Σ_{i≥1}
    N_{0|…|i−1} J_i⁺ σ̃_i. Tasks are given highest priority first; the caller
    folds −J̄_i ϖ into the rates (Eq. 15). ``weight`` is the
    motion-distribution matrix W of the top task's inverse (Eq. 18);
    ``level_weights`` (one entry per level, None = unweighted) overrides it,
    e.g. to weight the servo task below an activated safety task
    (Eq. 30)."""
    if level_weights is None:
        level_weights = [weight] + [None] * (len(jacobians) - 1)
    return solve_hierarchy(jacobians, rates, level_weights,
                           damping=damping).velocity


def weighted_sum_task(jacobians, rates, task_weights):
    """One task from several (ref. [28]): J_Σ = Σ w_k J_k and
    σ̃_Σ = Σ w_k σ̃_k (subtasks of equal row count, usually scalar cost
    functions). Returns (J_Σ, σ̃_Σ)."""
    if not (len(jacobians) == len(rates) == len(task_weights)) or \
            len(jacobians) == 0:
        raise ValueError("weighted_sum_task needs one Jacobian, rate and "
                         "weight per subtask")
    Js = [_as_matrix(J) for J in jacobians]
    J_sum = sum(w * J for w, J in zip(task_weights, Js))
    rate_sum = sum(w * np.asarray(r, dtype=float).reshape(-1)
                   for w, r in zip(task_weights, rates))
    return J_sum, rate_sum


def weighted_sum_velocity(primary_jacobians, primary_rates,
                          subtask_jacobians, subtask_rates, subtask_weights,
                          *, primary_weights=None,
                          damping: Damping | None = None) -> np.ndarray:
    """The baseline law of the paper's ref. [28]: the primary tasks (e.g.
    [J_I H, J_S]) in hierarchy, then ONE secondary task, the weighted sum of
    the subtasks (:func:`weighted_sum_task`), in their null space:
    q̇ = … + N_{primary} J_Σ⁺ σ̃_Σ. Unlike Eq. 30, antagonistic subtasks
    compete inside J_Σ instead of being prioritized."""
    J_sum, rate_sum = weighted_sum_task(subtask_jacobians, subtask_rates,
                                        subtask_weights)
    jacobians = list(primary_jacobians) + [J_sum]
    rates = list(primary_rates) + [rate_sum]
    weights = (list(primary_weights) if primary_weights is not None
               else [None] * len(primary_jacobians)) + [None]
    return solve_hierarchy(jacobians, rates, weights,
                           damping=damping).velocity
