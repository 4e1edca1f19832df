"""The flight verdict: a flown mission is judged like a plan (no ROS).

A plan is refused when it breaks a constraint (planner phase ``failed``); a flight is judged
against its own bounds once it has flown:

- final position error (the plant's, at completion) <= ``flight_tolerance_m``; the bound is
  at least the planner's terminal tolerance ``terminal_tol_m`` (a flight cannot be asked to
  end closer to p_F than its plan has to);
- time with a target below its sensing threshold (the union over targets) <=
  ``max_below_threshold_fraction`` of the horizon T;
- time with a rotor clamped to its range (the plant, 1 kHz) <= ``max_saturation_fraction`` of
  the flight (the plant completes at T: the flight lasts the horizon).

The bounds are parameters of the mission's own section ``isac_mission`` of the params YAML
(config/mission.yaml holds their defaults, its one home; ``isac mission --params`` overrides
them). A bound whose measurement is missing (e.g. no gains in the bag) is not held: an
unmeasured flight is not certified. ``isac mission`` ends "done" (exit 0) when every bound
holds, else "completed with violations: ..." (exit :data:`isac_common.cliargs.FLIGHT_VIOLATIONS`).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Optional

from isac_common.errors import InputError

SECTION = 'isac_mission'     # params YAML section of the mission's own parameters (its watcher node's name)
# the bounds, in the order they are reported: name -> (metrics.json field measured, unit)
BOUNDS = {
    'final_position_error': ('final_position_error_m', 'm'),
    'time_below_threshold': ('time_below_threshold_s', 's'),
    'rotor_saturation': ('saturation_time_s', 's'),
}
# what the plant itself reports at completion (FlightStatus): judged without the bag's analysis
PLANT_BOUNDS = ('final_position_error', 'rotor_saturation')


# what the bounds mean (the metrics.json `verdict.*` catalogue; isac_analysis.metrics.FIELDS)
MEANING = {'final_position_error': 'final position error (plant, at completion)',
           'time_below_threshold': 'time with a target below its threshold (union)',
           'rotor_saturation': 'time with a rotor clamped to its range'}
ALLOWED = {'final_position_error': 'flight_tolerance_m',
           'time_below_threshold': 'max_below_threshold_fraction x horizon',
           'rotor_saturation': 'max_saturation_fraction x horizon (the flight)'}


def fields() -> dict[str, tuple[str, str]]:
    """metrics.json field path -> (unit, meaning) of the verdict."""
    out = {'verdict.held': ('bool', 'the flight met every bound (isac mission: done, exit 0; else exit 3)'),
           'verdict.status': ('text', 'done, or completed with violations'),
           'verdict.not_judged': ('text', 'bounds not judged (none after an analysis)'),
           'verdict.rescue_infeasible': ('text', "the planner's reasons of infeasible rescue re-plans (metrics "
                                         '`rescue.infeasible_reasons`; the first one is named in the verdict line)'),
           'verdict.horizon_s': ('s', 'horizon T the time bounds are fractions of'),
           'verdict.parameters.flight_tolerance_m': ('m', f'{SECTION}.flight_tolerance_m the run flew with'),
           'verdict.parameters.max_below_threshold_fraction': ('1', f'{SECTION}.max_below_threshold_fraction'),
           'verdict.parameters.max_saturation_fraction': ('1', f'{SECTION}.max_saturation_fraction')}
    for name, (field, unit) in BOUNDS.items():
        out.update({f'verdict.bounds.{name}.measured': (unit, f'{MEANING[name]}: `{field}`'),
                    f'verdict.bounds.{name}.allowed': (unit, ALLOWED[name]),
                    f'verdict.bounds.{name}.held': ('bool', 'measured <= allowed (false when not measured)'),
                    f'verdict.bounds.{name}.unit': ('text', 'unit of measured and allowed')})
    return out


class VerdictError(InputError):
    """Bounds that cannot judge a flight (one line)."""


@dataclass(frozen=True)
class FlightBounds:
    flight_tolerance_m: float               # final position error allowed [m]
    max_below_threshold_fraction: float     # of the horizon [1]
    max_saturation_fraction: float          # of the flight [1]

    def allowed(self, horizon_s: Optional[float]) -> dict[str, Optional[float]]:
        """Each bound's allowed value in its unit (None for a time bound without a horizon)."""
        t = float(horizon_s) if horizon_s else None
        return {'final_position_error': self.flight_tolerance_m,
                'time_below_threshold': self.max_below_threshold_fraction * t if t else None,
                'rotor_saturation': self.max_saturation_fraction * t if t else None}


def terminal_tolerance_m() -> float:
    """The planner's terminal tolerance (38e): the smallest flight tolerance allowed."""
    from isac_planner.options import PlannerOptions
    return float(PlannerOptions().terminal_tol_m)


