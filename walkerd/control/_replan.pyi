"""Types of the compiled hot path of a replan (walkerd/control/_replan.c): each array is a
C-contiguous buffer of float64 of the size the C function checks."""

import numpy as np
from numpy.typing import NDArray

_Doubles = NDArray[np.float64]

def fit(
    rows: _Doubles, hermite: _Doubles, tf: float, coeffs: _Doubles, deriv: _Doubles, /
) -> None: ...
def speed_quartic(rows: _Doubles, gram: _Doubles, out: _Doubles, q: int, /) -> None: ...
def tf_costs(
    quartic: _Doubles, weights: _Doubles, tfs: _Doubles, v0: float, out: _Doubles, q: int, n: int, /
) -> int: ...
def warm_tf(
    rows: _Doubles,
    gram: _Doubles,
    weights: _Doubles,
    ratios: _Doubles,
    hint: float,
    v0: float,
    quartic: _Doubles,
    q: int,
    n: int,
    /,
) -> int: ...
def warm_fit(
    x0: float,
    y0: float,
    v0: float,
    w0: float,
    xf: float,
    yf: float,
    c0: float,
    s0: float,
    cf: float,
    sf: float,
    hint: float,
    hermite: _Doubles,
    gram: _Doubles,
    weights: _Doubles,
    ratios: _Doubles,
    scratch: _Doubles,
    coeffs: _Doubles,
    deriv: _Doubles,
    q: int,
    n: int,
    /,
) -> int: ...
def candidate_stats(
    deriv: _Doubles,
    u: _Doubles,
    u1: _Doubles,
    u2: _Doubles,
    out: _Doubles,
    N: int,
    S: int,
    clip: bool,
    tf: float,
    F: float,
    M: float,
    m: float,
    I: float,
    b: float,
    r: float,
    /,
) -> None: ...
def nearest(
    xs: _Doubles, ys: _Doubles, lo: int, hi: int, x: float, y: float, /
) -> tuple[int, float]: ...
