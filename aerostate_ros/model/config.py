"""
Model configurations: YAML files in ``config/`` to model instances.

Angles in the files are degrees (keys end in ``_deg``); everything is
converted to radians here, at the edge. Times τ are in the paper's units,
reference length over airspeed. Every invalid value is reported with the
key that holds it, every key the model does not read as unknown (with the
closest known key as a suggestion); all problems found are listed at once.
"""

from __future__ import annotations

import difflib
import math
from pathlib import Path

from aerostate_ros.config_files import read_yaml
from aerostate_ros.errors import AerostateError
from aerostate_ros.model.aircraft import Aircraft, Geometry, MassProperties
from aerostate_ros.model.airfoil import Airfoil, separation_from_static_lift
from aerostate_ros.model.delta_wing import DeltaWing, DeltaWingRoll
from aerostate_ros.model.flow_state import (
    FlowStateDynamics,
    SmoothSeparation,
    Table1D,
    TabulatedSeparation,
)
from aerostate_ros.yaml_files import short_repr
import numpy as np

MODEL_KINDS = ('airfoil', 'delta_wing', 'aircraft')
# Sections other tools keep in a configuration file; the model ignores them.
FOREIGN_SECTIONS = ('identification', 'sensors')
# The top-level keys some kind of model reads.
MODEL_SECTIONS = ('model', 'name', 'reference', 'tunnel', 'flow_state', 'geometry', 'attached',
                  'roll', 'mass', 'tables', 'derivatives', 'blend_a', 'roll_vortex', 'table_std')

AIRCRAFT_TABLES = ('C_Z1', 'C_Z2', 'C_m1', 'C_m2', 'C_X0', 'C_l_beta', 'C_n_beta', 'dCl_vor_dx')
# The static envelopes of Eq. 14 (x = 1 and x = 0), whose 1-sigma a configuration may give.
ENVELOPE_TABLES = ('C_Z1', 'C_Z2', 'C_m1', 'C_m2')
# What a longitudinal study must give; the other tables (C_X0 and the lateral ones), the
# lateral derivatives and the roll vortex (roll_vortex.K_beta, tau3) are zero when absent.
REQUIRED_AIRCRAFT_TABLES = ('C_Z1', 'C_Z2', 'C_m1', 'C_m2')
LATERAL_DERIVATIVE_PREFIXES = ('C_Y', 'C_l', 'C_n')
AIRCRAFT_DERIVATIVES = (
    'C_Xq', 'C_Xde',
    'C_Ybeta', 'C_Yp', 'C_Yr', 'C_Yda', 'C_Ydr',
    'C_Zq', 'C_Zalpha_dot', 'C_Zde',
    'C_lp', 'C_lr', 'C_lbeta_dot', 'C_lda', 'C_ldr',
    'C_mq', 'C_malpha_dot', 'C_mde',
    'C_np', 'C_nr', 'C_nda', 'C_ndr',
)


# An error message lists this many problems, then how many more there are.
MAX_LISTED_PROBLEMS = 16

# Checks on a number: (predicate, what the message says it must be).
POSITIVE = (lambda v: v > 0.0, 'positive')
NON_NEGATIVE = (lambda v: v >= 0.0, 'non-negative')
UNIT_INTERVAL = (lambda v: 0.0 <= v <= 1.0, 'in [0, 1]')
SYMMETRIC_UNIT_INTERVAL = (lambda v: -1.0 <= v <= 1.0, 'in [-1, 1]')


