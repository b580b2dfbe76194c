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
from aerostate_ros.estimation.spill import StepArrays
from filterpy.kalman import KalmanFilter
import numpy as np


def rts_smooth(history, model, columns: int | None = None):
    """
    (smoothed means (N, c), smoothed 1σ (N, c)) of a :class:`FilterHistory`.

    ``columns``: c, the first components returned (all d if None). The
    first ``model.n_states`` components (the flow states) are kept in the
    model's bounds. The history is taken a run of steps at a time
    (:meth:`FilterHistory.chunks`): forward for the offsets m_k, then
    backward, each run smoothed by filterpy with its last step replaced by
    the smoothed first step of the run after it, which is where the
    backward recursion of one whole pass stands there (the same numbers).
    A spilled history's offsets are spilled too, so what stays in memory
    for the whole flight is the c returned columns.
    """
    steps = len(history)
    if steps < 2:
        raise AerostateError('smoother: the filter ran for fewer than 2 steps')
    d = history.n
    c = d if columns is None else columns
    offsets_of_runs = StepArrays(d, spill=history.spilled)
    try:
        previous = None                 # (x, m) of the step before the run
        for start, Xs, _, prior, Fs, _ in history.chunks():
            before = np.vstack((Xs[:1] if previous is None else previous[0][None, :], Xs[:-1]))
            offsets = prior - np.einsum('kij,kj->ki', Fs, before)
            shift = np.zeros((len(Xs), d))
            last = np.zeros(d) if previous is None else previous[1]
            for k in range(len(Xs)):
                if start + k == 0:
                    continue
                last = shift[k] = Fs[k] @ last + offsets[k]
            offsets_of_runs.extend(shift)
            previous = (Xs[-1], last)
        smoother = KalmanFilter(dim_x=d, dim_z=1)
        xs = np.empty((steps, c))
        std = np.empty((steps, c))
        after = None                    # (smoothed z, P) and (F, Q) of the step after the run
        for (start, Xs, Ps, _, Fs, Qs), (_, shift) in zip(
                history.chunks(reverse=True), offsets_of_runs.chunks(reverse=True), strict=True):
            Zs = Xs - shift
            if after is not None:
                (z_next, P_next), (F_next, Q_next) = after
                Zs = np.vstack((Zs, z_next[None, :]))
                Ps = np.concatenate((Ps, P_next[None, :, :]))
                Fs = np.concatenate((Fs, F_next[None, :, :]))
                Qs = np.concatenate((Qs, Q_next[None, :, :]))
            zs, Ps_smooth, _, _ = smoother.rts_smoother(Zs, Ps, Fs, Qs)
            rows = len(Xs)
            after = ((zs[0], Ps_smooth[0]), (Fs[0], Qs[0]))
            xs[start:start + rows] = (zs[:rows] + shift)[:, :c]
            std[start:start + rows] = np.sqrt(np.maximum(
                np.diagonal(Ps_smooth[:rows], axis1=1, axis2=2), 0.0))[:, :c]
    finally:
        offsets_of_runs.close()
    n = min(model.n_states, c)
    lower, upper = model.state_bounds
    xs[:, :n] = np.clip(xs[:, :n], lower[:n], upper[:n])
    return xs, std


__all__ = ['rts_smooth']
