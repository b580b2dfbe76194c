"""
The registry of synthesis presets (flight and wind tunnel) and :func:`synthesize`.

A preset names a truth simulation with fixed parameters, its default
configuration file and duration, and its instrumentation. A run is
determined by (preset, seed, duration, configuration): :func:`synthesize`
returns its truth, its sensor streams and the metadata a bag records, and
running it again with the same four gives the same messages.

Flight presets are those of :data:`aerostate_ros.sim.flight.FLIGHT_PRESETS`
(JSBSim, flown by a scripted pilot); the wind-tunnel presets are defined
here with the rigs of :mod:`aerostate_ros.sim.tunnel`.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
import hashlib
import math
from pathlib import Path
from typing import Callable

from aerostate_ros import __version__
from aerostate_ros.bag.start_time import START_TIME_KEY
from aerostate_ros.config_files import display_path, resolve_config
from aerostate_ros.errors import AerostateError
from aerostate_ros.model.config import build_model, read_yaml
from aerostate_ros.sim import tunnel
from aerostate_ros.sim.flight import FLIGHT_PRESETS, simulate_flight
from aerostate_ros.sim.model_error import ModelError, truth_model, truth_tables
from aerostate_ros.sim.sensors import (
    FLIGHT_SENSORS,
    SensorSpec,
    SensorStreams,
    synthesize_sensors,
    TUNNEL_SENSORS,
)
from aerostate_ros.sim.truth import TruthHistory
import yaml

KINDS = ('flight', 'tunnel')


@dataclass(frozen=True)
class Preset:
    """
    One named run: ``truth(config, source, duration, seed, progress) -> TruthHistory``.

    ``parameters`` is the dataclass the run is built from (a rig, a motion or
    the flight maneuver); its fields are recorded in the bag's metadata.
    ``model_error`` (flight presets only) is the
    :class:`~aerostate_ros.sim.model_error.ModelError` its truth flies with,
    None for a truth that is the configuration's model.
    """

    name: str
    kind: str
    description: str
    default_duration_s: float
    default_config: str
    sensors: SensorSpec
    truth: Callable
    parameters: object
    model_error: ModelError | None = None


# --- wind-tunnel presets ------------------------------------------------------

_DEG = math.pi / 180.0


@dataclass(frozen=True)
class PitchOscillation:
    """α = α1 + αs·sin ωt at ω = k·V/c (Fig. 4)."""

    mean_alpha: float
    amplitude: float
    reduced_frequency: float

    def truth(self, config, source, duration, seed, progress):
        model, airspeed = _tunnel_model(config, source)
        return tunnel.forced_pitch_oscillation(model, self.mean_alpha, self.amplitude,
                                               self.reduced_frequency, duration, airspeed)


@dataclass(frozen=True)
class RollOscillation:
    """Rolling sting at incidence σ, φ = φs·sin ωt at ω = k·V/b (Fig. 5)."""

    incidence: float
    roll_amplitude: float
    reduced_frequency: float

    def truth(self, config, source, duration, seed, progress):
        model, airspeed = _tunnel_model(config, source)
        span = getattr(model, 'span_m', None)
        if span is None:
            raise AerostateError(f'{source}: a roll oscillation needs a delta wing with a '
                                 'roll block (reference.span_m, roll:)')
        return tunnel.forced_roll_oscillation(model, self.incidence, self.roll_amplitude,
                                              self.reduced_frequency, duration, airspeed, span)


def _tunnel_model(config: dict, source: str):
    """Return the model and its ``tunnel.airspeed_mps``."""
    model = build_model(config, source=source)
    if model.tunnel_airspeed_mps is None:
        raise AerostateError(f'{source}: tunnel.airspeed_mps: needed for a wind-tunnel run')
    return model, model.tunnel_airspeed_mps


def _airfoil_ramps(config, source, duration, seed, progress):
    model, airspeed = _tunnel_model(config, source)
    return tunnel.airfoil_ramps(model, AIRFOIL_RAMPS, duration, airspeed)


def _free_pitch(config, source, duration, seed, progress):
    model = FREE_PITCH_RIG.scaled_model(config, source)
    return tunnel.free_pitch_release(model, FREE_PITCH_RIG, duration)


FREE_PITCH_RIG = tunnel.FreePitchRig(
    scale=1.0 / 15.0, airspeed=40.0, pitch_inertia=0.03, trim_alpha=35.0 * _DEG,
    hold_alpha=5.0 * _DEG, release_s=0.5)
AIRFOIL_RAMPS = tunnel.RampProgram(
    alpha_low=0.0, alpha_high=30.0 * _DEG, reduced_rates=(0.005, 0.01, 0.02, 0.04),
    hold_s=0.5, corner_s=0.05)
# Mean α in the breakdown range of x0(α) (Fig. 3); durations give 3 cycles at the
# lowest frequency and 10 or more at the others (default configuration).
DELTA_PITCH_OSCILLATIONS = {
    f'tunnel_delta_pitch_k{round(k * 1000):03d}': (PitchOscillation(30.0 * _DEG, 5.0 * _DEG, k),
                                                   duration)
    for k, duration in ((0.015, 25.0), (0.144, 9.0), (0.306, 8.0))}
DELTA_ROLL_OSCILLATIONS = {
    f'tunnel_delta_roll_k{round(k * 1000):03d}': (RollOscillation(30.0 * _DEG, 10.0 * _DEG, k),
                                                  duration)
    for k, duration in ((0.030, 8.0), (0.061, 6.0), (0.122, 4.0))}


def _tunnel_presets():
    presets = [
        Preset('tunnel_free_pitch', 'tunnel',
               'Fig. 6: 1:15 generic fighter on a cardan joint at 40 m/s, held at alpha 5 deg, '
               'released at 0.5 s to the 35 deg trim of its fixed elevator',
               5.0, 'generic_fighter.yaml', TUNNEL_SENSORS, _free_pitch, FREE_PITCH_RIG),
        Preset('tunnel_airfoil_ramps', 'tunnel',
               'Fig. 2: NACA 0015 ramps 0 -> 30 -> 0 deg at alpha_dot c/V = 0.005, 0.01, '
               '0.02, 0.04',
               20.0, 'naca0015.yaml', TUNNEL_SENSORS, _airfoil_ramps, AIRFOIL_RAMPS),
    ]
    for name, (motion, duration) in DELTA_PITCH_OSCILLATIONS.items():
        presets.append(Preset(
            name, 'tunnel',
            f'Fig. 4: A = 1.5 delta wing, forced pitch oscillation alpha = 30 +/- 5 deg at '
            f'omega = {motion.reduced_frequency} V/c', duration, 'delta_wing_a15_wind.yaml',
            TUNNEL_SENSORS, motion.truth, motion))
    for name, (motion, duration) in DELTA_ROLL_OSCILLATIONS.items():
        presets.append(Preset(
            name, 'tunnel',
            f'Fig. 5: A = 1.5 delta wing on a rolling sting at 30 deg, phi = +/- 10 deg '
            f'at omega = {motion.reduced_frequency} V/b', duration, 'delta_wing_a15_wind.yaml',
            TUNNEL_SENSORS, motion.truth, motion))
    return presets


# --- flight presets ------------------------------------------------------------

FLIGHT_CONFIG = 'generic_fighter.yaml'


def _flight(name: str):
    def truth(config, source, duration, seed, progress, model_error=None):
        return TruthHistory.from_flight(simulate_flight(
            name, duration=duration, seed=seed, config_path=source, progress=progress,
            model_error=model_error))
    return truth


# The model-error presets: (suffix, what differs, specification), flown on the maneuvers named.
MODEL_ERRORS = {
    'env10': ('static envelopes C_Z1, C_Z2, C_m1, C_m2 off by a smooth alpha-dependent +/-10 %',
              'envelopes=0.1'),
    'env20': ('static envelopes C_Z1, C_Z2, C_m1, C_m2 off by a smooth alpha-dependent +/-20 %',
              'envelopes=0.2'),
    'tau_reattach': ('tau1 +30 %, tau2 -30 %, reattachment twice as slow as separation',
                     'tau1=1.3,tau2=0.7,reattach=2'),
    'x0_skew': ('static separation x0 of another shape: a Richards curve (nu = 3) through '
                'the same alpha*', 'x0_skew=3'),
    'buffet': ('buffet: band-limited C_Z, C_m, C_l loads growing with separation, C_Z '
               'standard deviation 0.05 at x = 0', 'buffet=0.05'),
}
MODEL_ERROR_MANEUVERS = {
    'pitch_up_60': ('env10', 'env20', 'tau_reattach', 'x0_skew', 'buffet'),
    'pitch_up_90': ('env10', 'env20', 'tau_reattach', 'x0_skew', 'buffet'),
    'stall_sweep': ('env10', 'env20', 'tau_reattach', 'buffet'),
}


def _flight_presets():
    return [Preset(p.name, 'flight', p.description, p.default_duration_s, FLIGHT_CONFIG,
                   FLIGHT_SENSORS, _flight(p.name), p)
            for p in FLIGHT_PRESETS.values()]


def _model_error_presets():
    presets = []
    for maneuver, suffixes in MODEL_ERROR_MANEUVERS.items():
        p = FLIGHT_PRESETS[maneuver]
        for suffix in suffixes:
            what, spec = MODEL_ERRORS[suffix]
            presets.append(Preset(
                f'{maneuver}_{suffix}', 'flight', f'{maneuver} with a model error: {what}',
                p.default_duration_s, FLIGHT_CONFIG, FLIGHT_SENSORS, _flight(p.name), p,
                ModelError.parse(spec)))
    return presets


def _registry() -> dict:
    return {p.name: p for p in _flight_presets() + _tunnel_presets() + _model_error_presets()}


PRESETS = _registry()


def get_preset(name: str) -> Preset:
    if name not in PRESETS:
        raise AerostateError(f'unknown preset {name!r}; `aerostate synth --list` lists '
                             f'{len(PRESETS)} presets')
    return PRESETS[name]


# --- synthesis ---------------------------------------------------------------

@dataclass
class Synthesis:
    """One synthesized run: its truth, sensor streams and bag metadata."""

    preset: Preset
    seed: int
    duration: float
    config_path: Path
    truth: TruthHistory
    streams: SensorStreams
    metadata: dict
    start_time_s: int = 0

    def messages(self):
        """Return (stamp_ns, topic, ROS message), in stamp order, t = 0 at ``start_time_s``."""
        return self.streams.messages(start_time_s=self.start_time_s)


# The longest run synthesized: every message is held in memory until the bag is written
# (about 1 kB each, some 800 a second of flight).
MAX_DURATION_S = 900.0
# What the simulation's t = 0 is stamped, in seconds since the Unix epoch: 2025-01-01T00:00:00Z.
# A recorder stamps messages with the time of day; a stamp near 0 (1970) is "unset" to tf2 and
# message_filters, and a /clock of 0 is "no time yet" to a node with use_sim_time.
DEFAULT_START_TIME_S = 1_735_689_600
# The last second a builtin_interfaces/Time (int32 sec) holds.
_LAST_STAMP_S = 2 ** 31 - 1


def synthesize(name: str, seed: int = 0, duration: float | None = None, config=None,
               progress=None, model_error: str | None = None,
               sensors: dict | None = None,
               start_time_s: int = DEFAULT_START_TIME_S) -> Synthesis:
    """
    Run preset ``name``: truth simulation, then the sensors, seeded by ``seed``.

    ``config`` is a configuration file (default: the preset's); its optional
    ``sensors:`` section overrides the preset's instrumentation
    (:meth:`SensorSpec.with_mapping`), and ``sensors`` (the same YAML keys)
    overrides both. ``progress(fraction)`` follows the truth simulation.
    ``model_error`` is a
    :meth:`~aerostate_ros.sim.model_error.ModelError.parse` specification
    that replaces the preset's model error (``'none'``: the exact model);
    the bag's metadata then holds the configuration the estimator is given
    (``config_yaml``) and what the truth does differently (``model_error``,
    ``model_error_truth``, :func:`model_error_metadata`). ``start_time_s``:
    the stamp of t = 0, whole seconds since the Unix epoch (metadata
    ``start_time_s``; 0 gives stamps from 0 s).
    """
    preset = get_preset(name)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise AerostateError(f'seed: must be a non-negative integer, got {seed!r}')
    duration = preset.default_duration_s if duration is None else float(duration)
    if not (math.isfinite(duration) and 0.0 < duration <= MAX_DURATION_S):
        raise AerostateError(f'duration: must be a number of seconds in (0, {MAX_DURATION_S:g}], '
                             f'got {duration!r}')
    if (isinstance(start_time_s, bool) or not isinstance(start_time_s, int)
            or not 0 <= start_time_s <= _LAST_STAMP_S - math.ceil(duration) - 1):
        raise AerostateError(f'start time: must be whole seconds since the Unix epoch in [0, '
                             f'{_LAST_STAMP_S - math.ceil(duration) - 1}] (a stamp holds int32 '
                             f'seconds), got {start_time_s!r}')
    path = resolve_config(preset.default_config if config is None else config)
    data = read_yaml(path)      # the size-limited loader first, then the bytes it checked
    text = path.read_bytes()
    spec = preset.sensors.with_mapping(data.get('sensors'), source=str(path)).with_mapping(
        sensors, source='sensor settings')
    error = preset.model_error
    if model_error is not None:
        error = None if model_error.strip() == 'none' else ModelError.parse(model_error)
    if error is not None and preset.kind != 'flight':
        raise AerostateError(f'--model-error: {preset.name} is a wind-tunnel preset; model '
                             'errors apply to flight presets')
    if error is None:
        truth = preset.truth(data, str(path), duration, seed, progress)
    else:
        error = error.with_seed(seed)
        truth = preset.truth(data, str(path), duration, seed, progress, model_error=error)
    streams = synthesize_sensors(truth, spec, seed, balance=preset.kind == 'tunnel')
    metadata = {
        'preset': preset.name,
        'kind': preset.kind,
        'description': preset.description,
        'seed': str(seed),
        'duration_s': repr(duration),
        'config': display_path(path),
        'config_sha256': hashlib.sha256(text).hexdigest(),
        'config_yaml': text.decode('utf-8'),
        'package_version': __version__,
        'sensor_spec': spec.to_yaml(),
        'sensor_errors': yaml.safe_dump(streams.errors.to_mapping(), sort_keys=False),
        'parameters': _parameters_yaml(preset.parameters),
        'frame_id': 'base_link_frd',
        START_TIME_KEY: str(start_time_s),
    }
    if error is not None:
        metadata.update(model_error_metadata(build_model(data, source=str(path)), error))
    return Synthesis(preset, seed, duration, path, truth, streams, metadata, start_time_s)


def model_error_metadata(nominal, error: ModelError) -> dict:
    """
    Return the metadata records of a run whose truth has ``error`` (its seed resolved).

    ``model_error``: the canonical specification (what regenerates the run);
    ``model_error_truth``: YAML of exactly what differs (the envelope error
    terms, the truth's τ1 for separation and reattachment and τ2, the x0
    form, the buffet) and the truth's envelopes sampled every degree.
    """
    truth = truth_model(nominal, error, rate_hz=400.0)
    described = dict(truth.description)
    described['truth_tables'] = truth_tables(truth.aircraft)
    return {'model_error': error.to_spec(),
            'model_error_truth': yaml.safe_dump(described, sort_keys=False)}


def _parameters_yaml(parameters) -> str:
    """Return the numeric fields of a preset's parameter dataclass (SI units, angles in rad)."""
    values = {}
    for f in fields(parameters):
        value = getattr(parameters, f.name)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            values[f.name] = float(value)
        elif isinstance(value, tuple) and all(isinstance(v, (int, float)) for v in value):
            values[f.name] = [float(v) for v in value]
    return yaml.safe_dump(values, sort_keys=False)


__all__ = ['DEFAULT_START_TIME_S', 'KINDS', 'MODEL_ERRORS', 'PRESETS', 'Preset', 'Synthesis',
           'get_preset', 'model_error_metadata', 'resolve_config', 'synthesize']
