"""Accuracy of the estimator on the bundled flight bags, and that the bounds catch a broken filter.

The bounds are looser than the issue's targets (which the benchmark
reports: x RMSE ≤ 0.03 pitch-up / 0.05 every bag, dynamic C_Z and C_m
3× better than quasi-steady, 90 % 2σ coverage, τ ±30 % → x RMSE ≤ 0.06)
so that they hold on any honest run, yet each fails with the process
model, the measurement Jacobian or the boom correction broken (shown
below on the same bag).
"""

import csv
import math

import numpy as np
import pytest

from aerostate_ros.estimation import report
from aerostate_ros.estimation.replay import (load_estimator_model, load_settings,
                                             perturbed_model, run_direct)
from aerostate_ros.estimation.settings import resolve_config

FLIGHT_BAGS = ("pitch_up_60", "pitch_up_90", "stall_approach_35", "roll_oscillation_35",
               "elevator_doublet", "aileron_doublet")
PITCH_UP = ("pitch_up_60", "pitch_up_90")
X_RMSE_BOUND = {"pitch_up": 0.04, "other": 0.06}
RATIO_BOUND = 2.0
COVERAGE_BOUND = 0.85
NEES_BOUND = 2.0


def bag_path(repo_root, name):
    path = repo_root / "bags" / f"{name}.mcap"
    assert path.is_file(), f"bundled bag {path} is missing"
    return path


@pytest.fixture(scope="module")
def figures(repo_root):
    """Summary figures per flight bag with the packaged settings (each bag run once)."""
    settings = load_settings()
    model = load_estimator_model(settings)
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = report.summary(run_direct(bag_path(repo_root, name), settings, model))
        return cache[name]
    return get


def x_bound(name):
    return X_RMSE_BOUND["pitch_up" if name in PITCH_UP else "other"]


@pytest.mark.parametrize("name", FLIGHT_BAGS)
def test_flow_state_accuracy_and_consistency(figures, name):
    f = figures(name)
    assert f["x_rmse_filter"] <= x_bound(name)
    assert f["x_rmse_filter"] < f["x_rmse_quasi_steady"] or f["x_rmse_quasi_steady"] < 1e-3
    assert f["coverage_2sigma"] >= COVERAGE_BOUND
    assert f["x_nees"] <= NEES_BOUND                    # not overconfident
    assert f["x_std_min"] > 1e-4                         # no collapse
    assert f["x_rmse_smoother"] < f["x_rmse_filter"]     # the target, every flight bag
    assert f["coverage_2sigma_smoother"] >= COVERAGE_BOUND
    assert f["rejected"]["C_Z"] <= 0.01 * f["estimates"]


@pytest.mark.parametrize("name", PITCH_UP)
def test_dynamic_segments_beat_quasi_steady(figures, name):
    f = figures(name)
    assert f["dynamic_fraction"] > 0.1
    assert f["C_Z_ratio_dynamic"] >= RATIO_BOUND
    assert f["C_m_ratio_dynamic"] >= RATIO_BOUND


def test_the_smoother_pass_at_scale_1_repeats_the_online_run_across_a_reset(repo_root):
    """FlowStateFilter.rerun replays the recorded starts, predictions, updates and restarts:
    at scale 1 it gives the online posteriors bit for bit, through an estimator reset too; at
    the packaged scale (0.1) it is another run, and the smoother over the online run itself
    (scale 1) is worse than the filter on this doublet, where the packaged one is better."""
    from aerostate_ros.estimation import FlowStateEstimator
    from aerostate_ros.estimation.replay import read_bag
    from aerostate_ros.estimation.smoother import rts_smooth
    from aerostate_ros.estimation.validation import InputPipeline

    settings = load_settings()
    model = load_estimator_model(settings)
    inputs, truth = read_bag(bag_path(repo_root, "aileron_doublet"))
    estimator = FlowStateEstimator(model, settings, keep_history=True)
    pipeline = InputPipeline(estimator, settings)
    estimates = []
    for i, record in enumerate(inputs):
        if i == len(inputs) // 2:
            estimates += pipeline.finish()
            estimator.reset()
        estimates += pipeline.push(record)
    estimates += pipeline.finish()
    assert estimator.health["resets"] == 1
    online = np.array([e.state for e in estimates])
    again = estimator.flow_filter.rerun(1.0)
    assert len(again) == len(estimates)
    assert np.array_equal(np.array(again.x)[:, :model.n_states], online)
    assert not np.array_equal(np.array(estimator.flow_filter.rerun(0.1).x)[:, 0], online[:, 0])

    x_true = truth.at(np.array([e.t for e in estimates]))["x"]

    def rmse(x):
        return float(np.sqrt(np.mean((x - x_true) ** 2)))
    _, smoothed, _ = estimator.smoothed()
    over_online_run = rts_smooth(again, model)[0][:, 0]
    assert rmse(smoothed[:, 0]) < rmse(online[:, 0]) < rmse(over_online_run)


