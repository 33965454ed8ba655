"""uam_drake.linalg: numpy's LAPACK kernels without the public wrappers
give numpy.linalg's results bit for bit, and fail as numpy.linalg does."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from uam_drake import linalg

seeds = st.integers(min_value=0, max_value=2**32 - 1)


def test_the_kernels_are_in_use(monkeypatch):
    # Without them every function falls back to the public one (correct,
    # only slower) and the tests below compare numpy with itself: say so.
    if linalg._kernels is None:
        pytest.skip("numpy.linalg._umath_linalg is not there: "
                    "uam_drake.linalg uses numpy.linalg (slower)")
    # With them, no function goes through numpy.linalg's public ones.
    def public(*args, **kwargs):
        raise AssertionError("numpy.linalg's public function was called")
    for name in ("svd", "eigh", "solve", "inv"):
        monkeypatch.setattr(np.linalg, name, public)
    S = np.array([[4.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 2.0]])
    U, s, Vt = linalg.svd(S[:2])
    assert np.allclose(U * s @ Vt, S[:2])
    w, V = linalg.eigh(S)
    assert np.allclose(V * w @ V.T, S)
    assert np.allclose(S @ linalg.solve(S, np.ones(3)), np.ones(3))
    assert np.allclose(S @ linalg.inv(S), np.eye(3))


@given(seeds)
@settings(max_examples=40, deadline=None)
def test_same_bits_as_numpy_linalg(seed):
    rng = np.random.default_rng(seed)
    for shape in [(6, 10), (2, 10), (3, 4), (10, 10), (1, 10), (40, 12),
                  (3, 3)]:
        A = rng.normal(size=shape)
        for mine, ref in zip(linalg.svd(A),
                             np.linalg.svd(A, full_matrices=False)):
            assert np.array_equal(mine, ref)
        for mine, ref in zip(linalg.svd(A, full_matrices=True),
                             np.linalg.svd(A)):
            assert np.array_equal(mine, ref)
        G = A @ A.T
        for mine, ref in zip(linalg.eigh(G), np.linalg.eigh(G)):
            assert np.array_equal(mine, ref)
        S = G + np.eye(len(G))
        b = rng.normal(size=len(G))
        assert np.array_equal(linalg.solve(S, b), np.linalg.solve(S, b))
        assert np.array_equal(linalg.inv(S), np.linalg.inv(S))


def test_non_finite_input_raises_like_numpy():
    A = np.ones((3, 5))
    A[1, 2] = np.nan
    with pytest.raises(np.linalg.LinAlgError):
        linalg.svd(A)
    with pytest.raises(np.linalg.LinAlgError):
        linalg.svd(A, full_matrices=True)
    with pytest.raises(np.linalg.LinAlgError):
        linalg.eigh(A @ A.T)


def test_singular_systems_raise_like_numpy():
    singular = np.array([[1.0, 2.0], [2.0, 4.0]])
    for function in (lambda: linalg.solve(singular, np.ones(2)),
                     lambda: linalg.inv(singular)):
        with pytest.raises(np.linalg.LinAlgError):
            function()
