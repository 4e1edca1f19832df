"""P2: the 6-DoF scheme -- rigid-body model (36), rotor controls (34), Algorithm 2 as the
trajectory step (:class:`isac_planner.planner.DynamicScheme`), initial controls from
:func:`isac_planner.initial.initial_controls`."""
from __future__ import annotations

from typing import Any

from . import PlotStyle, ReplanSupport, SchemeSpec

NAME = 'P2'


def _build(scn: Any, opts: Any) -> Any:
    from ..planner import DynamicScheme      # the solver stack, imported only to plan
    return DynamicScheme(scn, SPEC, opts)


SPEC = SchemeSpec(
    name=NAME, description='6-DoF model (36)', model='6dof', initial_state=lambda scn: scn.initial_state_6dof,
    build=_build,
    replan=ReplanSupport(
        auto_disturbance='none', tail_tracker=True,
        # auto_rescue off: a 6-DoF remainder starts from the plan's attitude while the vehicle is still
        # manoeuvring back (measured: a 5 m kick rescued ended 99 m off, 0.03 m unrescued; docs/ARCHITECTURE.md, replanning)
        estimate_refused="a 6-DoF control profile carries no external force, the plant's reference would not be "
                         'the planned path (use auto or none)'),
    style=PlotStyle(colour='green', marker='^', linestyle='-.', label=NAME, draw_order=0))
