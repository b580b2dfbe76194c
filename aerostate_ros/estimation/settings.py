"""
Estimator settings: one flat record, the node's ROS parameters, one source of truth.

The values live in ``config/estimator.yaml`` (under
``aerostate_estimator: ros__parameters:``, so the same file is the node's
``--params-file``); descriptions, units, ranges and whether a value may
change at run time live here, in each field's metadata, which the node
iterates over to declare its parameters. Angles at this edge are degrees
(keys end in ``_deg``); :class:`EstimatorSettings` converts on use.

The sensor figures (noise, boom position) are the estimator's own
configuration, not the simulator's: real aircraft data come with a data
sheet, not with a simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
import difflib
from functools import lru_cache
import math
from pathlib import Path

from aerostate_ros.config_files import config_directories, read_yaml, resolve_config
from aerostate_ros.errors import AerostateError
from aerostate_ros.yaml_files import short_repr

# How far the angular-acceleration fit may stretch its span beyond angular_accel_window_s to
# take the samples it needs: 0.12 s for the packaged 0.1 s at 25 Hz (stamps a hair apart from
# 0.04 s must not flip the verdict), 0.15 s at 20 Hz refused.
FIT_SPAN_STRETCH = 1.25

NODE_NAME = 'aerostate_estimator'
# The keys of a ROS parameter file that apply to the node: any node (the packaged file's, so
# that it applies under any namespace and node name), the node under any namespace, its name.
NODE_KEYS = ('/**', f'/**/{NODE_NAME}', NODE_NAME)
SETTINGS_FILE = 'estimator.yaml'
# The EKF only: why not filterpy's UKF, doc/design.md.
FILTER_KINDS = ('ekf',)
# How the estimator treats the static envelope tables (EstimatorSettings.table_corrections).
TABLE_CORRECTION_MODES = ('learn', 'consider', 'exact')
# The coefficients that depend on the aircraft model's flow states.
FUSIBLE_COEFFICIENTS = ('C_Z', 'C_m', 'C_l')


@dataclass(frozen=True)
class FlowStateNoise:
    """The process noise and initial 1-sigma of one flow state (``x``, ``C_l_vor``)."""

    process_noise: float        # white-noise intensity on its rate, 1/s
    initial_std: float          # 1-sigma at (re)initialisation


@dataclass(frozen=True)
class CoefficientNoise:
    """The measurement model of one fused coefficient (``C_Z``, ``C_m``, ``C_l``)."""

    model_std: float            # model and input error added to the sensor noise, 1-sigma
    bias_std: float             # 1-sigma of its bias at initialisation
    bias_random_walk: float     # random-walk density of the bias, 1/sqrt(s)


def _setting(description: str, unit: str = '', low=None, high=None, choices=None,
             runtime: bool = False):
    """Field metadata: what the node declares (description, range) and validation uses."""
    return field(metadata={'description': description, 'unit': unit, 'range': (low, high),
                           'choices': choices, 'runtime': runtime})


@dataclass(frozen=True)
class EstimatorSettings:
    """
    All estimator parameters (flat names = ROS parameter names).

    ``runtime`` settings (noise, gate, thresholds, timeouts) may change while
    the filter runs (:meth:`FlowStateEstimator.update_settings`); the others
    define its structure and need a new estimator.
    """

    model_config: str = _setting(
        "aircraft model configuration: absolute path, or a file name in the package's config/")
    filter: str = _setting(  # noqa: A003 (the ROS parameter name; shadows only in the class body)
        "flow-state filter: filterpy's ExtendedKalmanFilter (ekf)", choices=FILTER_KINDS)
    fused_coefficients: tuple = _setting(
        'measured coefficients fused by the flow-state filter', choices=FUSIBLE_COEFFICIENTS)

    x_process_noise: float = _setting(
        'flow state x: white-noise intensity on dx/dt, the floor (variance growth rate)', '1/s',
        0.0, 10.0, runtime=True)
    x_target_noise_deg: float = _setting(
        'x: white-noise density on the argument alpha - tau2*alpha_dot of x0 (Eq. 3)',
        'deg*sqrt(s)', 0.0, 100.0, runtime=True)
    x_rate_noise: float = _setting(
        'x: relative white-noise density on the relaxation rate 1/tau1 (Eq. 3); not applied '
        'with tau_online_std > 0, which estimates tau1', 'sqrt(s)',
        0.0, 100.0, runtime=True)
    C_l_vor_process_noise: float = _setting(
        'vortex rolling moment C_l_vor: white-noise intensity of Eq. 10', '1/s',
        0.0, 1.0, runtime=True)
    x_initial_std: float = _setting(
        'x: 1-sigma at (re)initialisation in steady flow (more is added in a manoeuvre)', '',
        1e-6, 1.0)
    C_l_vor_initial_std: float = _setting('C_l_vor: 1-sigma at (re)initialisation', '',
                                          1e-6, 1.0)
    C_Z_model_std: float = _setting(
        'C_Z measurement: model and input error added to the sensor noise, 1-sigma', '',
        0.0, 1.0, runtime=True)
    C_m_model_std: float = _setting(
        'C_m measurement: model and input error added to the sensor noise, 1-sigma', '',
        0.0, 1.0, runtime=True)
    C_l_model_std: float = _setting(
        'C_l measurement: model and input error added to the sensor noise, 1-sigma', '',
        0.0, 1.0, runtime=True)

    C_Z_bias_std: float = _setting(
        'C_Z measurement bias (vane and accelerometer biases): 1-sigma at initialisation', '',
        1e-6, 1.0)
    C_Z_bias_random_walk: float = _setting(
        'C_Z measurement bias: random-walk density', '1/sqrt(s)', 0.0, 1.0, runtime=True)
    C_m_bias_std: float = _setting(
        'C_m measurement bias: 1-sigma at initialisation', '', 1e-6, 1.0)
    C_m_bias_random_walk: float = _setting(
        'C_m measurement bias: random-walk density', '1/sqrt(s)', 0.0, 1.0, runtime=True)
    C_l_bias_std: float = _setting(
        'C_l measurement bias: 1-sigma at initialisation', '', 1e-6, 1.0)
    C_l_bias_random_walk: float = _setting(
        'C_l measurement bias: random-walk density', '1/sqrt(s)', 0.0, 1.0, runtime=True)

    table_corrections: str = _setting(
        'static envelopes C_Z1, C_Z2 (and C_m1, C_m2 when C_m is fused): learn, corrections '
        'estimated in flight on an alpha grid (states of the filter, starting at 0 with the '
        "tables' uncertainty); consider, the tables' uncertainty only, in the measurement "
        'noise; exact, the tables taken as exact', choices=TABLE_CORRECTION_MODES)
    table_correction_spacing_deg: float = _setting(
        'alpha spacing of the envelope corrections (hat functions between nodes)', 'deg',
        1.0, 90.0)
    C_Z1_table_std: float = _setting(
        'relative 1-sigma of the C_Z1 envelope table (x = 1) the model configuration gives',
        '', 0.0, 1.0)
    C_Z2_table_std: float = _setting(
        'relative 1-sigma of the C_Z2 envelope table (x = 0)', '', 0.0, 1.0)
    C_m1_table_std: float = _setting(
        'relative 1-sigma of the C_m1 envelope table (x = 1)', '', 0.0, 1.0)
    C_m2_table_std: float = _setting(
        'relative 1-sigma of the C_m2 envelope table (x = 0)', '', 0.0, 1.0)
    table_correction_random_walk: float = _setting(
        'envelope corrections: random-walk density as a fraction of their prior 1-sigma',
        '1/sqrt(s)', 0.0, 10.0, runtime=True)
    buffet_time_constant_s: float = _setting(
        'buffet: time constant of the buffet variance of each fused coefficient, estimated '
        'from the excess of its squared innovations over their predicted variance and added '
        'to its measurement noise; 0 turns it off', 's', 0.0, 100.0, runtime=True)
    buffet_correlation_s: float = _setting(
        'buffet: correlation time of the buffet loads (band-limited); their variance is '
        'fused as that of max(1, 2*this/dt) white samples', 's', 0.0, 10.0, runtime=True)
    tau_online_std: float = _setting(
        'online identification of the flow-state time constants: tau1 and tau2 are added to '
        "the filter's state (as ln tau) and start at the model configuration's values with "
        'this relative 1-sigma; 0 turns it off', '', 0.0, 2.0)
    tau_online_random_walk: float = _setting(
        'online identification: random-walk density of ln tau1 and ln tau2', '1/sqrt(s)',
        0.0, 1.0, runtime=True)
    smoother_process_noise_scale: float = _setting(
        'post-flight smoother: the flow-state filter runs again with the x process noise '
        '(x_process_noise and the variances of x_target_noise_deg and x_rate_noise) times '
        'this, then the Rauch-Tung-Striebel smoother goes back over that run; 1: over the '
        "online filter's own run (never more noise than online)", '', 1e-3, 1.0, runtime=True)

    # -- the instruments: topics, mounting, noise (data-sheet figures), expected rates -------
    imu_topic: str = _setting('IMU topic (sensor_msgs/msg/Imu); relative names resolve in '
                              "the node's namespace")
    air_data_topic: str = _setting(
        'air-data topic (geometry_msgs/msg/TwistWithCovarianceStamped: the air-relative '
        'velocity at the air-data head)')
    dynamic_pressure_topic: str = _setting(
        'dynamic-pressure topic (sensor_msgs/msg/FluidPressure), optional: without it the '
        'dynamic pressure is 1/2 density_kgpm3 V^2')
    controls_topic: str = _setting(
        'control-surface topic (sensor_msgs/msg/JointState), optional')
    thrust_topic: str = _setting(
        'thrust topic (geometry_msgs/msg/WrenchStamped: propulsion force and moment at the CG, '
        'body FRD, N and N m), optional: without it C_X and the thrust moment are not measured')
    static_pressure_topic: str = _setting(
        'static-pressure topic (sensor_msgs/msg/FluidPressure, Pa), optional: with the '
        'temperature topic and without a dynamic-pressure topic the density is p/(R T)')
    temperature_topic: str = _setting(
        'outside-air-temperature topic (sensor_msgs/msg/Temperature, deg C), optional: with '
        'the static-pressure topic the density is p/(R T)')
    imu_frame_id: str = _setting(
        "frame_id of IMU messages whose axes are the IMU's own (besides base_link and "
        'base_link_frd, always accepted); messages in any other frame are dropped and counted')
    imu_rotation_rpy_deg: tuple = _setting(
        'IMU mounting: roll, pitch, yaw (z-y-x) of the imu_frame_id axes in the body frame FRD '
        '(base_link_frd); [180, 0, 0]: the axes of base_link (FLU)', 'deg', -360.0, 360.0)
    imu_lever_arm_m: tuple = _setting(
        'IMU position from the CG, body FRD (x, y, z); the accelerometer then senses '
        'dw/dt x r + w x (w x r) more, which is taken out', 'm', -50.0, 50.0, runtime=True)
    air_data_frame_id: str = _setting(
        "frame_id of air-data messages in the air-data head's own axes (besides base_link and "
        'base_link_frd); messages in any other frame are dropped and counted')
    air_data_rotation_rpy_deg: tuple = _setting(
        'air-data head mounting: roll, pitch, yaw (z-y-x) of the air_data_frame_id axes in '
        'the body frame FRD; [180, 0, 0]: the axes of base_link (FLU)', 'deg', -360.0, 360.0)
    air_data_lever_arm_m: tuple = _setting(
        'air-data head (vanes, pitot) position from the CG, body FRD (x, y, z): it sees the '
        'velocity v + w x r', 'm', -50.0, 50.0, runtime=True)
    elevator_joint: str = _setting(
        'name of the elevator in the control-surface JointState (other joints are ignored)')
    aileron_joint: str = _setting('name of the aileron in the control-surface JointState')
    rudder_joint: str = _setting('name of the rudder in the control-surface JointState')
    accel_noise_mps2: float = _setting(
        'accelerometer white noise per sample, 1-sigma (data sheet)', 'm/s^2', 0.0, 10.0,
        runtime=True)
    gyro_noise_deg_s: float = _setting(
        'gyro white noise per sample, 1-sigma (data sheet)', 'deg/s', 0.0, 10.0, runtime=True)
    vane_noise_deg: float = _setting(
        'alpha and beta vane white noise, 1-sigma (data sheet)', 'deg', 0.001, 10.0,
        runtime=True)
    airspeed_noise_mps: float = _setting(
        'pitot airspeed white noise, 1-sigma (data sheet)', 'm/s', 0.001, 20.0, runtime=True)
    specific_force_process_noise_mps2: float = _setting(
        'air-data tracker: white-noise density of the specific-force error (accelerometer '
        'noise, turbulence): the velocity random walk per second, independent of the IMU rate',
        'm/s^2/sqrt(Hz)', 0.0, 50.0, runtime=True)
    gravity_random_walk_mps2: float = _setting(
        'air-data tracker: random walk of the body-axis gravity (and accelerometer-bias) '
        'estimate', 'm/s^2/sqrt(s)', 0.0, 50.0, runtime=True)
    angular_accel_window_s: float = _setting(
        'time span of the gyro samples in the causal Savitzky-Golay fit that gives the '
        'angular acceleration (the angular_accel_order + 2 samples it needs at the IMU rate may '
        f'span at most {FIT_SPAN_STRETCH:g} times it)',
        's', 0.001, 1.0)
    angular_accel_order: int = _setting(
        'polynomial order of that fit (2: no lag on locally quadratic rates)', '', 1, 4)
    density_kgpm3: float = _setting(
        'air density when neither a dynamic-pressure topic nor the static-pressure and '
        'temperature topics are received (a replay of such a bag needs it set in its '
        'parameter file; the node WARNs on /diagnostics while it uses it)', 'kg/m^3', 0.01,
        2.0, runtime=True)
    density_time_constant_s: float = _setting(
        'low-pass time constant of the density implied by dynamic pressure and airspeed', 's',
        0.0, 100.0, runtime=True)

    angular_accel_std_radps2: float = _setting(
        'IMU spike gate: 1-sigma of the angular acceleration between two IMU samples (a gyro '
        'axis changing faster is a spike)', 'rad/s^2', 0.1, 100000.0, runtime=True)
    jerk_std_mps3: float = _setting(
        'IMU spike gate: 1-sigma of the rate of change of the specific force between two IMU '
        'samples', 'm/s^3', 1.0, 1000000.0, runtime=True)
    surface_rate_std_deg_s: float = _setting(
        "control-surface spike gate: 1-sigma of a surface's rate between two samples", 'deg/s',
        0.1, 100000.0, runtime=True)
    gate: float = _setting(
        'innovation gate in sigmas: a measurement whose test ratio innovation^2/(gate^2 S) '
        'exceeds 1 is rejected', 'sigma', 1.0, 100.0, runtime=True)
    rejection_timeout_s: float = _setting(
        'a gated measurement rejected this long is a sustained shift and is accepted (WARN): '
        'the filter restarts with the bias widened, the air-data velocity or the density is '
        'reset to it', 's',
        0.01, 60.0, runtime=True)
    reorder_window_s: float = _setting(
        'records are held this long to be put in stamp order; older ones are dropped', 's',
        0.0, 1.0)
    air_data_timeout_s: float = _setting(
        'air_data older than this is stale: the filter predicts only', 's', 0.001, 60.0,
        runtime=True)
    dynamic_pressure_timeout_s: float = _setting(
        'air_data/dynamic_pressure older than this is stale: density_kgpm3 is used', 's',
        0.001, 60.0, runtime=True)
    static_pressure_timeout_s: float = _setting(
        'air_data/static_pressure older than this is stale: no density from p/(R T)', 's',
        0.001, 60.0, runtime=True)
    temperature_timeout_s: float = _setting(
        'air_data/temperature older than this is stale: no density from p/(R T)', 's',
        0.001, 60.0, runtime=True)
    imu_timeout_s: float = _setting(
        'imu older than this is stale', 's', 0.001, 60.0, runtime=True)
    controls_timeout_s: float = _setting(
        'control_surfaces older than this is stale: the last positions are held', 's',
        0.001, 60.0, runtime=True)
    thrust_timeout_s: float = _setting(
        'thrust older than this is stale: C_X and the thrust moment are not measured', 's',
        0.001, 60.0, runtime=True)
    max_stamp_jump_s: float = _setting(
        'an input stamp further than this after the newest accepted one is rejected (far in '
        'the future); 20 such records that agree with each other start a new time line', 's',
        0.01, 3600.0, runtime=True)
    min_dynamic_pressure_pa: float = _setting(
        'below this dynamic pressure the coefficients are not measured (the filter predicts '
        'only) and the air-data angles are not fused', 'Pa', 0.0, 100000.0, runtime=True)
    beta_limit_deg: float = _setting(
        "sideslip beyond which the model's (linear) beta terms are not trusted: the model "
        'takes beta clamped to +-this, flagged', 'deg', 0.1, 90.0, runtime=True)
    gyro_range_deg_s: float = _setting(
        'gyro measuring range: a rate beyond it is rejected', 'deg/s', 1.0, 100000.0,
        runtime=True)
    accel_range_mps2: float = _setting(
        'accelerometer measuring range: a specific force beyond it is rejected', 'm/s^2',
        1.0, 10000.0, runtime=True)
    airspeed_range_mps: float = _setting(
        'air-data measuring range: a velocity component beyond it is rejected', 'm/s',
        1.0, 2000.0, runtime=True)
    margin_warn: float = _setting(
        'stall/breakdown margin (x, 1 attached, 0 separated) below which to warn', '',
        0.0, 1.0, runtime=True)
    margin_error: float = _setting(
        'stall/breakdown margin below which to report an error', '', 0.0, 1.0, runtime=True)

    # -- construction ---------------------------------------------------------
    @classmethod
    def keys(cls) -> tuple:
        return tuple(f.name for f in fields(cls))

    @classmethod
    def parameters(cls):
        """(name, metadata) per setting, in declaration order, for the node."""
        return tuple((f.name, dict(f.metadata)) for f in fields(cls))

    @classmethod
    def default(cls) -> 'EstimatorSettings':
        """Return the settings of the packaged ``config/estimator.yaml``."""
        return _packaged_default()

    @classmethod
    def from_yaml(cls, path) -> 'EstimatorSettings':
        """Read settings from a parameter file (``<node>: ros__parameters:``) or a mapping."""
        data = read_yaml(path)
        for key in NODE_KEYS:
            if key in data:
                data = data[key]
                if not isinstance(data, dict) or not isinstance(data.get('ros__parameters'),
                                                                dict):
                    raise AerostateError(f'{path}: {key}: expected a ros__parameters mapping')
                data = data['ros__parameters']
                break
        return cls.from_dict(data, source=str(path), base=None if _is_packaged(path) else ...)

    @classmethod
    def from_dict(cls, data: dict, source: str = 'estimator settings', base=...):
        """
        Build settings from a flat mapping; keys it lacks come from ``base``.

        ``base`` is by default the packaged defaults.

        Every invalid or unknown key is reported, all at once, in one
        AerostateError.
        """
        if not isinstance(data, dict):
            raise AerostateError(f'{source}: expected a mapping of settings')
        if base is ...:
            base = cls.default()
        known = {f.name: f for f in fields(cls)}
        problems = [_unknown(key, known) for key in data if key not in known]
        values = {}
        for name, f in known.items():
            if name in data:
                try:
                    values[name] = _coerce(f, data[name])
                except AerostateError as exc:
                    problems.append(str(exc))
                    continue
                problem = _check(f, values[name])
                if problem:
                    problems.append(problem)
            elif base is not None:
                values[name] = getattr(base, name)
            else:
                problems.append(f'{name}: missing')
        if problems:     # with the checks between keys whose values could be read
            problems += _cross_problems(values)
            raise AerostateError(f'{source}: invalid settings: ' + '; '.join(problems))
        settings = cls(**values)
        settings.validate(source)
        return settings

    def with_changes(self, **changes) -> 'EstimatorSettings':
        """Return a validated copy with ``changes`` (same names and units as the YAML)."""
        return EstimatorSettings.from_dict(changes, source='settings update', base=self)

    def to_dict(self) -> dict:
        return {f.name: (list(getattr(self, f.name)) if isinstance(getattr(self, f.name), tuple)
                         else getattr(self, f.name)) for f in fields(self)}

    # -- validation --------------------------------------------------------------
    def validate(self, source: str = 'estimator settings') -> None:
        """Raise AerostateError naming every key whose value is out of range."""
        problems = []
        for f in fields(self):
            problem = _check(f, getattr(self, f.name))
            if problem:
                problems.append(problem)
        problems += _cross_problems(self.to_dict())
        if problems:
            raise AerostateError(f'{source}: invalid settings: ' + '; '.join(problems))

    # -- derived values in SI units --------------------------------------------
    @property
    def gyro_noise_radps(self) -> float:
        return math.radians(self.gyro_noise_deg_s)

    @property
    def vane_noise_rad(self) -> float:
        return math.radians(self.vane_noise_deg)

    def flow_state(self, name: str) -> FlowStateNoise:
        """Return the noise settings of the flow state ``name`` (``x``, ``C_l_vor``)."""
        return FlowStateNoise(getattr(self, f'{name}_process_noise'),
                              getattr(self, f'{name}_initial_std'))

    def coefficient(self, name: str) -> CoefficientNoise:
        """Return the measurement settings of the fusible coefficient ``name`` (e.g. ``C_Z``)."""
        if name not in FUSIBLE_COEFFICIENTS:
            raise KeyError(f"{name}: not one of {', '.join(FUSIBLE_COEFFICIENTS)}")
        return CoefficientNoise(getattr(self, f'{name}_model_std'),
                                getattr(self, f'{name}_bias_std'),
                                getattr(self, f'{name}_bias_random_walk'))

    def timeout_s(self, input_name: str) -> float:
        """Timeout of an input (:data:`aerostate_ros.inputs.NAMES`)."""
        return getattr(self, f'{input_name}_timeout_s')

    def changed_structure(self, other: 'EstimatorSettings') -> list:
        """Names of non-runtime settings that differ between self and other."""
        return [f.name for f in fields(self)
                if not f.metadata['runtime'] and getattr(self, f.name) != getattr(other, f.name)]


# A bag's own sensor description (``aerostate`` metadata, ``sensor_spec``, written by
# ``aerostate synth``): its keys that describe what a parameter describes.
_SENSOR_SPEC_KEYS = {'boom_position_m': 'air_data_lever_arm_m'}


def load_parameters(path=None, metadata=None, source: str = 'bag'):
    """
    Return (settings, note) of the estimator parameter file and a bag's metadata.

    The one loader of the instrument description for every command and the
    node: ``path`` is a parameter file (``--params``), or None for the
    packaged ``config/estimator.yaml``. A bag's ``sensor_spec`` metadata
    (``metadata``, never required) fills the air-data head's position when
    no parameter file is given; with one, what the bag says otherwise is
    named in ``note`` (one line; the parameter file wins). ``note`` is None
    when there is nothing to say.
    """
    settings = (EstimatorSettings.default() if path is None
                else EstimatorSettings.from_yaml(path))
    spec = _sensor_spec(metadata)
    if not spec:
        return settings, None
    if path is None:
        return settings.with_changes(**spec), None
    conflicts = [f'{key} {_shown(value)} (parameters: {_shown(getattr(settings, key))})'
                 for key, value in spec.items() if not _same(value, getattr(settings, key))]
    if not conflicts:
        return settings, None
    differences = '; '.join(conflicts)
    return settings, (f'note: {source}: its sensor_spec differs from {path}: {differences}; '
                      f'using {path}')


def parameter_file_sets(path, key: str) -> bool:
    """
    Whether the parameter file ``path`` gives ``key`` itself (not from the packaged defaults).

    None (the packaged file) gives none; the file must be readable (:meth:`from_yaml` read it).
    """
    if path is None or _is_packaged(path):
        return False
    data = read_yaml(path)
    for node_key in NODE_KEYS:
        if node_key in data:
            data = data[node_key].get('ros__parameters', {})
            break
    return key in data


def _sensor_spec(metadata) -> dict:
    import yaml
    text = (metadata or {}).get('sensor_spec')
    if not text:
        return {}
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError:
        return {}
    if not isinstance(data, dict):
        return {}
    out = {}
    for key, name in _SENSOR_SPEC_KEYS.items():
        value = data.get(key)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            out[name] = float(value)
        elif isinstance(value, list) and len(value) == 3:
            out[name] = [float(v) for v in value]
    return out


def _same(a, b) -> bool:
    if isinstance(a, (list, tuple)):
        return all(math.isclose(x, y, abs_tol=1e-9) for x, y in zip(a, b))
    return math.isclose(a, b, abs_tol=1e-9)


def _shown(value) -> str:
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(f'{v:g}' for v in value) + ']'
    return f'{value:g}'


def _cross_problems(values: dict) -> list:
    """
    Problems between settings (each key checked alone elsewhere).

    Keys not in ``values`` (unreadable ones) are skipped.
    """
    problems = []
    error, warn = values.get('margin_error'), values.get('margin_warn')
    if error is not None and warn is not None and error > warn:
        problems.append(f'margin_error: must not exceed margin_warn ({warn:g}), got {error:g}')
    return problems


def _unknown(key, known) -> str:
    close = difflib.get_close_matches(str(key), sorted(known), n=1)
    hint = f' (did you mean {close[0]}?)' if close else ''
    return f'{short_repr(key)}: unknown setting{hint}' if not isinstance(key, str) else \
        f'{short_repr(key)[1:-1]}: unknown setting{hint}'


def _coerce(f, value):
    """Return a YAML/ROS value to the field's type; AerostateError naming the key."""
    name = f.name
    kind = f.type
    if kind == 'str':
        if not isinstance(value, str):
            raise AerostateError(f'{name}: must be a string, got {short_repr(value)}')
        return value
    if kind == 'tuple':
        if not isinstance(value, (list, tuple)):
            raise AerostateError(f'{name}: must be a list, got {short_repr(value)}')
        if f.metadata['choices']:
            if not all(isinstance(v, str) for v in value):
                raise AerostateError(f'{name}: must be a list of names, got {short_repr(value)}')
            return tuple(value)
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            raise AerostateError(f'{name}: must be a list of numbers, got {short_repr(value)}')
        return tuple(float(v) for v in value)
    if kind == 'int':
        if isinstance(value, bool) or not isinstance(value, int):
            raise AerostateError(f'{name}: must be an integer, got {short_repr(value)}')
        return int(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise AerostateError(f'{name}: must be a number, got {short_repr(value)}')
    return float(value)


def _check(f, value):
    """Return the problem with one value, or None."""
    name, meta = f.name, f.metadata
    choices = meta['choices']
    if f.type == 'str':
        if choices and value not in choices:
            return f"{name}: must be one of {', '.join(choices)}, got {short_repr(value)}"
        if not choices and not value:
            return f'{name}: must not be empty'
        return None
    if f.type == 'tuple' and choices:
        bad = [v for v in value if v not in choices]
        if bad or not value:
            return (f"{name}: must be a non-empty list of {', '.join(choices)}, "
                    f'got {short_repr(list(value))}')
        if len(set(value)) != len(value):
            return f'{name}: lists a coefficient twice'
        return None
    numbers = value if f.type == 'tuple' else (value,)
    if f.type == 'tuple' and len(numbers) != 3:
        return f'{name}: must be 3 numbers (x, y, z), got {len(numbers)}'
    low, high = meta['range']
    for v in numbers:
        below = low is not None and v < low
        if not math.isfinite(v) or below or (high is not None and v > high):
            return f'{name}: must lie in [{low:g}, {high:g}]{_unit(meta)}, got {short_repr(v)}'
    return None


def _unit(meta) -> str:
    return f" {meta['unit']}" if meta['unit'] else ''


def _is_packaged(path) -> bool:
    try:
        return Path(path).resolve() == resolve_config(SETTINGS_FILE).resolve()
    except AerostateError:
        return False


@lru_cache(maxsize=1)
def _packaged_default() -> EstimatorSettings:
    return EstimatorSettings.from_yaml(resolve_config(SETTINGS_FILE))


__all__ = ['CoefficientNoise', 'EstimatorSettings', 'FILTER_KINDS', 'FIT_SPAN_STRETCH',
           'FlowStateNoise', 'FUSIBLE_COEFFICIENTS', 'NODE_NAME', 'TABLE_CORRECTION_MODES',
           'config_directories', 'load_parameters', 'parameter_file_sets', 'resolve_config']
