"""Control-parametrised trajectory optimisation (P1 3-DoF, P2 6-DoF) with the exact penalty method,
Algorithm 1 and the P0 benchmark (plain modules, no rclpy); the planner node lives in planner_node.py.

Entry point: :func:`plan(scenario, scheme, options, beamform, on_progress) -> PlanResult`; the
schemes are plugins (:mod:`isac_planner.schemes`).  The names below are imported on first use, so
that a light submodule (the scheme registry, read by the command lines) does not pull in the solvers.
"""
from __future__ import annotations

from typing import Any

_EXPORTS = {'plan': '.planner', 'PlannerOptions': '.options', 'PenaltyOptions': '.options',
            'PlanResult': '.results', 'PlannerProgress': '.results', 'FineTrajectory': '.results',
            'ConstraintReport': '.results'}

__all__ = list(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    import importlib
    value = getattr(importlib.import_module(_EXPORTS[name], __name__), name)
    globals()[name] = value
    return value
