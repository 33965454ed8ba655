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


def AnalyzeMission(result, scenario) -> dict:
    """Eq. 29 (corrected) along a logged mission's servo phase: at every
    control step the closed-loop matrix of the S, G, L levels (in the
    configured order; the safety task is left out — its activation is
    reported), its eigenvalues, the orthogonality and independence norms,
    the nullities, and the Lyapunov functions V_i = ½‖σ_i‖² of the
    controller's own task errors with the sign of their derivatives."""
    from uam_drake.control.mission import SERVO
    from uam_drake.control.task_priority import UnpackDiagnostics
    from uam_drake.control.tasks import (
        UamKinematics, cog_task, joint_limit_task, motion_weight, servo_task)
    from uam_drake.plant.attitude_loop_math import (
        quaternion_to_rotation, roll_pitch_yaw)

    config = scenario.controller
    kin = UamKinematics(config.model, config.payload_mass)
    gains = dict(S=scenario.servo.gain, G=config.cog.gain,
                 L=config.joint_limits.gain)
    names = [t for t in config.tasks if t in gains]
    rows = []
    servo = np.flatnonzero(result.phase == SERVO)
    for i in servo:
        x = result.state[i]
        q_a = x[7:13]
        roll, pitch, _ = roll_pitch_yaw(quaternion_to_rotation(x[0:4]))
        diag = UnpackDiagnostics(result.diagnostics[i])
        tasks = dict(
            S=servo_task(kin.camera_jacobian(q_a), np.zeros(6)),
            G=cog_task(*kin.arm_cog(q_a), roll, pitch, gains["G"]),
            L=joint_limit_task(q_a, kin.lower, kin.upper, gains["L"]))
        stack = [tasks[n] for n in names]
        weight = (motion_weight(diag["gamma"]) if "S" == names[0]
                  and config.servo.motion_distribution else None)
        analysis = analyze_hierarchy(
            [t.jacobian for t in stack], [gains[n] for n in names],
            bar_jacobians=[t.bar_jacobian for t in stack],
            top_weight=weight)
        errors = {level["task"]: float(level["error"])
                  for level in diag["levels"]}
        rows.append(dict(
            time=float(result.time[i]), analysis=analysis,
            safety_activation=diag["safety_activation"],
            V={n: 0.5 * errors.get(n, 0.0) ** 2 for n in names}))
    if not rows:
        raise ValueError("the mission has no servo phase to analyze")
    t = np.array([r["time"] for r in rows])
    max_real = np.array([r["analysis"].max_real_eigenvalue for r in rows])
    orth = np.array([r["analysis"].orthogonality for r in rows])
    indep = np.array([r["analysis"].independence for r in rows])
    V = {n: np.array([r["V"][n] for r in rows]) for n in names}
    dV = {n: np.diff(v) / np.diff(t) for n, v in V.items()}
    return dict(
        tasks=names, time=t, max_real=max_real, orthogonality=orth,
        independence=indep, V=V,
        summary=dict(
            tasks=names,
            hurwitz=bool(np.all(max_real < 0.0)),
            max_real_eigenvalue=float(max_real.max()),
            nullspace_dims=[10] + rows[0]["analysis"].nullities,
            nullspace_dims_min=[int(min(r["analysis"].nullities[k]
                                        for r in rows))
                                for k in range(len(names))],
            orthogonality_max=float(np.nanmax(orth)) if orth.size else 0.0,
            independence_max=float(np.nanmax(indep)) if indep.size else 0.0,
            lyapunov_increasing_fraction={
                n: float(np.mean(d > 1e-9)) for n, d in dV.items()},
            safety_ever_active=bool(any(r["safety_activation"] > 0.0
                                        for r in rows)),
            steps=len(rows)))