@pytest.mark.parametrize("scale", [0.7, 1.3])
def test_robust_to_time_constants_30_percent_off(repo_root, scale):
    settings = load_settings()
    model = perturbed_model(resolve_config(settings.model_config), scale)
    f = report.summary(run_direct(bag_path(repo_root, "pitch_up_90"), settings, model))
    assert f["x_rmse_filter"] <= 0.06
    assert f["coverage_2sigma"] >= COVERAGE_BOUND


def _broken_jacobian(model, factor):
    jacobian = model.output_jacobian
    model.output_jacobian = lambda *args: factor * jacobian(*args)
    return model


@pytest.mark.parametrize("case", ["jacobian_sign", "jacobian_scale", "time_constants_x10",
                                  "no_boom_correction"])
def test_the_bounds_catch_a_broken_filter(repo_root, case):
    """Each break fails at least one of the bounds the nominal filter passes."""
    settings = load_settings()
    model = load_estimator_model(settings)
    if case == "jacobian_sign":
        model = _broken_jacobian(model, -1.0)
    elif case == "jacobian_scale":
        model = _broken_jacobian(model, 0.2)
    elif case == "time_constants_x10":
        model = perturbed_model(resolve_config(settings.model_config), 10.0)
    else:
        settings = settings.with_changes(boom_position_m=[0.0, 0.0, 0.0])
    f = report.summary(run_direct(bag_path(repo_root, "pitch_up_90"), settings, model))
    passes = (f["x_rmse_filter"] <= x_bound("pitch_up_90")
              and f["coverage_2sigma"] >= COVERAGE_BOUND and f["x_nees"] <= NEES_BOUND
              and f["C_Z_ratio_dynamic"] >= RATIO_BOUND
              and f["C_m_ratio_dynamic"] >= RATIO_BOUND)
    assert not passes, f


REQUIRED_COLUMNS = ("t_s", "alpha_deg", "beta_deg", "airspeed_mps", "x", "x_std", "C_Z", "C_m",
                    "C_l", "C_Z_meas", "C_m_meas", "C_l_meas", "C_Z_qs", "C_m_qs", "C_l_qs",
                    "x_true", "C_Z_true", "C_m_true", "C_l_true", "x_smoothed")


def test_cli_replay_direct_writes_csv_plot_and_summary(repo_root, run_aerostate, tmp_path):
    bag = bag_path(repo_root, "elevator_doublet")
    out_csv, out_png = tmp_path / "out.csv", tmp_path / "out.png"
    proc = run_aerostate("replay", bag, "--direct", "--csv", out_csv, "--plot", out_png)
    assert proc.returncode == 0, proc.stderr
    with open(out_csv, newline="") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    for name in REQUIRED_COLUMNS:
        assert name in header, name
    data = np.array(rows[1:], dtype=float)
    assert len(data) > 2500
    t = data[:, header.index("t_s")]
    assert np.all(np.diff(t) > 0)
    assert np.all(np.isfinite(data[:, header.index("x")]))
    alpha = data[:, header.index("alpha_deg")]
    assert 3.0 < np.median(alpha) < 7.0                       # degrees at the edge
    assert out_png.stat().st_size > 10_000 and out_png.read_bytes()[:4] == b"\x89PNG"
    assert "x RMSE, filter" in proc.stdout and "2-sigma coverage" in proc.stdout
    assert not list(tmp_path.glob("*.partial*"))
    assert "note:" not in proc.stderr


def test_cli_replay_of_a_tunnel_bag_says_that_its_estimates_mean_nothing(repo_root,
                                                                          run_aerostate, tmp_path):
    """A sting-mounted model's IMU measures no aerodynamic load: the replay still runs (the
    node/direct comparison uses such bags) but says so in one line."""
    proc = run_aerostate("replay", bag_path(repo_root, "tunnel_free_pitch"), "--direct",
                         "--csv", tmp_path / "out.csv")
    assert proc.returncode == 0, proc.stderr
    notes = [line for line in proc.stderr.splitlines() if line.startswith("note:")]
    assert len(notes) == 1 and "wind-tunnel run" in notes[0] and "tunnel/balance" in notes[0]


@pytest.mark.parametrize("args, message", [
    (("replay", "no_such.mcap", "--direct", "--csv", "o.csv"), "no_such.mcap"),
    (("replay", "BAG", "--direct", "--csv", "o.txt"), "--csv"),
    (("replay", "BAG", "--direct", "--csv", "o.csv", "--plot", "o.jpg"), "--plot"),
    (("replay", "BAG", "--direct", "--csv", "o.csv", "--config", "none.yaml"), "none.yaml"),
])
def test_cli_errors_are_one_line(repo_root, run_aerostate, tmp_path, args, message):
    bag = str(bag_path(repo_root, "elevator_doublet"))
    proc = run_aerostate(*[bag if a == "BAG" else a for a in args])
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in proc.stderr
    assert not (tmp_path / "o.csv").exists()


def test_summary_without_truth_has_no_truth_figures(repo_root):
    settings = load_settings()
    result = run_direct(bag_path(repo_root, "elevator_doublet"), settings, smooth=False)
    result.truth = None
    f = report.summary(result)
    assert "x_rmse_filter" not in f and f["estimates"] == len(result.estimates)
    text = report.format_summary(f)
    assert "x RMSE" not in text and "throughput" in text
    assert math.isfinite(f["imu_steps_per_s"])
