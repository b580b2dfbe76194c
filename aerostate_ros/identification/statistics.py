"""Standard errors, correlations and identifiability from a least-squares Jacobian.

At the optimum of min ½‖r(θ)‖² with m residuals and n parameters, the
Gauss–Newton covariance is

    Cov(θ) ≈ s²·(JᵀJ)⁻¹,    s² = ‖r‖²/(m − n)

which assumes white residuals. When neighbouring residuals are correlated
(model error, filtered sensors) the effective number of independent samples
is smaller; :func:`residual_correlation_factor` estimates the inflation of
the variance from the residuals' autocorrelation (the long-run variance of
a stationary series over its variance, Bartlett window) and the covariance
is multiplied by it.

(JᵀJ)⁻¹ is formed from the SVD of J, J = U·S·Vᵀ: (JᵀJ)⁻¹ = V·S⁻²·Vᵀ. A
singular value that is tiny relative to the largest one is a direction of
parameter space the data do not determine.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# A parameter is reported as not identifiable when its relative standard error
# exceeds this, or when it is this correlated with another one.
MAX_RELATIVE_STANDARD_ERROR = 0.5
MAX_ABS_CORRELATION = 0.98
# Condition number of J beyond which (JᵀJ)⁻¹ is numerically meaningless.
MAX_CONDITION = 1e8


@dataclass
class ParameterEstimate:
    """Fitted parameters with their covariance and what the data could not determine."""

    names: tuple
    start: np.ndarray
    values: np.ndarray
    covariance: np.ndarray
    residual_rms: float
    n_residuals: int
    variance_inflation: float = 1.0
    warnings: list = field(default_factory=list)

    @property
    def standard_errors(self) -> np.ndarray:
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    @property
    def correlation(self) -> np.ndarray:
        se = self.standard_errors
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = self.covariance / np.outer(se, se)
        return np.where(np.isfinite(corr), corr, 0.0)

    def value(self, name: str) -> float:
        return float(self.values[self.names.index(name)])

    def standard_error(self, name: str) -> float:
        return float(self.standard_errors[self.names.index(name)])

    def table(self, scale=None) -> str:
        """Plain-text table: parameter, start, estimate, standard error."""
        scale = scale or {}
        lines = [f"{'parameter':<16} {'start':>12} {'estimate':>12} {'std error':>12}"]
        for i, name in enumerate(self.names):
            unit_scale, label = scale.get(name, (1.0, name))
            lines.append(f"{label:<16} {self.start[i] * unit_scale:12.5g} "
                         f"{self.values[i] * unit_scale:12.5g} "
                         f"{self.standard_errors[i] * unit_scale:12.4g}")
        return "\n".join(lines)


def residual_correlation_factor(residual_series) -> float:
    """Variance inflation 1 + 2·Σ_k (1 − k/L)·ρ_k for correlated residuals (≥ 1).

    ``residual_series`` is a list of 1-D arrays, each a time series of one
    residual channel. ρ_k is the autocorrelation at lag k, summed with a
    Bartlett window up to L = ⌈√N⌉·4 lags; the factor of the channels is
    averaged with their lengths as weights. 1 for white residuals.
    """
    total, weight = 0.0, 0
    for series in residual_series:
        r = np.asarray(series, dtype=float)
        r = r - r.mean()
        n = len(r)
        if n < 8 or not np.any(r):
            continue
        lags = min(n - 1, 4 * int(math.ceil(math.sqrt(n))))
        spectrum = np.fft.rfft(r, 2 * n)
        acov = np.fft.irfft(spectrum * np.conj(spectrum))[:lags + 1]
        rho = acov[1:] / acov[0]
        bartlett = 1.0 - np.arange(1, lags + 1) / (lags + 1)
        total += n * (1.0 + 2.0 * float(np.sum(bartlett * rho)))
        weight += n
    return max(1.0, total / weight) if weight else 1.0


def estimate_from_jacobian(names, start, values, jacobian, residuals,
                           variance_inflation: float = 1.0, checked=None) -> ParameterEstimate:
    """:class:`ParameterEstimate` with Cov = inflation·s²·(JᵀJ)⁻¹ and identifiability warnings.

    ``checked`` names the parameters whose relative standard error is checked
    (those with a nonzero physical value; default all); singular directions
    and high correlations are reported for all.
    """
    jacobian = np.asarray(jacobian, dtype=float)
    residuals = np.asarray(residuals, dtype=float)
    m, n = jacobian.shape
    dof = max(m - n, 1)
    s2 = float(residuals @ residuals) / dof
    _, singular, vt = np.linalg.svd(jacobian, full_matrices=False)
    warnings = []
    largest = singular[0] if singular.size else 0.0
    tiny = singular <= largest / MAX_CONDITION
    with np.errstate(divide="ignore"):
        inverse_sq = np.where(tiny, np.inf, 1.0 / np.square(singular))
    finite = np.where(np.isfinite(inverse_sq), inverse_sq, 0.0)
    covariance = variance_inflation * s2 * (vt.T * finite) @ vt
    for j in np.flatnonzero(tiny):
        involved = [names[i] for i in np.flatnonzero(np.abs(vt[j]) > 0.3)]
        warnings.append("not identifiable from these data: the Jacobian is singular along "
                        + " + ".join(involved))
        for i in np.flatnonzero(np.abs(vt[j]) > 0.3):
            covariance[i, i] = np.inf
    estimate = ParameterEstimate(tuple(names), np.asarray(start, float), np.asarray(values, float),
                                 covariance, math.sqrt(float(residuals @ residuals) / m), m,
                                 variance_inflation, warnings)
    se = estimate.standard_errors
    corr = estimate.correlation
    for i, name in enumerate(names):
        value = abs(values[i])
        relative = checked is None or name in checked
        if (relative and np.isfinite(se[i]) and value > 0.0
                and se[i] > MAX_RELATIVE_STANDARD_ERROR * value):
            warnings.append(f"{name}: poorly identifiable from these data (standard error "
                            f"{se[i]:.3g} is {se[i] / value:.0%} of the estimate)")
        for k in range(i + 1, len(names)):
            if abs(corr[i, k]) > MAX_ABS_CORRELATION:
                warnings.append(f"{name} and {names[k]}: correlated {corr[i, k]:+.3f}, the data "
                                "determine a combination of them, not each")
    return estimate


__all__ = ["MAX_ABS_CORRELATION", "MAX_CONDITION", "MAX_RELATIVE_STANDARD_ERROR",
           "ParameterEstimate", "estimate_from_jacobian", "residual_correlation_factor"]
