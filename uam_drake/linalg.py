"""numpy.linalg's factorizations for the hot paths of the estimator and the
controller: the same LAPACK kernels (so the same bits) without the public
wrappers' per-call checks, which cost as much as a 6 × 10 SVD or a 7 × 7
solve itself.

The kernels are numpy's private ``numpy.linalg._umath_linalg``: they are
used only if they are there, take the signatures used here and agree bit
for bit with the public functions on a probe; otherwise every function here
calls the public one. Inputs must be real float64 arrays (the callers'
are); failures raise numpy's LinAlgError as the public functions do.
"""

import numpy as np
from numpy.linalg import LinAlgError


def _probe():
    try:
        from numpy.linalg import _umath_linalg as kernels
        probe = np.array([[2.0, 1.0, 0.5], [0.0, 1.0, 3.0]])
        square = probe @ probe.T + np.eye(2)
        ours = (*kernels.svd_s(probe, signature="d->ddd"),
                *kernels.svd_f(square, signature="d->ddd"),
                *kernels.eigh_lo(square, signature="d->dd"),
                kernels.solve1(square, probe[:, 0], signature="dd->d"),
                kernels.inv(square, signature="d->d"))
        public = (*np.linalg.svd(probe, full_matrices=False),
                  *np.linalg.svd(square), *np.linalg.eigh(square),
                  np.linalg.solve(square, probe[:, 0]),
                  np.linalg.inv(square))
        if all(np.array_equal(a, b) for a, b in zip(ours, public)):
            return kernels
    except Exception:       # pragma: no cover - another numpy layout
        pass
    return None             # pragma: no cover


_kernels = _probe()


def _call(name: str, signature: str, *args):
    """The kernel ``name`` on ``args`` with its floating-point flags
    ignored: a LAPACK failure shows as NaN in the output instead."""
    with np.errstate(invalid="ignore"):
        return getattr(_kernels, name)(*args, signature=signature)


def _finite_ends(x) -> bool:
    """A LAPACK failure fills the output with NaN: its first and last
    entries tell."""
    return x.size == 0 or (x.flat[0] == x.flat[0] and x.flat[-1] == x.flat[-1])


def svd(a, full_matrices: bool = False):
    """np.linalg.svd(a, full_matrices) of a real matrix: (U, s, Vt)."""
    if _kernels is None:    # pragma: no cover
        return np.linalg.svd(a, full_matrices=full_matrices)
    U, s, Vt = _call("svd_f" if full_matrices else "svd_s", "d->ddd", a)
    if not _finite_ends(s):
        raise LinAlgError("SVD did not converge")
    return U, s, Vt


def eigh(a):
    """np.linalg.eigh(a) (lower triangle) of a real symmetric matrix:
    (eigenvalues ascending, eigenvectors as columns)."""
    if _kernels is None:    # pragma: no cover
        return np.linalg.eigh(a)
    w, V = _call("eigh_lo", "d->dd", a)
    if not _finite_ends(w):
        raise LinAlgError("Eigenvalues did not converge")
    return w, V


def solve(a, b):
    """np.linalg.solve(a, b) for a square a and a vector b."""
    if _kernels is None:    # pragma: no cover
        return np.linalg.solve(a, b)
    x = _call("solve1", "dd->d", a, b)
    # Not finite: the public function raises LinAlgError if a is singular.
    return x if np.isfinite(x).all() else np.linalg.solve(a, b)


def inv(a):
    """np.linalg.inv(a) of a square matrix."""
    if _kernels is None:    # pragma: no cover
        return np.linalg.inv(a)
    x = _call("inv", "d->d", a)
    return x if np.isfinite(x).all() else np.linalg.inv(a)