class _Reader:
    """
    Walks a nested dict, collecting every problem with its dotted key.

    A getter that finds a problem records it and returns None; the model is
    only built when no problem was found, so every problem is listed at once.
    """

    def __init__(self, data: dict, source: str):
        self.data = data
        self.source = source
        self.problems: list[str] = []
        self.leaves: set[str] = set()     # the dotted keys asked for
        self.sections: set[str] = set()   # their parents

    def allow(self, key: str):
        """Count ``key`` as known, read or not."""
        self.leaves.add(key)

    def problem(self, text: str):
        if text not in self.problems:
            self.problems.append(text)

    def get(self, key: str, kind=float, default=None, required=True, check=None):
        node = self.data
        parts = key.split('.')
        self.leaves.add(key)
        self.sections.update('.'.join(parts[:depth]) for depth in range(1, len(parts)))
        for depth, part in enumerate(parts):
            if not isinstance(node, dict):
                self.problem(f"{'.'.join(parts[:depth])}: must be a mapping, "
                             f'got {short_repr(node)}')
                return None
            if part not in node:
                if required and default is None:
                    self.problem(f'{key}: missing')
                return default
            node = node[part]
        if kind is float:
            number = isinstance(node, (int, float)) and not isinstance(node, bool)
            if not number or not math.isfinite(node):
                self.problem(f'{key}: must be a finite number, got {short_repr(node)}')
                return None
            if check is not None and not check[0](float(node)):
                self.problem(f'{key}: must be {check[1]}, got {short_repr(node)}')
                return None
            return float(node)
        if kind is list:
            if (not isinstance(node, list) or len(node) < 2
                    or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                               and math.isfinite(v) for v in node)):
                self.problem(f'{key}: must be a list of at least 2 finite numbers')
                return None
            values = [float(v) for v in node]
            if check is not None and not all(check[0](v) for v in values):
                self.problem(f'{key}: every value must be {check[1]}')
                return None
            return values
        if kind is str:
            if not isinstance(node, str):
                self.problem(f'{key}: must be a string, got {short_repr(node)}')
                return None
            return node
        return node

    def grid(self, key: str):
        """Return a strictly increasing α grid in degrees, returned in rad."""
        alpha = self.get(key, kind=list)
        if alpha is None:
            return None
        if any(b <= a for a, b in zip(alpha, alpha[1:])):
            self.problem(f'{key}: must be strictly increasing')
            return None
        return np.radians(alpha)

    def column(self, key: str, grid_key: str, grid, check=None):
        """Return a list of values, one per point of the grid at ``grid_key``."""
        values = self.get(key, kind=list, check=check)
        if values is not None and grid is not None and len(values) != len(grid):
            self.problem(f'{key}: has {len(values)} values, {grid_key} has {len(grid)}')
            return None
        return values

    def guard(self, key: str, build):
        """Run a constructor, recording its AerostateError under ``key``."""
        try:
            return build()
        except AerostateError as exc:
            message = str(exc)
            self.problem(message if message.startswith(key) else f'{key}: {message}')
            return None

    def unknown_keys(self, node=None, prefix: str = '', known_top=None):
        """
        Report every key of the data that no getter asked for, with the closest known one.

        ``known_top``: check only the top level, against these names (when the
        model's kind, and so what it reads, is not known).
        """
        node = self.data if node is None else node
        known = self.leaves | self.sections
        for key in node:
            name = f'{prefix}{key}'
            if prefix == '' and key in FOREIGN_SECTIONS:
                continue
            if known_top is not None:
                if key not in known_top:
                    self.problem(self._unknown(name, str(key), known_top))
                continue
            if name in self.leaves:
                continue
            if name in self.sections:
                if isinstance(node[key], dict):
                    self.unknown_keys(node[key], f'{name}.')
                continue
            siblings = {k[len(prefix):].split('.')[0] for k in known if k.startswith(prefix)}
            self.problem(self._unknown(name, str(key), siblings))

    @staticmethod
    def _unknown(name: str, key: str, candidates) -> str:
        close = difflib.get_close_matches(key, sorted(candidates), n=1, cutoff=0.6)
        hint = f' (did you mean {close[0]}?)' if close else ''
        return f'{short_repr(name)[1:-1]}: unknown key{hint}'

    def finish(self):
        if self.problems:
            # a misspelt key is often why another is missing: the unknown keys first
            ordered = sorted(self.problems, key=lambda text: 'unknown key' not in text)
            if len(ordered) > MAX_LISTED_PROBLEMS:     # one line a user can read
                ordered[MAX_LISTED_PROBLEMS:] = [
                    f'and {len(ordered) - MAX_LISTED_PROBLEMS} more problems']
            raise AerostateError(f'{self.source}: invalid configuration: ' + '; '.join(ordered))


