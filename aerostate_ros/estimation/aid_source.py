"""
Aid sources: every measurement the estimator gates, one gate and one typed status each.

An aid source is one stream the estimator checks before it uses it: the
air-data airspeed, α and β, the density 2q̄/V² the dynamic pressure implies,
the gyro, the accelerometer, the control surfaces and each fused
coefficient. As in PX4 EKF2 (its ``estimator_aid_source`` status), every one
goes through the same :class:`InnovationGate`,

    test ratio = y²/(gate²·S)

with y the innovation and S its variance: a sample with test ratio ≤ 1 is
fused, one above 1 rejected and counted. A run of rejections that lasts
``rejection_timeout_s`` is a sustained shift: the measurement is taken as
right and its handler starts again from it (how depends on the source, see
:mod:`aerostate_ros.estimation.aid_sources`). Each source keeps what happened
in an :class:`AidSourceStatus`, which ``/diagnostics`` renders as it is.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import math


def innovation_test_ratio(innovation: float, variance: float, gate: float) -> float:
    """Return innovation²/(gate²·S): above 1 the sample is rejected (NaN for no sample)."""
    return innovation * innovation / (gate * gate * variance)


@dataclass(slots=True)
class AidSourceStatus:
    """
    What one aid source's gate saw: its last test and its counts since the start.

    ``innovation``, ``innovation_variance`` and ``test_ratio`` are those of
    the last sample tested (NaN before any; for a vector source, gated per
    component, those of the component with the largest test ratio);
    ``fused``/``rejected`` say how it went (both False when the last sample
    was not tested). ``time_last_fuse`` is the stamp of the last fused
    sample (s, NaN before any), ``fused_count``, ``rejected_count`` and
    ``shifts_accepted`` the counts of samples fused, rejected and of
    sustained shifts accepted. The shift state: ``rejected_since``, the
    stamp that began the current run of rejections (inf when the last
    sample was fused or the run was ended by a restart).
    """

    name: str
    innovation: float = math.nan
    innovation_variance: float = math.nan
    test_ratio: float = math.nan
    fused: bool = False
    rejected: bool = False
    time_last_fuse: float = math.nan
    fused_count: int = 0
    rejected_count: int = 0
    shifts_accepted: int = 0
    rejected_since: float = math.inf

    @property
    def rejecting(self) -> bool:
        """Return whether a run of rejections is under way (a shift may be coming)."""
        return self.rejected_since < math.inf

    def copy(self) -> 'AidSourceStatus':
        return replace(self)


class InnovationGate:
    """
    The one gate of every aid source: test ratio, counts and the sustained-shift rule.

    ``gate`` in sigmas, ``timeout_s`` the length of a run of rejections that
    makes a sustained shift.
    """

    def __init__(self, gate: float, timeout_s: float):
        self.configure(gate, timeout_s)

    def configure(self, gate: float, timeout_s: float) -> None:
        self.gate = gate
        self.timeout_s = timeout_s

    def ratio(self, innovation: float, variance: float) -> float:
        return innovation_test_ratio(innovation, variance, self.gate)

    def check(self, status: AidSourceStatus, t: float, innovation: float,
              variance: float) -> bool:
        """Test one sample at stamp ``t``, record it in ``status``; True to fuse it."""
        ratio = innovation_test_ratio(innovation, variance, self.gate)
        self.record(status, t, innovation, variance, ratio, ratio <= 1.0)
        return ratio <= 1.0

    @staticmethod
    def record(status: AidSourceStatus, t: float, innovation: float, variance: float,
               ratio: float, fused: bool) -> None:
        """Record a sample tested elsewhere (a filter's vector update) with the same ratio."""
        status.innovation = innovation
        status.innovation_variance = variance
        status.test_ratio = ratio
        status.fused = fused
        status.rejected = not fused
        if fused:
            status.fused_count += 1
            status.time_last_fuse = t
            status.rejected_since = math.inf
        else:
            status.rejected_count += 1
            if t < status.rejected_since:
                status.rejected_since = t

    @staticmethod
    def record_untested(status: AidSourceStatus, t: float) -> None:
        """Record a sample used without a test (nothing to test it against: after a restart)."""
        status.fused, status.rejected = True, False
        status.fused_count += 1
        status.time_last_fuse = t
        status.rejected_since = math.inf

    @staticmethod
    def record_shift(status: AidSourceStatus, innovation: float, variance: float,
                     ratio: float) -> None:
        """Record a sample rejected by its test but taken as a new level (a shift)."""
        status.innovation = innovation
        status.innovation_variance = variance
        status.test_ratio = ratio
        status.fused = status.rejected = False
        status.shifts_accepted += 1

    def sustained(self, status: AidSourceStatus, t: float) -> bool:
        """Return whether ``status``'s run of rejections has lasted ``timeout_s`` at ``t``."""
        return t - status.rejected_since >= self.timeout_s

    @staticmethod
    def accept_shift(status: AidSourceStatus) -> None:
        """Count a sustained shift taken as real; the run of rejections ends."""
        status.shifts_accepted += 1
        status.rejected_since = math.inf

    @staticmethod
    def end_run(status: AidSourceStatus) -> None:
        """End a run of rejections without a shift (nothing measured, or a restart)."""
        status.rejected_since = math.inf


@dataclass(slots=True)
class InputCounts:
    """Counts of one input: records used, invalid ones dropped, IMU steps it was stale at."""

    records: int = 0
    invalid: int = 0
    stale_steps: int = 0

    def copy(self) -> 'InputCounts':
        return replace(self)


# Why an IMU step only predicted (its coefficients not fused).
PREDICT_ONLY_REASONS = ('stale_air_data', 'low_dynamic_pressure', 'no_measurement')


@dataclass(slots=True)
class PredictOnlyCounts:
    """
    IMU steps that only predicted, per reason (:data:`PREDICT_ONLY_REASONS`).

    ``latest``: the reason of the latest IMU step, ``''`` when it fused: a
    condition that lasts is in force until a step fuses again, whether or not
    a step fell in a reporting period.
    """

    stale_air_data: int = 0
    low_dynamic_pressure: int = 0
    no_measurement: int = 0
    latest: str = ''

    @property
    def total(self) -> int:
        return self.stale_air_data + self.low_dynamic_pressure + self.no_measurement

    def by_reason(self) -> dict:
        """Return reason → steps, in :data:`PREDICT_ONLY_REASONS` order."""
        return {reason: getattr(self, reason) for reason in PREDICT_ONLY_REASONS}

    def copy(self) -> 'PredictOnlyCounts':
        return replace(self)


@dataclass(slots=True)
class DensitySourceCounts:
    """
    Estimates per source of the density of q̄ = ½ρV².

    q̄ and V measured (``dynamic_pressure``), p/(R·T) measured
    (``static_pressure_temperature``), the setting (``density_kgpm3``).
    """

    dynamic_pressure: int = 0
    static_pressure_temperature: int = 0
    density_kgpm3: int = 0

    def by_source(self) -> dict:
        """Return source → estimates, in the order of the fields."""
        return {'dynamic_pressure': self.dynamic_pressure,
                'static_pressure_temperature': self.static_pressure_temperature,
                'density_kgpm3': self.density_kgpm3}

    def copy(self) -> 'DensitySourceCounts':
        return replace(self)


@dataclass(slots=True)
class EstimatorHealth:
    """
    The estimator's health: one record per input and per aid source, and its own counters.

    ``inputs``: input name → :class:`InputCounts`; ``aid_sources``: aid
    source name → :class:`AidSourceStatus`; ``dropped_out_of_order``:
    records older than the last one; ``estimates``: IMU steps that gave an
    estimate; ``predict_only``: those that only predicted, per reason;
    ``low_dynamic_pressure_samples``: air-data samples below
    ``min_dynamic_pressure_pa``; ``density_source``: estimates per source of
    the density; ``without_thrust``: estimates whose coefficients were
    measured without a thrust input (C_X not measured, C_m with the thrust
    moment in it); ``clamped_alpha``/``clamped_beta``: steps
    with α or β clamped to the model's range; ``divergences`` and
    ``last_divergence`` (its stamp and reason); ``resets`` of the whole
    estimator; ``reinitialisations`` of the flow-state filter (divergence, a
    sustained shift, a jump of the time line); ``initialized``: whether the
    filter has started.
    """

    inputs: dict
    aid_sources: dict
    predict_only: PredictOnlyCounts = field(default_factory=PredictOnlyCounts)
    dropped_out_of_order: int = 0
    estimates: int = 0
    low_dynamic_pressure_samples: int = 0
    density_source: DensitySourceCounts = field(default_factory=DensitySourceCounts)
    without_thrust: int = 0
    clamped_alpha: int = 0
    clamped_beta: int = 0
    divergences: int = 0
    last_divergence: str = ''
    resets: int = 0
    reinitialisations: int = 0
    initialized: bool = False

    @classmethod
    def new(cls, input_names, aid_source_names) -> 'EstimatorHealth':
        return cls(inputs={name: InputCounts() for name in input_names},
                   aid_sources={name: AidSourceStatus(name) for name in aid_source_names})

    @property
    def shifts_accepted(self) -> int:
        """Return the sustained shifts accepted over every aid source."""
        return sum(s.shifts_accepted for s in self.aid_sources.values())

    def copy(self) -> 'EstimatorHealth':
        """Return a snapshot that later steps do not change."""
        return replace(self, inputs={k: v.copy() for k, v in self.inputs.items()},
                       aid_sources={k: v.copy() for k, v in self.aid_sources.items()},
                       predict_only=self.predict_only.copy(),
                       density_source=self.density_source.copy())


__all__ = ['AidSourceStatus', 'DensitySourceCounts', 'EstimatorHealth', 'InnovationGate',
           'InputCounts', 'PREDICT_ONLY_REASONS', 'PredictOnlyCounts', 'innovation_test_ratio']