def bounds_from_params(params: Mapping[str, Any], source: str = 'params') -> FlightBounds:
    """The bounds of a merged params mapping (``isac_mission: ros__parameters: {...}``), checked:
    a tolerance below the planner's terminal tolerance or a fraction outside [0, 1] is refused."""
    body = params.get(SECTION) if isinstance(params, Mapping) else None
    body = body.get('ros__parameters') if isinstance(body, Mapping) else None
    if not isinstance(body, Mapping):
        raise VerdictError(f'{source}: no `{SECTION}: ros__parameters:` section (the flight bounds)')
    values = {}
    for name in FlightBounds.__dataclass_fields__:
        v = body.get(name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise VerdictError(f'{source}: {SECTION}.{name} must be a finite number, got {v!r}')
        values[name] = float(v)
    b = FlightBounds(**values)
    tol = terminal_tolerance_m()
    if b.flight_tolerance_m < tol:
        raise VerdictError(f'{source}: {SECTION}.flight_tolerance_m {b.flight_tolerance_m:g} m is below the '
                           f"planner's terminal tolerance terminal_tol_m {tol:g} m (a flight is held at least "
                           'as loosely as its plan)')
    for name in ('max_below_threshold_fraction', 'max_saturation_fraction'):
        if not 0.0 <= getattr(b, name) <= 1.0:
            raise VerdictError(f'{source}: {SECTION}.{name} must be in [0, 1], got {getattr(b, name):g}')
    return b


def default_params_path() -> Path:
    """isac_bringup's ``config/mission.yaml`` (:func:`isac_common.share.mission_params_path`: by
    package name, not imported; isac_analysis sits below isac_bringup)."""
    from isac_common.share import mission_params_path
    return mission_params_path()


def default_bounds() -> FlightBounds:
    """The shipped defaults (config/mission.yaml)."""
    from isac_common.files import read_mapping

    path = default_params_path()
    return bounds_from_params(read_mapping(path, what='default params file'), str(path))


def bounds_of_run(params_file: Path) -> tuple[FlightBounds, Optional[str]]:
    """The bounds a run was flown with (its params.yaml), or the defaults and why."""
    from isac_common.files import read_mapping
    if not Path(params_file).is_file():
        return default_bounds(), f'no {params_file}: the flight is judged against the default bounds'
    try:
        return bounds_from_params(read_mapping(params_file, what='params file', allow_empty=True),
                                  str(params_file)), None
    except InputError as exc:
        return default_bounds(), f'{exc}: the flight is judged against the default bounds'


def judge(measured: Mapping[str, Any], bounds: FlightBounds, only: Optional[Iterable[str]] = None) -> dict[str, Any]:
    """The verdict of one flight from its metrics (``measured``: metrics.json fields, with
    ``horizon_s``). ``only``: judge these bounds (the rest listed as not judged)."""
    names = list(BOUNDS) if only is None else [n for n in BOUNDS if n in set(only)]
    allowed = bounds.allowed(measured.get('horizon_s'))
    rows: dict[str, dict[str, Any]] = {}
    for name in names:
        field, unit = BOUNDS[name]
        value, limit = measured.get(field), allowed[name]
        value = float(value) if isinstance(value, (int, float)) and math.isfinite(value) else None
        held = value is not None and limit is not None and value <= limit
        rows[name] = {'measured': value, 'allowed': limit, 'unit': unit, 'held': held}
    held = all(r['held'] for r in rows.values())
    rescue = measured.get('rescue') if isinstance(measured.get('rescue'), Mapping) else {}
    return {'held': held, 'status': 'done' if held else 'completed with violations',
            'bounds': rows, 'not_judged': [n for n in BOUNDS if n not in rows],
            'parameters': asdict(bounds), 'horizon_s': measured.get('horizon_s'),
            # the planner said the goal could no longer be reached (the bounds above judge the flight)
            'rescue_infeasible': list(rescue.get('infeasible_reasons') or [])}


def _amount(value: Optional[float], unit: str) -> str:
    return 'unknown' if value is None else f'{value:.3g} {unit}'


def describe(verdict: Mapping[str, Any]) -> str:
    """One line: ``done`` or ``completed with violations: <each bound, measured vs allowed>``."""
    broken = [f"{name.replace('_', ' ')} {_amount(r['measured'], r['unit'])} vs allowed "
              f"{_amount(r['allowed'], r['unit'])}"
              for name, r in verdict['bounds'].items() if not r['held']]
    line = verdict['status'] + (': ' + '; '.join(broken) if broken else '')
    for why in (verdict.get('rescue_infeasible') or [])[:1]:      # what the planner knew before the end
        line += f'; rescue re-plan infeasible: {why}' if broken else f' (rescue re-plan infeasible: {why})'
    if verdict.get('not_judged'):
        line += f" ({', '.join(n.replace('_', ' ') for n in verdict['not_judged'])}: not judged)"
    return line
