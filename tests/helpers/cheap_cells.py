"""Cheap but complete mission cells for the sweep/study tests and the study benchmark: the
quick scenario, one Algorithm 1 iteration with short SQP and SCA loops, one beamformer
process. A lock-step timeout far above any planning time keeps every flight lock-stepped on
a loaded machine (a timed-out lock-step flies on, and the run would depend on the load)."""
from __future__ import annotations

import json
from pathlib import Path

import yaml

CHEAP_PARAMS = {
    'planner': {'ros__parameters': {'max_outer_iterations': 1, 'sqp_maxiter': 5}},
    'isac_beamformer': {'ros__parameters': {'max_sca_iterations': 10, 'workers': 1}},
    'plant': {'ros__parameters': {'lock_step_timeout_s': 3000.0}},
}

# metrics.json entries that depend only on the cell's configuration, compared bit for bit:
# the planner's output (deterministic for a given input: fixed slot chunks in the beamformer,
# no randomness or timing in the solvers) and the plant's own final error (the seeded plant
# flies lock-stepped on sim time). Wall times, paths and warnings are not.
PLANNED = ('scheme', 'scenario', 'theta_th_dbm', 'gain_thresholds_w', 'horizon_s', 'planned_avg_rate',
           'planned_slot_design_rate_avg', 'final_position_error_m')
# Metrics of the recorded flight (odometry, gains, rates as the recorder got them): equal too,
# but only when both runs recorded every sample. On a loaded machine the sensing monitor can
# still be working through its backlog when the mission stops the graph at the end of the
# flight, and the bag then ends early: these then depend on the load, not on the cell.
FLOWN = ('actual_avg_rate', 'actual_user_avg_rates', 'targets', 'min_gain_margin_db', 'time_below_threshold_s',
         'tracking_rms_error_m', 'tracking_max_error_m', 'max_speed_mps', 'final_position_error_odometry_m')
SAMPLED = ('/uav/odometry', '/isac/sensing/beam_pattern_gain', '/isac/comm/rates')


def complete_recording(m: dict, control_rate_hz: float = 100.0) -> bool:
    """Every control period of the horizon has its odometry, gain and rate sample in the bag."""
    n = int(round(m['horizon_s'] * control_rate_hz)) + 1
    return all(m['message_counts'].get(t) == n for t in SAMPLED)


def write_cheap_params(directory: Path) -> Path:
    path = Path(directory) / 'cheap.yaml'
    path.write_text(yaml.safe_dump(CHEAP_PARAMS))
    return path


def metrics(cell_dir: Path | str) -> dict:
    return json.loads((Path(cell_dir) / 'metrics.json').read_text())


def plant_params(cell_dir: Path | str) -> dict:
    """The plant parameters the mission of ``cell_dir`` actually ran with (its params.yaml)."""
    return yaml.safe_load((Path(cell_dir) / 'params.yaml').read_text())['plant']['ros__parameters']
