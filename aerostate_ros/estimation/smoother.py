"""
Offline Rauch–Tung–Striebel smoothing of a recorded filter run (post-flight analysis).

filterpy's ``KalmanFilter.rts_smoother(Xs, Ps, Fs, Qs)`` takes per-step
transition matrices and process noise (Fs[k], Qs[k] predict step k from
k − 1) but assumes a linear process x_k = F_k·x_{k−1}. The flow-state step is
affine, x_k = F_k·x_{k−1} + b_k (the target x0 enters additively), and the
extended RTS smoother uses the filter's own prediction x_k⁻ = f(x_{k−1}),
i.e. b_k = x_k⁻ − F_k·x_{k−1}. Shifting every state by the deterministic
sequence m_k = F_k·m_{k−1} + b_k (m_0 = 0) removes the offsets exactly:
z_k = x_k − m_k obeys z_k = F_k·z_{k−1} + w_k, filterpy smooths z, and
x̂_k = ẑ_k + m_k. (The method ``KalmanFilter.rts_smoother`` predicts step
k + 1 from k with Fs[k + 1], Qs[k + 1], the history's indexing; filterpy's
module-level ``rts_smoother`` function would need them shifted.)

The smoothing is exact for the filter's model, not for what the model
leaves out: a vane bias moves x0(α) for filter and smoother alike, and in
attached flow (x ≈ 1, where C_Z hardly depends on x) every measurement moves
x by noise, the smoother's two-sided use of the data more than the
filter's. The estimator therefore smooths a second run of the filter with
less x process noise, not the online run
(:meth:`~aerostate_ros.estimation.estimator.FlowStateEstimator.smoothed`;
doc/design.md, "The smoother's pass").
"""

from __future__ import annotations

from aerostate_ros.errors import AerostateError
from filterpy.kalman import KalmanFilter
import numpy as np


def rts_smooth(history, model):
    """
    (smoothed means (N, d), covariances (N, d, d)) of a :class:`FilterHistory`.

    The first ``model.n_states`` components (the flow states) are kept in
    the model's bounds.
    """
    if len(history) < 2:
        raise AerostateError('smoother: the filter ran for fewer than 2 steps')
    Xs = np.array(history.x)
    Ps = np.array(history.P)
    Fs = np.array(history.F)
    Qs = np.array(history.Q)
    prior = np.array(history.x_prior)
    offsets = prior[1:] - np.einsum('kij,kj->ki', Fs[1:], Xs[:-1])
    shift = np.zeros_like(Xs)
    for k in range(1, len(Xs)):
        shift[k] = Fs[k] @ shift[k - 1] + offsets[k - 1]
    smoother = KalmanFilter(dim_x=Xs.shape[1], dim_z=1)
    xs, Ps_smooth, _, _ = smoother.rts_smoother(Xs - shift, Ps, Fs, Qs)
    xs += shift
    n = model.n_states
    lower, upper = model.state_bounds
    xs[:, :n] = np.clip(xs[:, :n], lower, upper)
    return xs, Ps_smooth


__all__ = ['rts_smooth']