def WriteStabilityReport(analysis: dict, folder) -> dict:
    """stability.json, eigenvalues.png, coupling.png, lyapunov.png and
    report.md (the paper's claims, with the verdict of the corrected
    Eq. 29)."""
    import json
    from pathlib import Path

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    s = analysis["summary"]
    (folder / "stability.json").write_text(json.dumps(s, indent=2) + "\n")
    t = analysis["time"]
    names = analysis["tasks"]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(t, analysis["max_real"])
    ax.axhline(0.0, color="k", lw=0.7)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("max Re λ(A)")
    ax.set_title("largest eigenvalue of the corrected Eq. 29 (servo phase)")
    fig.tight_layout()
    fig.savefig(folder / "eigenvalues.png", dpi=110)
    plt.close(fig)
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.5))
    for k, name in enumerate(names[1:]):
        axes[0].semilogy(t, np.maximum(analysis["orthogonality"][:, k],
                                       1e-16), label=f"{name} vs above")
        axes[1].semilogy(t, np.maximum(analysis["independence"][:, k],
                                       1e-16), label=f"{name} vs above")
    axes[0].set_title("orthogonality ‖J_i J_{0..i−1}⁺‖")
    axes[1].set_title("independence ‖J_i J_{0..i−1}⁺ J̄_{0..i−1}‖")
    for ax in axes:
        ax.set_xlabel("time [s]")
        ax.legend()
    fig.tight_layout()
    fig.savefig(folder / "coupling.png", dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for name in names:
        ax.semilogy(t, np.maximum(analysis["V"][name], 1e-16),
                    label=f"V_{name} = ½‖σ_{name}‖²")
    ax.set_xlabel("time [s]")
    ax.legend()
    ax.set_title("Lyapunov functions of the tasks")
    fig.tight_layout()
    fig.savefig(folder / "lyapunov.png", dpi=110)
    plt.close(fig)
    increasing = s["lyapunov_increasing_fraction"]
    lines = [
        "# Stability of the task hierarchy along the mission", "",
        f"Servo phase of the mission, {s['steps']} control steps, tasks "
        f"{' > '.join(names)} (safety "
        f"{'active at times' if s['safety_ever_active'] else 'never active'}"
        "). A is the closed-loop matrix of the stacked task errors, "
        "A_ik = −J_i N_{0..k−1} J_k^# Λ_k (MATH.md §6, corrected Eq. 29).",
        "", "| claim of the paper | here | verdict |", "|---|---|---|",
        f"| the closed loop of the errors is Hurwitz | max Re λ = "
        f"{s['max_real_eigenvalue']:.3g} over the trajectory | "
        f"{'holds' if s['hurwitz'] else 'fails'} — with the corrected "
        "(2,2) blocks −J_i N J_i^# Λ_i |",
        f"| J₁N₀J₁⁺ = I (printed Eq. 29) | orthogonality ‖J_i J⁺‖ up to "
        f"{s['orthogonality_max']:.3g} | " + (
            "holds: the tasks are orthogonal |"
            if s["orthogonality_max"] < 1e-9 else
            "fails: the tasks are not orthogonal, so the printed block "
            "−Λ₁ is wrong here; only the corrected form applies |"),
        f"| independence J₁J₀⁺J̄₀ = 0 (ϖ does not reach lower tasks) | up "
        f"to {s['independence_max']:.3g} | " + (
            "holds |" if s["independence_max"] < 1e-9 else
            "fails: the uncontrolled rates leak into the lower tasks |"),
        f"| null-space dimensions 10, 4, 3 (Sec. VI) | "
        f"{', '.join(map(str, s['nullspace_dims']))} | " + (
            "holds" if s["nullspace_dims"][:3] == [10, 4, 3] else "differs")
        + " (after none, S, G; the last entry is after L) |",
        "| every V_i decreases | fraction of steps with V̇ > 0: " +
        ", ".join(f"{n} {v:.0%}" for n, v in increasing.items()) + " | " +
        ("holds" if all(v < 0.05 for v in increasing.values()) else
         "fails for " + ", ".join(n for n, v in increasing.items()
                                  if v >= 0.05) +
         ": lower tasks act only in what the higher ones leave, and the "
         "measured errors carry the estimate's noise") + " |", "",
        "![](eigenvalues.png)", "", "![](coupling.png)", "",
        "![](lyapunov.png)", ""]
    (folder / "report.md").write_text("\n".join(lines))
    return s
