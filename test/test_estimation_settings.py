"""EstimatorSettings: the packaged file complete, bad values named, metadata drives the node."""

import math

from aerostate_ros.errors import AerostateError
from aerostate_ros.estimation import EstimatorSettings, resolve_config
from aerostate_ros.estimation.settings import NODE_NAME
import pytest
import yaml


def test_packaged_file_holds_exactly_the_settings(repo_root):
    data = yaml.safe_load((repo_root / 'config' / 'estimator.yaml').read_text())
    params = data['/**']['ros__parameters']   # any node: any namespace, any name
    assert list(params) == list(EstimatorSettings.keys())
    default = EstimatorSettings.default()
    assert default.to_dict() == {k: (list(v) if isinstance(v, list) else v)
                                 for k, v in params.items()}


def test_every_setting_has_description_and_a_range_or_choices():
    for name, meta in EstimatorSettings.parameters():
        assert meta['description'], name
        low, high = meta['range']
        # a path, topic, frame and joint names
        if name != 'model_config' and not name.endswith(('_topic', '_frame_id', '_joint')):
            assert meta['choices'] or (low is not None and high is not None), name
        assert isinstance(meta['runtime'], bool)


def test_all_problems_are_reported_at_once_by_key():
    with pytest.raises(AerostateError) as err:
        EstimatorSettings.from_dict({'gate': -1.0, 'no_such_key': 1, 'filter': 'particle',
                                     'angular_accel_window_s': -0.1,
                                     'air_data_lever_arm_m': [1.0, 2.0],
                                     'fused_coefficients': ['C_X']})
    message = str(err.value)
    assert '\n' not in message
    for key in ('gate', 'no_such_key', 'filter', 'angular_accel_window_s', 'air_data_lever_arm_m',
                'fused_coefficients'):
        assert key in message, key


def test_cross_field_checks():
    with pytest.raises(AerostateError, match='margin_error'):
        EstimatorSettings.default().with_changes(margin_error=0.9, margin_warn=0.5)
    # the fit's window is in seconds now: the samples-count key is unknown, its successor named
    with pytest.raises(AerostateError, match='did you mean angular_accel_window_s'):
        EstimatorSettings.default().with_changes(angular_accel_window=21)


def test_with_changes_keeps_the_rest_and_units_convert():
    s = EstimatorSettings.default().with_changes(gate=3.0, vane_noise_deg=0.3)
    assert s.gate == 3.0 and s.vane_noise_rad == pytest.approx(math.radians(0.3))
    assert s.x_process_noise == EstimatorSettings.default().x_process_noise
    assert s.changed_structure(EstimatorSettings.default()) == []
    other = s.with_changes(angular_accel_window_s=0.2)
    assert s.changed_structure(other) == ['angular_accel_window_s']


def test_parameter_file_and_flat_yaml(write_yaml):
    flat = write_yaml({'gate': 4.0}, name='flat.yaml')
    assert EstimatorSettings.from_yaml(flat).gate == 4.0
    ros = write_yaml({NODE_NAME: {'ros__parameters': {'gate': 6.0}}}, name='ros.yaml')
    assert EstimatorSettings.from_yaml(ros).gate == 6.0
    bad = write_yaml({NODE_NAME: {'gate': 6.0}}, name='bad.yaml')
    with pytest.raises(AerostateError, match='ros__parameters'):
        EstimatorSettings.from_yaml(bad)


def test_config_resolution(tmp_path):
    assert resolve_config('generic_fighter.yaml').is_file()
    with pytest.raises(AerostateError, match='not found'):
        resolve_config('no_such_model.yaml')
    path = tmp_path / 'x.yaml'
    path.write_text('a: 1\n')
    assert resolve_config(str(path)) == path


def test_per_coefficient_and_per_state_views_follow_the_flat_parameters():
    settings = EstimatorSettings.default().with_changes(C_m_bias_std=0.05, C_l_vor_initial_std=0.2)
    assert settings.coefficient('C_m').bias_std == 0.05
    assert settings.coefficient('C_Z').model_std == settings.C_Z_model_std
    assert settings.coefficient('C_l').bias_random_walk == settings.C_l_bias_random_walk
    assert settings.flow_state('C_l_vor').initial_std == 0.2
    assert settings.flow_state('x').process_noise == settings.x_process_noise
    with pytest.raises(KeyError):
        settings.coefficient('C_X')
