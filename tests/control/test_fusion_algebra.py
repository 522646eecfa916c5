"""The pose EKF's hand-written covariance algebra (:mod:`walkerd.control.fusion`) against the
straightforward numpy form, for random matrices and Jacobians (issue 13: the hot path's
sparse ``F C F'`` must stay the textbook product)."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from walkerd.control.fusion import N, _add_outer, _transform

entries = st.floats(-10.0, 10.0, allow_nan=False)


@st.composite
def sparse_jacobians(draw):
    """``F - I`` as the fusion writes it: rows, each with (column, value) terms."""
    rows = draw(st.lists(st.integers(0, N - 1), min_size=1, max_size=3, unique=True))
    f = []
    for i in rows:
        cols = draw(st.lists(st.integers(0, N - 1), min_size=1, max_size=3, unique=True))
        f.append((i, tuple((j, draw(entries)) for j in cols if j != i)))
    return tuple(f)


@given(st.lists(entries, min_size=N * N, max_size=N * N), sparse_jacobians())
def test_transform_is_F_C_Ft(values: list[float], f) -> None:
    a = np.array(values).reshape(N, N)
    c = a @ a.T  # symmetric PSD, as a covariance
    F = np.eye(N)
    for i, terms in f:
        for j, v in terms:
            F[i, j] += v
    got = np.array(_transform([list(r) for r in c], f))
    want = F @ c @ F.T
    scale = max(1.0, float(np.abs(F).max()) ** 2 * float(np.abs(c).max()))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * scale)


@given(
    st.lists(entries, min_size=N * N, max_size=N * N),
    st.lists(entries, min_size=3, max_size=3),
    st.floats(0.0, 5.0),
)
def test_add_outer_is_q_g_gt(values: list[float], g: list[float], q: float) -> None:
    c = np.array(values).reshape(N, N)
    idx = (0, 1, 2)
    m = [list(r) for r in c]
    _add_outer(m, idx, g, q)
    want = c.copy()
    want[np.ix_(idx, idx)] += q * np.outer(g, g)
    np.testing.assert_allclose(np.array(m), want, rtol=1e-14, atol=1e-13)
