"""
Standard errors, correlations and identifiability from a least-squares Jacobian.

At the optimum of min ½‖r(θ)‖² with m residuals and n parameters, the
Gauss–Newton covariance for white residuals is

    Cov(θ) ≈ s²·(JᵀJ)⁻¹,    s² = ‖r‖²/(m − n).

Residuals that are correlated in time (filtered sensors, noisy model
inputs) or whose variance changes along a record make that too narrow or
too wide. Given the records the residuals come from (``series``: per record,
the residual rows of each time step), the covariance is the
heteroscedasticity- and autocorrelation-consistent sandwich of Newey & West
(1987, Econometrica 55:703), with the score g_t = Σ_c J_tcᵀ·r_tc of time
step t summed over the record's channels (so that errors shared by the
channels at one instant count once), Bartlett weights over L lags (the
Newey–West 1994 rule of thumb, :func:`newey_west_lags`), and the records
independent:

    Cov(θ) = m/(m − n) · (JᵀJ)⁻¹ · M · (JᵀJ)⁻¹,
    M = Σ_records [Γ_0 + Σ_{l=1..L} (1 − l/(L+1))·(Γ_l + Γ_lᵀ)],   Γ_l = Σ_t g_(t+l)·g_tᵀ.

(JᵀJ)⁻¹ is formed from the SVD of J, J = U·S·Vᵀ: (JᵀJ)⁻¹ = V·S⁻²·Vᵀ. A
singular value that is tiny relative to the largest one is a direction of
parameter space the data do not determine.
"""  # noqa: A005 (identification.statistics; only reachable as a submodule)

from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np

# A parameter is reported as not identifiable when its standard error exceeds
# this fraction of its start or estimate, or when it is this correlated with another.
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
    variance_inflation: np.ndarray = None   # per parameter, sandwich over white-noise variance
    warnings: list = field(default_factory=list)

    @property
    def standard_errors(self) -> np.ndarray:
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    @property
    def correlation(self) -> np.ndarray:
        se = self.standard_errors
        with np.errstate(invalid='ignore', divide='ignore'):
            corr = self.covariance / np.outer(se, se)
        return np.where(np.isfinite(corr), corr, 0.0)

    def value(self, name: str) -> float:
        return float(self.values[self.names.index(name)])

    def standard_error(self, name: str) -> float:
        return float(self.standard_errors[self.names.index(name)])

    def table(self, scale=None) -> str:
        """Plain-text table: parameter, start, estimate, standard error."""
        scale = scale or {}
        rows = [(scale.get(name, (1.0, name)), i) for i, name in enumerate(self.names)]
        width = max([16] + [len(label) for (_, label), _ in rows])
        lines = [f"{'parameter':<{width}} {'start':>12} {'estimate':>12} {'std error':>12}"]
        for (unit_scale, label), i in rows:
            lines.append(f'{label:<{width}} {self.start[i] * unit_scale:12.5g} '
                         f'{self.values[i] * unit_scale:12.5g} '
                         f'{self.standard_errors[i] * unit_scale:12.4g}')
        return '\n'.join(lines)


def newey_west_lags(samples: int) -> int:
    """
    Bartlett truncation lag L = ⌊4·(T/100)^(2/9)⌋ for a record of T samples.

    The rule of thumb of Newey & West (1994, Rev. Econ. Stud. 61:631) for
    the Bartlett kernel: long enough for short-range correlation, short
    enough that the estimated covariances stay stable.
    """
    return int(math.floor(4.0 * (samples / 100.0) ** (2.0 / 9.0)))


