"""Schemes of Algorithm 1 as plugins: one :class:`SchemeSpec` per scheme, found through the Python
entry points of group ``isac.schemes`` (docs/ARCHITECTURE.md, "How to add ... a scheme").

A scheme is one module exporting one spec (``isac_planner/schemes/p0.py``, ``p1.py``, ``p2.py`` here;
any installed distribution may declare more) and one entry point ``NAME = package.module:SPEC``.
Everything that lists or branches on schemes (the planner, its node, the replan session, the
mission/study/sweep CLIs, the figures) asks this registry; no other module names a scheme.

This module is light on purpose (no numpy, no solver): listing the names reads the distributions'
metadata only; a spec's module is imported when the spec is first asked for.
"""
from __future__ import annotations

import functools
import importlib.metadata
from dataclasses import dataclass
from typing import Any, Callable, Optional

from isac_common import plugins

__all__ = ['GROUP', 'DEFAULT_SCHEME', 'SchemeError', 'PlotStyle', 'ReplanSupport', 'SchemeSpec', 'names',
           'get', 'specs', 'check_name', 'clear_cache']

GROUP = 'isac.schemes'
# The one default scheme of the product (planner node, plan(); mission.yaml's planner.scheme equals it,
# tests/test_architecture.py checks).
DEFAULT_SCHEME = 'P2'


class SchemeError(ValueError):
    """An unknown scheme, or a scheme plugin that cannot be loaded (one-line message)."""


@dataclass(frozen=True)
class PlotStyle:
    """How the figures draw a scheme: ``colour`` a name of ``isac_analysis.figstyle.PALETTE``
    (the figures' one palette) or any matplotlib colour; ``draw_order``: compare figures draw
    lower numbers first (at the bottom), so that no run hides another."""

    colour: str
    marker: str
    linestyle: str
    label: str
    draw_order: int = 10


@dataclass(frozen=True)
class ReplanSupport:
    """How a scheme replans online (receding horizon, :mod:`isac_planner.replan_session`).

    ``auto_disturbance``: what ``replan_disturbance: auto`` means for it ('estimate' or 'none');
    ``estimate_refused``: why ``replan_disturbance: estimate`` cannot work for it ('' if it can);
    ``tail_tracker``: revisions' tails fly back onto revision 0 (:func:`isac_planner.receding.tail_tracker`);
    ``auto_rescue``: whether ``rescue_mode: auto`` rescues its flights (:mod:`isac_planner.rescue`)."""

    auto_disturbance: str
    estimate_refused: str = ''
    tail_tracker: bool = False
    auto_rescue: bool = False


@dataclass(frozen=True)
class SchemeSpec:
    """One scheme of Algorithm 1.

    ``model``: the vehicle model id (a registered :mod:`uav_dynamics_sim.vehicle_models` id), None
    for a model-free scheme; ``initial_state(scenario)``: its initial state (38d) (None: model-free);
    ``build(scenario, options)``: the :class:`isac_planner.algorithm1.Scheme` that
    :func:`isac_planner.plan` runs -- its ``initial()`` makes the initial guess;
    ``replan``: how it replans online, None if it cannot; ``style``: how the figures draw it."""

    name: str
    description: str
    model: Optional[str]
    initial_state: Optional[Callable[[Any], Any]]
    build: Callable[[Any, Any], Any]
    replan: Optional[ReplanSupport]
    style: PlotStyle

    def vehicle(self, scn: Any) -> tuple[Any, Any]:
        """(vehicle model, initial state (38d)) of this scheme for scenario ``scn``."""
        if self.model is None or self.initial_state is None:
            raise SchemeError(f'scheme {self.name!r} has no vehicle model')
        import numpy as np
        from uav_dynamics_sim import vehicle_models
        spec = vehicle_models.get(self.model)
        x0 = np.asarray(self.initial_state(scn), float)
        if x0.shape != (spec.nx,):
            raise SchemeError(f'scheme {self.name!r}: initial state of {x0.size} values for vehicle model '
                              f'{spec.id!r} (state {", ".join(spec.state)})')
        return spec.make(scn.vehicle_params()), x0


@functools.lru_cache(maxsize=None)
def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    return plugins.entry_points(GROUP, 'scheme', SchemeError)


def names() -> tuple[str, ...]:
    """The installed schemes' names, sorted (from the metadata only: no plugin is imported)."""
    return tuple(_entry_points())


def check_name(name: str) -> str:
    """``name`` if a scheme of that name is installed, else SchemeError (one line)."""
    if name not in _entry_points():
        raise SchemeError(f'unknown scheme {name!r} (known: {", ".join(names()) or "none installed"})')
    return name


@functools.lru_cache(maxsize=None)
def get(name: str) -> SchemeSpec:
    """The spec of scheme ``name`` (its plugin imported once; a failure is not cached)."""
    ep = _entry_points()[check_name(name)]
    try:
        spec = ep.load()
    except Exception as exc:
        raise SchemeError(f'scheme {name!r}: its plugin {ep.value} failed to load: '
                          f'{type(exc).__name__}: {exc}'.replace('\n', ' ')) from exc
    if not isinstance(spec, SchemeSpec):
        raise SchemeError(f'scheme {name!r}: {ep.value} is a {type(spec).__name__}, not a SchemeSpec')
    if spec.name != name:
        raise SchemeError(f'scheme {name!r}: {ep.value} is the spec of {spec.name!r}')
    if spec.model is not None:
        from uav_dynamics_sim import vehicle_models      # metadata only: the model's module loads when flown
        try:
            vehicle_models.check_id(spec.model)
        except vehicle_models.VehicleModelError as exc:
            raise SchemeError(f'scheme {name!r}: {exc}') from exc
    return spec


def specs(strict: bool = True) -> tuple[SchemeSpec, ...]:
    """Every installed scheme's spec, in name order (imports every plugin); ``strict=False`` leaves
    out a plugin that fails to load (for messages that only list alternatives)."""
    out = []
    for n in names():
        try:
            out.append(get(n))
        except SchemeError:
            if strict:
                raise
    return tuple(out)


def clear_cache() -> None:
    """Forget the entry points read and the specs loaded (after sys.path changed)."""
    _entry_points.cache_clear()
    get.cache_clear()
