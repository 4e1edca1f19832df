"""Control-parametrised trajectory optimisation (P1 3-DoF, P2 6-DoF) with the exact penalty method, Algorithm 1 and the P0 benchmark; the planner node."""