def load_model(path):
    """Build the model a configuration file describes."""
    return build_model(read_yaml(path), source=str(path))


def _separation(r: _Reader, key: str):
    form = r.get(f'{key}.form', kind=str)
    if form == 'smooth':
        a1 = r.get(f'{key}.a1_per_rad', check=POSITIVE)
        alpha_star = r.get(f'{key}.alpha_star_deg')
        if a1 is None or alpha_star is None:
            return None
        return r.guard(key, lambda: SmoothSeparation(a1, math.radians(alpha_star)))
    if form == 'table':
        alpha = r.grid(f'{key}.alpha_deg')
        values = r.column(f'{key}.values', f'{key}.alpha_deg', alpha, check=UNIT_INTERVAL)
        if alpha is None or values is None:
            return None
        return r.guard(key, lambda: TabulatedSeparation(alpha, values, name=key))
    if form == 'static_lift':
        alpha = r.grid(f'{key}.alpha_deg')
        lift = r.column(f'{key}.C_L', f'{key}.alpha_deg', alpha)
        if alpha is None or lift is None:
            return None
        return r.guard(key, lambda: separation_from_static_lift(alpha, lift))
    if form is not None:
        r.problem(f'{key}.form: must be smooth, table or static_lift, got {short_repr(form)}')
    return None


def _flow(r: _Reader, length_m):
    x0 = _separation(r, 'flow_state.x0')
    tau1 = r.get('flow_state.tau1', check=POSITIVE)
    tau2 = r.get('flow_state.tau2', check=NON_NEGATIVE)
    if None in (x0, tau1, tau2, length_m):
        return None
    return r.guard('flow_state', lambda: FlowStateDynamics(x0, tau1, tau2, length_m))


def _table(r: _Reader, key: str, grid_key: str, alpha_rad):
    values = r.column(key, grid_key, alpha_rad)
    if values is None or alpha_rad is None:
        return None
    return r.guard(key, lambda: Table1D(alpha_rad, values, name=key))


def build_model(data: dict, source: str = 'configuration'):
    """
    Build the model the configuration mapping ``data`` describes.

    AerostateError listing every problem, unknown keys included, one after
    another on one line; an invalid ``model:`` does not hide the others.
    """
    r = _Reader(data, source)
    kind = r.get('model', kind=str)
    if kind is not None and kind not in MODEL_KINDS:
        close = difflib.get_close_matches(kind, MODEL_KINDS, n=1)
        hint = f' (did you mean {close[0]}?)' if close else ''
        r.problem(f"model: must be one of {', '.join(MODEL_KINDS)}, got {short_repr(kind)}{hint}")
    chord = r.get('reference.chord_m', check=POSITIVE)
    name = r.get('name', kind=str, default=Path(source).stem, required=False)
    airspeed = r.get('tunnel.airspeed_mps', check=POSITIVE, required=False)
    flow = _flow(r, chord)
    model = None
    if kind == 'airfoil':
        if flow is not None:
            model = Airfoil(flow)
    elif kind == 'delta_wing':
        model = _delta_wing(r, flow, chord)
    elif kind == 'aircraft':
        model = _aircraft(r, flow, chord)
    if kind in MODEL_KINDS:
        r.unknown_keys()
    else:
        r.unknown_keys(known_top=MODEL_SECTIONS)
    r.finish()
    model.name = name
    model.reference_length_m = chord
    model.tunnel_airspeed_mps = airspeed
    return model


