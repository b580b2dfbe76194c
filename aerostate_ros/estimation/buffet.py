"""
Buffet intensity from the innovations: measurement noise that grows with unsteady loads.

In separated flow the coefficients carry broadband fluctuations (buffet)
that are not a change of the flow state: Eq. 3 describes the mean flow,
and a filter that takes them for signal moves x with every gust of them.
Their intensity is estimated per fused coefficient by covariance matching
(Mehra 1972) on the band-limited part of the innovations. Buffet is
zero-mean over its correlation time T_c (``buffet_correlation_s``); a
sustained bias (a shifted sensor, a table error), even one that grows
or shrinks with the load, is not. So each innovation is compared with its
one-step forecast ŷ_k by Brown's double exponential smoothing of the past
ones (level and trend, time constant T_m = T_c, w = 1 − exp(−h/T_m)):

    s1 ← s1 + w·(y − s1),   s2 ← s2 + w·(s1 − s2),
    ŷ = 2·s1 − s2 + w/(1 − w)·(s1 − s2),

which follows a step within a few T_m and a ramp without lag. The buffet
variance b ≥ 0 follows the excess of y_k·(y_k − ŷ_k) over the predicted
variance S_k = (H·P·Hᵀ + r)_k,

    e_k = (y_k·(y_k − ŷ_k) − S_k) / κ,   b_k = b_{k−1} + w_b·(e_k − b_{k−1}),
    w_b = 1 − exp(−h/T_b)

(``buffet_time_constant_s`` = T_b). The product, not the square: ŷ_k
depends on earlier samples only, so with white noise E[y·(y − ŷ)] is S
exactly, and a sustained bias times the zero-mean deviation averages out.
Buffet correlated over T_c (an Ornstein–Uhlenbeck process) keeps the
fraction κ = 1/4 of its variance in E[y·(y − ŷ)] (the integral of
Re(1 − P(iω)) over its spectrum, P(s) = (1 + 2sT)/(1 + sT)² the
forecast's response, T = T_c), hence the division. A measurement the gate
rejects does not update b: it is an outlier or a shift, which the gate
and its rejection timeout handle, not buffet (b grows with the
separation, gradually, through samples the gate passes). The forecast
follows every sample, rejected or not, its input clipped at gate·√S from
it so that a single spike moves it little, and starts again at 0 when the
filter does; T_c = 0 (white buffet): no forecast, ŷ = 0, κ = 1. Buffet is
band-limited, its samples correlated over about T_c, so a sum over n
samples has the variance of n·2T_c/h white ones: the measurement variance
fused is r + b·max(1, 2T_c/h). With the model exact e_k averages to 0.
"""

from __future__ import annotations

import math

# E[y·(y − ŷ)] / Var(buffet) for buffet correlated over T_c and the forecast's T_m = T_c.
KEPT_FRACTION = 0.25


class BuffetNoise:
    """Per fused coefficient: the buffet variance b from the innovations, and r's addition."""

    def __init__(self, count: int, time_constant_s: float, correlation_s: float, gate: float):
        self.variance = [0.0] * count
        self.configure(time_constant_s, correlation_s, gate)
        self.restart()

    def configure(self, time_constant_s: float, correlation_s: float, gate: float) -> None:
        self.time_constant_s = time_constant_s
        self.correlation_s = correlation_s
        self.gate = gate

    def reset(self) -> None:
        self.variance = [0.0] * len(self.variance)
        self.restart()

    def restart(self) -> None:
        """Forget the innovations' forecast (the filter started again: its innovations too)."""
        self._smoothed = [[0.0, 0.0] for _ in self.variance]

    def added_variance(self, dt: float) -> list:
        """Return what to add to each coefficient's measurement variance (step interval dt)."""
        if self.time_constant_s <= 0.0:
            return [0.0] * len(self.variance)
        factor = max(1.0, 2.0 * self.correlation_s / dt) if dt > 0.0 else 1.0
        return [b * factor for b in self.variance]

    def observe(self, dt: float, innovations, innovation_variances, added, kept) -> None:
        """
        Update the forecasts and b from one step's innovations.

        ``innovations``: y (NaN: not measured), ``innovation_variances`` their variances S
        as gated, ``added`` the buffet variance in them (:meth:`added_variance`), ``kept``
        whether the gate passed each.
        """
        if self.time_constant_s <= 0.0 or dt <= 0.0:
            return
        weight = -math.expm1(-dt / self.time_constant_s)
        smoothing = self.correlation_s > 0.0
        w = -math.expm1(-dt / self.correlation_s) if smoothing else 0.0
        # a step of many correlation times (an IMU gap): the forecast has nothing to go on
        if w > 1.0 - 1e-9:
            self.restart()
        trend = w / (1.0 - w) if w <= 1.0 - 1e-9 else 0.0
        kept_fraction = KEPT_FRACTION if smoothing else 1.0
        out = self.variance
        rows = zip(innovations, innovation_variances, added, kept)
        for i, (y, s, a, keep) in enumerate(rows):
            if y != y or s != s:
                continue
            smoothed = self._smoothed[i]
            s1, s2 = smoothed
            forecast = 2.0 * s1 - s2 + trend * (s1 - s2) if smoothing else 0.0
            deviation = y - forecast
            if keep:
                excess = (y * deviation - (s - a)) / kept_fraction
                out[i] = max(out[i] + weight * (excess - out[i]), 0.0)
            if smoothing:
                limit = self.gate * math.sqrt(s)
                s1 += w * (forecast + min(max(deviation, -limit), limit) - s1)
                smoothed[0], smoothed[1] = s1, s2 + w * (s1 - s2)


__all__ = ['BuffetNoise']
