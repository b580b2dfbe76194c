"""Throughput of the flow-state model: steps and coefficient evaluations per second."""

from __future__ import annotations

from functools import lru_cache
import math
from pathlib import Path

from aerostate_ros.model import Inputs, load_model, SeparationModel
from aerostate_ros.model.generalized import BistableSeparation, GeneralizedFlowState
from benchmarks.registry import benchmark, Runner
import numpy as np

CONFIG_DIR = Path(__file__).resolve().parent.parent / 'config'


@lru_cache(maxsize=None)
def config_model(name: str):
    """Load a model from the repository's config/ (e.g. ``generic_fighter``) once."""
    return load_model(CONFIG_DIR / f'{name}.yaml')


def manoeuvre_inputs(airspeed: float, samples: int, dt: float):
    """Return a pitch oscillation 10°..50° at 0.5 Hz with sideslip and rates (varied inputs)."""
    t = np.arange(samples + 1) * dt
    omega = 2.0 * math.pi * 0.5
    alpha = np.radians(30.0 + 20.0 * np.sin(omega * t))
    alpha_dot = np.radians(20.0) * omega * np.cos(omega * t)
    beta = np.radians(3.0) * np.sin(0.7 * omega * t)
    return [Inputs(alpha=a, airspeed=airspeed, alpha_dot=ad, beta=b, q=ad, p=0.1 * b,
                   elevator=-0.1) for a, ad, b in zip(alpha, alpha_dot, beta)]


def _step_rate(runner: Runner, model, calls: int) -> float:
    inputs = manoeuvre_inputs(100.0, calls, dt=0.01)
    x_start = model.steady_state(inputs[0])

    def batch():
        x = x_start
        for u0, u1 in zip(inputs[:-1], inputs[1:]):
            x = model.step(x, u0, u1, 0.01)
        return x

    return runner.rate(batch, calls)


@benchmark('separation_step')
def separation_step(runner: Runner) -> float:
    """Eq. 3 flow-state step (SeparationModel.step, exact FOH), generic fighter flow."""
    model = SeparationModel(config_model('generic_fighter').flow)
    return _step_rate(runner, model, runner.count(20_000, quick=500))


@benchmark('aircraft_step')
def aircraft_step(runner: Runner) -> float:
    """Aircraft.step: x and C_l^vor (Eqs. 3, 10), exact FOH."""
    return _step_rate(runner, config_model('generic_fighter'), runner.count(20_000, quick=500))


@benchmark('aircraft_outputs', unit='evals/s')
def aircraft_outputs(runner: Runner) -> float:
    """Aircraft.outputs: all six coefficients (Eqs. 11, 13, 14)."""
    model = config_model('generic_fighter')
    calls = runner.count(20_000, quick=500)
    inputs = manoeuvre_inputs(100.0, calls - 1, dt=0.01)
    states = [np.array([model.flow.target(u), 0.01]) for u in inputs]

    def batch():
        for x, u in zip(states, inputs):
            model.outputs(x, u)

    return runner.rate(batch, calls)


@benchmark('bistable_step')
def bistable_step(runner: Runner) -> float:
    """BistableSeparation.step (nonlinear F, solve_ivp per step): the cost of no closed form."""
    fighter = config_model('generic_fighter')
    model = BistableSeparation(GeneralizedFlowState(fighter.flow), feedback_angle=0.6)
    return _step_rate(runner, model, runner.count(400, quick=20))
