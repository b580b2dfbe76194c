"""Model configurations: YAML files in ``config/`` to model instances.

Angles in the files are degrees (keys end in ``_deg``); everything is
converted to radians here, at the edge. Times τ are in the paper's units,
reference length over airspeed. Every invalid value is reported with the
key that holds it; all problems found are listed at once.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml

from aerostate_ros.errors import AerostateError
from aerostate_ros.model.aircraft import Aircraft, Geometry, MassProperties
from aerostate_ros.model.airfoil import Airfoil, separation_from_static_lift
from aerostate_ros.model.delta_wing import DeltaWing, DeltaWingRoll
from aerostate_ros.model.flow_state import (FlowStateDynamics, SmoothSeparation, Table1D,
                                            TabulatedSeparation)

MODEL_KINDS = ("airfoil", "delta_wing", "aircraft")

AIRCRAFT_TABLES = ("C_Z1", "C_Z2", "C_m1", "C_m2", "C_X0", "C_l_beta", "C_n_beta", "dCl_vor_dx")
AIRCRAFT_DERIVATIVES = (
    "C_Xq", "C_Xde",
    "C_Ybeta", "C_Yp", "C_Yr", "C_Yda", "C_Ydr",
    "C_Zq", "C_Zalpha_dot", "C_Zde",
    "C_lp", "C_lr", "C_lbeta_dot", "C_lda", "C_ldr",
    "C_mq", "C_malpha_dot", "C_mde",
    "C_np", "C_nr", "C_nda", "C_ndr",
)


class _Reader:
    """Walks a nested dict, collecting every problem with its dotted key."""

    def __init__(self, data: dict, source: str):
        self.data = data
        self.source = source
        self.problems: list[str] = []

    def get(self, key: str, kind=float, default=None, required=True):
        node = self.data
        for part in key.split("."):
            if not isinstance(node, dict) or part not in node:
                if required and default is None:
                    self.problems.append(f"{key}: missing")
                return default
            node = node[part]
        if kind is float:
            if isinstance(node, bool) or not isinstance(node, (int, float)) or not math.isfinite(node):
                self.problems.append(f"{key}: must be a finite number, got {node!r}")
                return default if default is not None else float("nan")
            return float(node)
        if kind is list:
            if (not isinstance(node, list) or len(node) < 2
                    or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in node)):
                self.problems.append(f"{key}: must be a list of at least 2 numbers")
                return None
            return [float(v) for v in node]
        if kind is str:
            if not isinstance(node, str):
                self.problems.append(f"{key}: must be a string, got {node!r}")
                return default
            return node
        return node

    def guard(self, key: str, build):
        """Run a constructor, recording its AerostateError under ``key``."""
        try:
            return build()
        except AerostateError as exc:
            message = str(exc)
            self.problems.append(message if message.startswith(key) else f"{key}: {message}")
            return None

    def finish(self):
        if self.problems:
            raise AerostateError(f"{self.source}: invalid configuration: " + "; ".join(self.problems))


def read_yaml(path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise AerostateError(f"{path}: configuration file not found")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark else ""
        raise AerostateError(f"{path}: not valid YAML{where}") from None
    if not isinstance(data, dict):
        raise AerostateError(f"{path}: expected a mapping at the top level")
    return data


def load_model(path):
    """Build the model a configuration file describes."""
    return build_model(read_yaml(path), source=str(path))


def _separation(r: _Reader, key: str):
    form = r.get(f"{key}.form", kind=str)
    if form == "smooth":
        a1 = r.get(f"{key}.a1_per_rad")
        alpha_star = r.get(f"{key}.alpha_star_deg")
        if a1 is None or alpha_star is None:
            return None
        return r.guard(key, lambda: SmoothSeparation(a1, math.radians(alpha_star)))
    if form == "table":
        alpha = r.get(f"{key}.alpha_deg", kind=list)
        values = r.get(f"{key}.values", kind=list)
        if alpha is None or values is None:
            return None
        return r.guard(key, lambda: TabulatedSeparation(np.radians(alpha), values, name=key))
    if form == "static_lift":
        alpha = r.get(f"{key}.alpha_deg", kind=list)
        lift = r.get(f"{key}.C_L", kind=list)
        if alpha is None or lift is None:
            return None
        return r.guard(key, lambda: separation_from_static_lift(np.radians(alpha), lift))
    if form is not None:
        r.problems.append(f"{key}.form: must be smooth, table or static_lift, got {form!r}")
    return None


def _flow(r: _Reader, length_m):
    x0 = _separation(r, "flow_state.x0")
    tau1 = r.get("flow_state.tau1")
    tau2 = r.get("flow_state.tau2")
    if x0 is None or length_m is None or r.problems:
        return None
    return r.guard("flow_state", lambda: FlowStateDynamics(x0, tau1, tau2, length_m))


def _table(r: _Reader, key: str, alpha_rad):
    values = r.get(key, kind=list)
    if values is None or alpha_rad is None:
        return None
    return r.guard(key, lambda: Table1D(alpha_rad, values, name=key))


def build_model(data: dict, source: str = "configuration"):
    r = _Reader(data, source)
    kind = r.get("model", kind=str)
    if kind not in MODEL_KINDS:
        if kind is not None:
            r.problems.append(f"model: must be one of {', '.join(MODEL_KINDS)}, got {kind!r}")
        r.finish()
    chord = r.get("reference.chord_m")
    if chord is not None and not chord > 0.0:
        r.problems.append(f"reference.chord_m: must be positive, got {chord!r}")
    flow = _flow(r, chord)
    model = None
    if kind == "airfoil":
        if flow is not None:
            model = Airfoil(flow)
    elif kind == "delta_wing":
        model = _delta_wing(r, flow, chord)
    else:
        model = _aircraft(r, flow, chord)
    r.finish()
    model.name = data.get("name", Path(source).stem)
    model.reference_length_m = chord
    return model


def _delta_wing(r: _Reader, flow, chord):
    aspect = r.get("geometry.aspect_ratio")
    pitch = dict(C_Lq=r.get("attached.C_Lq", default=0.0, required=False),
                 C_Lalpha_dot=r.get("attached.C_Lalpha_dot", default=0.0, required=False),
                 k_p=r.get("geometry.k_p", default=None, required=False),
                 k_v=r.get("geometry.k_v", default=math.pi, required=False))
    if "roll" not in r.data:
        if flow is None or r.problems:
            return None
        return r.guard("geometry", lambda: DeltaWing(flow, aspect, chord, **pitch))
    span = r.get("reference.span_m")
    alpha = r.get("roll.alpha_deg", kind=list)
    alpha_rad = None if alpha is None else np.radians(alpha)
    dcl = _table(r, "roll.dCl_vor_dx", alpha_rad)
    clb = _table(r, "roll.C_l_beta", alpha_rad)
    K_beta = r.get("roll.K_beta")
    tau3 = r.get("roll.tau3")
    C_lp = r.get("roll.C_lp", default=0.0, required=False)
    C_lbd = r.get("roll.C_lbeta_dot", default=0.0, required=False)
    if flow is None or r.problems:
        return None
    return r.guard("roll", lambda: DeltaWingRoll(
        flow, aspect, chord, span, K_beta, tau3, dcl, clb, C_lp=C_lp, C_lbeta_dot=C_lbd, **pitch))


def _aircraft(r: _Reader, flow, chord):
    area = r.get("reference.area_m2")
    span = r.get("reference.span_m")
    geometry = r.guard("reference", lambda: Geometry(area, chord, span)) if None not in (
        area, span, chord) else None
    mass_values = {k: r.get(f"mass.{k}", default=0.0 if k == "Ixz" else None,
                            required=k != "Ixz")
                   for k in ("mass_kg", "Ixx", "Iyy", "Izz", "Ixz")}
    mass = (r.guard("mass", lambda: MassProperties(**mass_values))
            if None not in mass_values.values() else None)
    alpha = r.get("tables.alpha_deg", kind=list)
    alpha_rad = None if alpha is None else np.radians(alpha)
    tables = {name: _table(r, f"tables.{name}", alpha_rad) for name in AIRCRAFT_TABLES}
    derivatives = {name: r.get(f"derivatives.{name}") for name in AIRCRAFT_DERIVATIVES}
    blend_a = r.get("blend_a")
    K_beta = r.get("roll_vortex.K_beta")
    tau3 = r.get("roll_vortex.tau3")
    if flow is None or r.problems:
        return None
    return r.guard("aircraft", lambda: Aircraft(flow, geometry, mass, tables, derivatives,
                                                blend_a, K_beta, tau3))