def _delta_wing(r: _Reader, flow, chord):
    aspect = r.get('geometry.aspect_ratio', check=POSITIVE)
    pitch = {'C_Lq': r.get('attached.C_Lq', default=0.0, required=False),
             'C_Lalpha_dot': r.get('attached.C_Lalpha_dot', default=0.0, required=False),
             'k_p': r.get('geometry.k_p', required=False),
             'k_v': r.get('geometry.k_v', default=math.pi, required=False)}
    if 'roll' not in r.data:
        r.allow('roll')     # a candidate for a misspelt roll block
        r.allow('reference.span_m')     # the roll model's; kept by a pitch-only file
        if flow is None or r.problems:
            return None
        return r.guard('geometry', lambda: DeltaWing(flow, aspect, chord, **pitch))
    span = r.get('reference.span_m', check=POSITIVE)
    alpha = r.grid('roll.alpha_deg')
    dcl = _table(r, 'roll.dCl_vor_dx', 'roll.alpha_deg', alpha)
    clb = _table(r, 'roll.C_l_beta', 'roll.alpha_deg', alpha)
    K_beta = r.get('roll.K_beta')
    tau3 = r.get('roll.tau3', check=NON_NEGATIVE)
    C_lp = r.get('roll.C_lp', default=0.0, required=False)
    C_lbd = r.get('roll.C_lbeta_dot', default=0.0, required=False)
    if flow is None or r.problems:
        return None
    return r.guard('roll', lambda: DeltaWingRoll(
        flow, aspect, chord, span, K_beta, tau3, dcl, clb, C_lp=C_lp, C_lbeta_dot=C_lbd, **pitch))


def _aircraft(r: _Reader, flow, chord):
    area = r.get('reference.area_m2', check=POSITIVE)
    span = r.get('reference.span_m', check=POSITIVE)
    mass_values = {k: r.get(f'mass.{k}', check=POSITIVE) for k in ('mass_kg', 'Ixx', 'Iyy', 'Izz')}
    mass_values['Ixz'] = r.get('mass.Ixz', default=0.0, required=False)
    alpha = r.grid('tables.alpha_deg')
    given = r.data.get('tables') if isinstance(r.data.get('tables'), dict) else {}
    tables = {name: _table(r, f'tables.{name}', 'tables.alpha_deg', alpha)
              for name in AIRCRAFT_TABLES if name in REQUIRED_AIRCRAFT_TABLES or name in given}
    if alpha is not None:
        for name in AIRCRAFT_TABLES:
            if name not in tables:
                tables[name] = Table1D(alpha, np.zeros(len(alpha)), name=f'tables.{name}')
    derivatives = {name: r.get(f'derivatives.{name}', default=0.0, required=False)
                   if name.startswith(LATERAL_DERIVATIVE_PREFIXES)
                   else r.get(f'derivatives.{name}') for name in AIRCRAFT_DERIVATIVES}
    # Optional 1-sigma of envelope tables (absolute, on the tables' grid), e.g. written by
    # `aerostate replay --write-config` for the estimator's prior on its table corrections.
    table_std = {name: _table(r, f'table_std.{name}', 'tables.alpha_deg', alpha)
                 for name in ENVELOPE_TABLES if name in (r.data.get('table_std') or {})}
    for name, table in table_std.items():
        if table is not None and np.any(table.values < 0.0):
            r.problem(f'table_std.{name}: must not be negative')
    blend_a = r.get('blend_a', check=SYMMETRIC_UNIT_INTERVAL)
    K_beta = r.get('roll_vortex.K_beta', default=0.0, required=False)
    tau3 = r.get('roll_vortex.tau3', check=NON_NEGATIVE, default=0.0, required=False)
    if flow is None or r.problems:
        return None
    geometry = r.guard('reference', lambda: Geometry(area, chord, span))
    mass = r.guard('mass', lambda: MassProperties(**mass_values))
    if geometry is None or mass is None:
        return None
    aircraft = r.guard('aircraft', lambda: Aircraft(flow, geometry, mass, tables, derivatives,
                                                    blend_a, K_beta, tau3))
    if aircraft is not None:
        aircraft.table_std = table_std
    return aircraft
