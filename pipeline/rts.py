"""The Rauch-Tung-Striebel smoother of a closed-loop error-state Kalman filter.

The forward filter resets its error state to zero after putting each correction ``dx_k`` into
the nominal state, so the smoothed error relative to the nominal state after epoch ``k``'s update
is (Rauch, Tung and Striebel 1965, in error-state form)::

    A_k   = P_k Phi_k^T P_{k+1|k}^-1
    e_k   = A_k (e_{k+1} + dx_{k+1}),                 e_K = 0
    P_k^s = P_k + A_k (P_{k+1}^s - P_{k+1|k}) A_k^T,  P_K^s = P_K

with ``P_k`` the covariance after the update at ``k`` and ``P_{k+1|k} = Phi_k P_k Phi_k^T + Q_k``
the prediction. The smoothed cross-covariance of two epochs ``a < b`` is
``Cov(x_a, x_b) = A_a A_{a+1} ... A_{b-1} P_b^s``: for one state ``j`` it is a vector carried
backwards, ``c <- A_k c`` from ``c = P_b^s[:, j]``, which gives the variance of a difference of
that state over a span, ``Var(x_b,j - x_a,j)`` (a segment's distance).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: Epochs whose transitions are computed at once.
BLOCK = 512


@dataclass
class Smoothed:
    """The smoother's output per epoch boundary ``k = 0..K``: the error ``err`` (K+1, m)
    relative to the filter's nominal state, the variances ``var`` (K+1, m) (the diagonal of
    ``P^s``), the variance ``var_h`` (K+1,) of the linear functional ``h_k . x`` for each row of
    the ``h`` given, and ``span_var`` (one per span): ``Var(x_b,j - x_a,j)``."""

    err: np.ndarray
    var: np.ndarray
    var_h: np.ndarray
    span_var: np.ndarray


def smooth(
    P: Callable[[int], np.ndarray],
    transitions: Callable[[int, int], tuple[np.ndarray, np.ndarray]],
    dx: np.ndarray,
    h: np.ndarray,
    spans: list[tuple[int, int]],
    state: int,
) -> Smoothed:
    """Run the smoother backwards over ``K`` epochs.

    ``P(k)`` the filtered covariance (m, m) at boundary ``k`` (0..K); ``transitions(lo, hi)``
    the ``(Phi_k, Q_k)`` of epochs ``lo <= k < hi`` as (hi - lo, m, m) arrays (asked for a block
    at a time, so that they can be computed at once); ``dx`` (K+1, m) the corrections made at each
    boundary; ``h`` (K+1, m) a functional per boundary whose smoothed variance is wanted;
    ``spans``: disjoint boundary pairs ``(a, b)``, ``a < b``, for ``Var(x_b - x_a)`` of state
    index ``state``.
    """
    K = len(dx) - 1
    m = dx.shape[1]
    err = np.zeros((K + 1, m))
    var = np.zeros((K + 1, m))
    var_h = np.zeros(K + 1)
    span_var = np.zeros(len(spans))
    ends = {b: i for i, (_, b) in enumerate(spans)}
    starts = {a: i for i, (a, _) in enumerate(spans)}
    end_var = np.zeros(len(spans))
    Ps = P(K)
    e = np.zeros(m)
    carried = None  # Cov(x_k, x_b[state]) inside a span that ends at b

    def record(k: int, Ps: np.ndarray) -> None:
        nonlocal carried
        var[k] = np.diag(Ps)
        var_h[k] = h[k] @ Ps @ h[k]
        if carried is not None and k in starts:
            i = starts[k]
            span_var[i] = var[k, state] + end_var[i] - 2.0 * carried[state]
            carried = None
        if k in ends:
            carried = Ps[:, state].copy()
            end_var[ends[k]] = Ps[state, state]

    record(K, Ps)
    block_Phi: np.ndarray
    block_Q: np.ndarray
    lo = K
    for k in range(K - 1, -1, -1):
        if k < lo:
            lo = max(k + 1 - BLOCK, 0)
            block_Phi, block_Q = transitions(lo, k + 1)
        Pk = P(k)
        Phi, Q = block_Phi[k - lo], block_Q[k - lo]
        predicted = Phi @ Pk @ Phi.T + Q
        A = Pk @ Phi.T @ np.linalg.inv(predicted)
        e = A @ (e + dx[k + 1])
        Ps = Pk + A @ (Ps - predicted) @ A.T
        err[k] = e
        if carried is not None:
            carried = A @ carried
        record(k, Ps)
    return Smoothed(err, var, var_h, np.maximum(span_var, 0.0))