def newey_west_meat(scores, series) -> np.ndarray:
    """
    M = Σ_records [Γ_0 + Σ_{l=1..L} (1 − l/(L+1))·(Γ_l + Γ_lᵀ)] of the module docstring.

    ``scores`` (m, n) are the rows' contributions to the gradient, Σ rows = Jᵀr;
    ``series`` is a list of integer arrays, one per independent record, of
    shape (T, C): the rows of time step t and channel c. L is
    :func:`newey_west_lags` of each record's T.
    """
    n = scores.shape[1]
    meat = np.zeros((n, n))
    for rows in series:
        g = scores[np.asarray(rows)].sum(axis=1)           # (T, n)
        lags = newey_west_lags(len(g))
        meat += g.T @ g
        for lag in range(1, min(lags, len(g) - 1) + 1):
            gamma = g[lag:].T @ g[:-lag]
            meat += (1.0 - lag / (lags + 1.0)) * (gamma + gamma.T)
    return meat


def estimate_from_jacobian(names, start, values, jacobian, residuals, series=None, scores=None,
                           checked=None, correlated=None) -> ParameterEstimate:
    """
    :class:`ParameterEstimate` with its covariance (module docstring) and warnings.

    Without ``series`` the residuals are taken as white, Cov = s²·(JᵀJ)⁻¹;
    with it, the Newey–West sandwich (:func:`newey_west_meat`) of ``scores``,
    by default the rows of J·r (g_tc = J_tcᵀ·r_tc). ``checked`` names
    the parameters whose relative standard error is checked (those with a
    nonzero physical value; default all), ``correlated`` those of which a
    pair that is nearly collinear is reported (default all); singular
    directions are reported for all.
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
    with np.errstate(divide='ignore'):
        inverse_sq = np.where(tiny, np.inf, 1.0 / np.square(singular))
    finite = np.where(np.isfinite(inverse_sq), inverse_sq, 0.0)
    bread = (vt.T * finite) @ vt
    white = s2 * bread
    if series is None:
        covariance = white
    else:
        meat = newey_west_meat(jacobian * residuals[:, None] if scores is None else scores,
                               series)
        covariance = (m / dof) * bread @ meat @ bread
    with np.errstate(invalid='ignore', divide='ignore'):
        inflation = np.where(np.diag(white) > 0.0, np.diag(covariance) / np.diag(white), 1.0)
    for j in np.flatnonzero(tiny):
        involved = [names[i] for i in np.flatnonzero(np.abs(vt[j]) > 0.3)]
        warnings.append('not identifiable from these data: the Jacobian is singular along '
                        + ' + '.join(involved))
        for i in np.flatnonzero(np.abs(vt[j]) > 0.3):
            covariance[i, i] = np.inf
    estimate = ParameterEstimate(tuple(names), np.asarray(start, float), np.asarray(values, float),
                                 covariance, math.sqrt(float(residuals @ residuals) / m), m,
                                 inflation, warnings)
    se = estimate.standard_errors
    corr = estimate.correlation
    start = np.asarray(start, dtype=float)
    for i, name in enumerate(names):
        # against the smaller of start and estimate: an estimate that ran off
        # to several times its start on noise has a small relative error
        magnitudes = [m for m in (abs(values[i]), abs(start[i])) if m > 0.0]
        relative = (checked is None or name in checked) and magnitudes
        limit = MAX_RELATIVE_STANDARD_ERROR * min(magnitudes) if relative else np.inf
        if np.isfinite(se[i]) and se[i] > limit:
            warnings.append(f'{name}: poorly identifiable from these data (standard error '
                            f'{se[i]:.3g}, start {start[i]:.4g}, estimate {values[i]:.4g})')
        for k in range(i + 1, len(names)):
            pair_checked = correlated is None or name in correlated or names[k] in correlated
            if pair_checked and abs(corr[i, k]) > MAX_ABS_CORRELATION:
                warnings.append(f'{name} and {names[k]}: correlated {corr[i, k]:+.3f}, the data '
                                'determine a combination of them, not each')
    return estimate


__all__ = ['MAX_ABS_CORRELATION', 'MAX_CONDITION', 'MAX_RELATIVE_STANDARD_ERROR',
           'ParameterEstimate', 'estimate_from_jacobian', 'newey_west_lags', 'newey_west_meat']
