"""The paper's figures from a recorded mission (matplotlib, Agg; no display needed).

- ``trajectory.png``: planned and actual trajectories with users, targets, start and goal
  (paper Figs. 5 and 6).
- ``beam_gain.png``: received beam-pattern gain at the target nearest (500, 600) over
  mission time, with its threshold and the plan's per-slot gain (Fig. 8).
- ``user_rates.png``: every user's rate and the weighted sum rate over mission time, with
  the plan's per-slot weighted sum rate.
- ``tracking_error.png``: distance between actual and planned position over mission time.
A figure whose data is missing is skipped (metrics.json's warnings say what is missing).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use('Agg')  # headless: set before pyplot is imported
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .metrics import MissionData, mission_time, to_dbm, tracking_error  # noqa: E402


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _title(m: dict[str, Any], what: str) -> str:
    scheme = m.get('scheme') or '?'
    th = m.get('theta_th_dbm')
    th_s = f', theta_th {th:.1f} dBm' if isinstance(th, float) else ''
    return f'{what} ({scheme}{th_s})'


def trajectory(data: MissionData, m: dict[str, Any], path: Path) -> Path | None:
    if data.waypoints is None and data.odometry is None:
        return None
    fig, ax = plt.subplots(figsize=(8.5, 6))
    scn = data.scenario
    if data.waypoints is not None:
        p = data.waypoints['position']
        ax.plot(p[:, 0], p[:, 1], '--', color='tab:blue', lw=1.8, label='planned')
    if data.odometry is not None:
        p = data.odometry.values['position']
        ax.plot(p[:, 0], p[:, 1], '-', color='tab:red', lw=1.2, label='actual')
    if scn is not None:
        if len(scn['users']):
            ax.scatter(scn['users'][:, 0], scn['users'][:, 1], marker='^', s=70, color='tab:green',
                       label='users', zorder=3)
        if len(scn['targets']):
            ax.scatter(scn['targets'][:, 0], scn['targets'][:, 1], marker='x', s=30, color='k',
                       label='sensing targets', zorder=3)
            j = m.get('fig8_target')
            if j is not None:
                ax.scatter([scn['targets'][j, 0]], [scn['targets'][j, 1]], marker='o', s=90,
                           facecolors='none', edgecolors='tab:purple', label='Fig. 8 target', zorder=4)
        ax.scatter(*scn['start'][:2], marker='s', s=70, color='tab:orange', label='start', zorder=4)
        ax.scatter(*scn['goal'][:2], marker='*', s=140, color='tab:orange', label='goal', zorder=4)
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.set_aspect('equal', adjustable='datalim')
    ax.grid(alpha=0.3)
    # outside the axes: a closed trajectory leaves 'best' only the middle, over the targets
    ax.legend(loc='upper left', bbox_to_anchor=(1.02, 1.0), fontsize=8)
    ax.set_title(_title(m, 'Trajectories'))
    return _save(fig, path)


def beam_gain(data: MissionData, m: dict[str, Any], t0: float, path: Path) -> Path | None:
    g = data.gains
    if g is None or not len(g):
        return None
    j = m.get('fig8_target')
    if j is None or j >= g.values['gains'].shape[1]:
        j = int(np.argmin(g.values['gains'].min(axis=0)))  # no scenario: the weakest target
    t = mission_time(g.stamp_s, t0)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(t, to_dbm(np.maximum(g.values['gains'][:, j], 1e-300)), color='tab:blue',
            label='received (actual flight)')
    if data.schedule is not None and data.schedule['target_gains'].shape[1] > j:
        s = data.schedule
        ax.step(np.r_[s['start'], s['end'][-1:]], to_dbm(np.maximum(np.r_[s['target_gains'][:, j],
                s['target_gains'][-1:, j]], 1e-300)), where='post', color='tab:green', ls=':',
                label='planned (per slot)')
    ax.plot(t, to_dbm(g.values['thresholds'][:, j]), 'r--', label='threshold')
    ax.set_xlabel('mission time [s]')
    ax.set_ylabel('beam-pattern gain [dBm]')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(_title(m, f'Received beam-pattern gain at target {j}'))
    return _save(fig, path)


def user_rates(data: MissionData, m: dict[str, Any], t0: float, path: Path) -> Path | None:
    r = data.rates
    if r is None or not len(r):
        return None
    t = mission_time(r.stamp_s, t0)
    fig, ax = plt.subplots(figsize=(7, 4))
    ur = r.values['user_rates']
    for k in range(ur.shape[1]):
        ax.plot(t, ur[:, k], lw=1, label=f'user {k + 1}')
    ax.plot(t, r.values['wsr'], 'k', lw=1.8, label='weighted sum (actual)')
    if data.schedule is not None and len(data.schedule['wsr']):
        s = data.schedule
        ax.step(np.r_[s['start'], s['end'][-1:]], np.r_[s['wsr'], s['wsr'][-1:]], where='post',
                color='tab:gray', ls='--', label='weighted sum (planned)')
    ax.set_xlabel('mission time [s]')
    ax.set_ylabel('rate [bits/s/Hz]')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    ax.set_title(_title(m, 'User rates'))
    return _save(fig, path)


def tracking(data: MissionData, m: dict[str, Any], t0: float, path: Path) -> Path | None:
    err = tracking_error(data, t0)
    if err is None:
        return None
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(err[0], err[1], color='tab:red')
    ax.set_xlabel('mission time [s]')
    ax.set_ylabel('|actual - planned| [m]')
    ax.grid(alpha=0.3)
    rms = m.get('tracking_rms_error_m')
    ax.set_title(_title(m, 'Tracking error' + (f', RMS {rms:.3f} m' if rms is not None else '')))
    return _save(fig, path)


def make_figures(data: MissionData, metrics: dict[str, Any], outdir: Path) -> list[Path]:
    """Write every figure the data allows into ``outdir``; returns their paths."""
    outdir.mkdir(parents=True, exist_ok=True)
    t0 = float(metrics['time_alignment']['plan_start_sim_time_s'])
    made = [trajectory(data, metrics, outdir / 'trajectory.png'),
            beam_gain(data, metrics, t0, outdir / 'beam_gain.png'),
            user_rates(data, metrics, t0, outdir / 'user_rates.png'),
            tracking(data, metrics, t0, outdir / 'tracking_error.png')]
    return [p for p in made if p is not None]
