"""P1: the 3-DoF scheme -- point-mass model (13), controls (chi, delta), Algorithm 2 as the
trajectory step (:class:`isac_planner.planner.DynamicScheme`), initial controls from
:func:`isac_planner.initial.initial_controls`."""
from __future__ import annotations

from typing import Any

from . import PlotStyle, ReplanSupport, SchemeSpec

NAME = 'P1'


def _build(scn: Any, opts: Any) -> Any:
    from ..planner import DynamicScheme      # the solver stack, imported only to plan
    return DynamicScheme(scn, SPEC, opts)


SPEC = SchemeSpec(
    name=NAME, description='3-DoF model (13)', model='3dof', initial_state=lambda scn: scn.initial_state_3dof,
    build=_build,
    # a 3-DoF waypoint plan is flown by the plant's tracker: an estimated wind force in the window model
    # is countered by the feed-forward
    replan=ReplanSupport(auto_disturbance='estimate', auto_rescue=True),
    style=PlotStyle(colour='blue', marker='s', linestyle='--', label=NAME, draw_order=1))
