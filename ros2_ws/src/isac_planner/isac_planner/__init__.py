"""Control-parametrised trajectory optimisation (P1 3-DoF, P2 6-DoF) with the exact penalty method,
Algorithm 1 and the P0 benchmark (plain modules, no rclpy); the planner node lives in planner_node.py.

Entry point: :func:`plan(scenario, scheme, options, beamform, on_progress) -> PlanResult`.
"""
from .options import PenaltyOptions, PlannerOptions
from .results import ConstraintReport, FineTrajectory, PlannerProgress, PlanResult
from .planner import plan, SCHEMES

__all__ = ['plan', 'SCHEMES', 'PlannerOptions', 'PenaltyOptions', 'PlanResult', 'PlannerProgress',
           'FineTrajectory', 'ConstraintReport']
