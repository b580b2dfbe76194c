"""
Buffet intensity from the innovations: measurement noise that grows with unsteady loads.

In separated flow the coefficients carry broadband fluctuations (buffet)
that are not a change of the flow state: Eq. 3 describes the mean flow,
and a filter that takes them for signal moves x with every gust of them.
Their intensity is estimated per fused coefficient by covariance matching
(Mehra 1972): the excess of the squared innovation over its predicted
variance,

    e_k = y_k² − (H·P·Hᵀ + r)_k,   b_k = b_{k−1} + w·(e_k − b_{k−1}),
    w = 1 − exp(−h/T_b),

b ≥ 0 the buffet variance (``buffet_time_constant_s`` = T_b). Buffet is
band-limited, its samples correlated over about T_c
(``buffet_correlation_s``), so a sum over n samples has the variance of
n·2T_c/h white ones: the measurement variance fused is r + b·max(1, 2T_c/h).
y_k² is clipped at gate²·S (a single spike raises b no more than the gate
would let through), and with the model exact e_k averages to 0.
"""

from __future__ import annotations

import math


class BuffetNoise:
    """Per fused coefficient: the buffet variance b from the innovations, and r's addition."""

    def __init__(self, count: int, time_constant_s: float, correlation_s: float, gate: float):
        self.variance = [0.0] * count
        self.configure(time_constant_s, correlation_s, gate)

    def configure(self, time_constant_s: float, correlation_s: float, gate: float) -> None:
        self.time_constant_s = time_constant_s
        self.correlation_s = correlation_s
        self.gate2 = gate * gate

    def reset(self) -> None:
        self.variance = [0.0] * len(self.variance)

    def added_variance(self, dt: float) -> list:
        """Return what to add to each coefficient's measurement variance (step interval dt)."""
        if self.time_constant_s <= 0.0:
            return [0.0] * len(self.variance)
        factor = max(1.0, 2.0 * self.correlation_s / dt) if dt > 0.0 else 1.0
        return [b * factor for b in self.variance]

    def observe(self, dt: float, innovations, innovation_variances, added) -> None:
        """
        Update b from one step's innovations.

        ``innovations``: y (NaN: not measured), ``innovation_variances`` their variances S
        as gated, ``added`` the buffet variance in them (:meth:`added_variance`).
        """
        if self.time_constant_s <= 0.0 or dt <= 0.0:
            return
        weight = -math.expm1(-dt / self.time_constant_s)
        gate2 = self.gate2
        out = self.variance
        for i, (y, s, a) in enumerate(zip(innovations, innovation_variances, added)):
            if y != y or s != s:
                continue
            excess = min(y * y, gate2 * s) - (s - a)
            out[i] = max(out[i] + weight * (excess - out[i]), 0.0)


__all__ = ['BuffetNoise']
