"""Calibration of the output-error standard errors over seeds (benchmark-sized; not in the tests).

For each seed: synthesize pitch_up_60 and roll_oscillation_35 with the
default sensor noise, fit all parameters from 40% off, and record whether
the ±2-standard-error interval covers the truth (issue 6: ≥ 85% of the
seeds per parameter) and the relative error.

    python -m aerostate_ros.identification.calibration --seeds 20 [--first 1000]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from aerostate_ros.identification.output_error import PARAMETERS, fit_output_error, read_maneuver
from aerostate_ros.model.config import build_model, read_yaml
from aerostate_ros.cli import main as synth_main
from aerostate_ros.sim.presets import resolve_config

PRESETS = ("pitch_up_60", "roll_oscillation_35")
START_FACTORS = {"tau1": 1.4, "tau2": 1 / 1.4, "a1": 1.4, "alpha_star": 1 / 1.4,
                 "blend_a": 1.4, "K_beta": 1 / 1.4, "tau3": 1.4}


def run_seed(seed: int, truth: dict, directory: Path):
    model = build_model(truth)
    maneuvers = []
    for preset in PRESETS:
        path = directory / f"{preset}_{seed}.mcap"
        if synth_main(["synth", preset, "--seed", str(seed), "--out", str(path)]) != 0:
            raise RuntimeError(f"aerostate synth {preset} --seed {seed} failed")
        maneuvers.append(read_maneuver(path, model))
    start = read_yaml(resolve_config("generic_fighter.yaml"))
    for name, factor in START_FACTORS.items():
        key = PARAMETERS[name].key.split(".")
        node = start
        for part in key[:-1]:
            node = node[part]
        node[key[-1]] *= factor
    return fit_output_error(start, maneuvers)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--first", type=int, default=1000)
    args = parser.parse_args(argv)
    truth = read_yaml(resolve_config("generic_fighter.yaml"))
    true_values = {}
    for name, p in PARAMETERS.items():
        node = truth
        for part in p.key.split("."):
            node = node[part]
        true_values[name] = float(node) / p.file_scale
    covered = {name: [] for name in PARAMETERS}
    errors = {name: [] for name in PARAMETERS}
    with tempfile.TemporaryDirectory() as directory:
        for seed in range(args.first, args.first + args.seeds):
            estimate = run_seed(seed, truth, Path(directory)).estimate
            for name in PARAMETERS:
                value, se = estimate.value(name), estimate.standard_error(name)
                covered[name].append(abs(value - true_values[name]) <= 2.0 * se)
                errors[name].append(value / true_values[name] - 1.0)
            print(f"seed {seed}: " + ", ".join(f"{n} {100 * errors[n][-1]:+.2f}%"
                                                 for n in PARAMETERS), flush=True)
    print(f"{'parameter':<12} {'coverage':>9} {'max |err|':>10} {'rms err':>9}")
    for name in PARAMETERS:
        e = np.array(errors[name])
        print(f"{name:<12} {np.mean(covered[name]):9.0%} {np.max(np.abs(e)):10.2%} "
              f"{np.sqrt(np.mean(e * e)):9.2%}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
