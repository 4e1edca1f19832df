"""The mission scene as a ``visualization_msgs/MarkerArray`` in frame ``map`` (RViz, Foxglove).

Plain message classes only (no rclpy): :func:`scene_markers` turns a :class:`SceneState` into
one complete array, so a viewer that joins late (latched topic) or seeks in a bag sees the whole
scene from any single message. Namespaces (``ns``) and ids are fixed, so each array replaces
the previous one marker by marker:

=================  ==============  ========================================================
ns                 type            content
=================  ==============  ========================================================
users              SPHERE_LIST     p_m at z = 0 (the true position when the ground truth isac/world/users
                                   is known, else the scenario's), coloured by the current rate R_m (eq. 11);
                                   a user out of the service grey
user_labels        TEXT            ``u<m> <R_m>`` (one id per user, numbered from 0)
targets            CUBE_LIST       o_j at z = 0, green if Theta_r,j >= Theta_j^th (22a), red below
sensing_area       LINE_STRIP      bounding rectangle of the targets; red if any target is below
sensing_label      TEXT            worst margin min_j 10 log10(Theta_r,j / Theta_j^th) [dB]
start_goal         SPHERE          p_I (id 0) and p_F (id 1), with TEXT labels (ids 2, 3)
plan               LINE_STRIP      the planned path (/isac/plan/path), decimated
uav                CUBE            the airframe at its odometry pose (tilt = roll/pitch)
uav_heading        ARROW           body x axis at the same pose
uav_label          TEXT            plan time, slot, tilt
beam_grid          CUBE_LIST       eq. (12) gain on the ground grid, fixed colour scale
beam_threshold     LINE_LIST       contour of the gain map at Theta_th
legend             CUBE_LIST       the colour scale as a bar beside the grid
legend_threshold   LINE_LIST       Theta_th on the bar
legend_labels      TEXT            scale ends and the threshold value (ids 0, 1, 2)
=================  ==============  ========================================================

Colours and scales: :mod:`isac_analysis.beam_map`. Header stamps are the sim time of the
sample the state describes (the BeamPatternGain it was made from).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from isac_common.scenario import Scenario
from isac_common.units import w_to_dbm

from isac_analysis import beam_map as bm

FRAME = 'map'
MAX_PATH_POINTS = 500
UAV_SIZE_M = (14.0, 14.0, 3.0)      # drawn larger than the 0.6 m airframe: the scene spans ~400 m
GRID_HEIGHT_M = 0.5
LABEL_HEIGHT_M = 8.0


@dataclass
class SceneState:
    """What the markers show at one instant; ``None`` parts are left out of the array."""

    stamp_ns: int = 0
    path_xyz: np.ndarray | None = None            # (L, 3) planned path
    uav_xyz: np.ndarray | None = None             # (3,)
    uav_quat_xyzw: np.ndarray | None = None       # (4,)
    t_plan: float | None = None                   # plan time [s]
    slot: int | None = None
    target_gains_w: np.ndarray | None = None      # (J,) Theta_r,j
    thresholds_w: np.ndarray | None = None        # (J,)
    user_rates: np.ndarray | None = None          # (M,)
    beams: tuple[np.ndarray, np.ndarray] | None = None   # (w, G_d) in force
    users_xy: np.ndarray | None = None            # (M, 2) true positions (isac/world/users); None: the scenario's
    users_present: np.ndarray | None = None       # (M,) with users_xy
    extra_label: str = ''


@dataclass(frozen=True)
class MarkerStyle:
    """Scales and sizes (the colour ranges are fixed for a mission)."""

    gain_range_dbm: tuple[float, float] = bm.GAIN_RANGE_DBM
    rate_range: tuple[float, float] = bm.RATE_RANGE
    uav_size_m: tuple[float, float, float] = UAV_SIZE_M
    legend_cells: int = 30
    grey: tuple[float, float, float, float] = field(default=(0.6, 0.6, 0.6, 1.0))


def tilt_deg(q_xyzw: Sequence[float]) -> float:
    """Angle between the body z axis and the vertical [deg] of a unit quaternion:
    cos(tilt) = 1 - 2 (q_x^2 + q_y^2)."""
    x, y = float(q_xyzw[0]), float(q_xyzw[1])
    return math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y)))))


def decimate(path: np.ndarray, max_points: int = MAX_PATH_POINTS) -> np.ndarray:
    """At most ``max_points`` rows of ``path``, evenly spaced, first and last kept."""
    path = np.asarray(path, float)
    if len(path) <= max_points:
        return path
    idx = np.unique(np.round(np.linspace(0, len(path) - 1, max_points)).astype(int))
    return path[idx]


class _Builder:
    def __init__(self, stamp_ns: int) -> None:
        from builtin_interfaces.msg import Time
        from visualization_msgs.msg import MarkerArray
        self.array = MarkerArray()
        self.stamp = Time(sec=int(stamp_ns // 10**9), nanosec=int(stamp_ns % 10**9))

    def add(self, ns: str, mid: int, mtype: int, *, position: Sequence[float] = (0.0, 0.0, 0.0),
            quat: Sequence[float] = (0.0, 0.0, 0.0, 1.0), scale: Sequence[float] = (1.0, 1.0, 1.0),
            colour: Sequence[float] = (1.0, 1.0, 1.0, 1.0), points: np.ndarray | None = None,
            colours: np.ndarray | None = None, text: str = '') -> Any:
        from visualization_msgs.msg import Marker
        m = Marker()
        m.header.frame_id = FRAME
        m.header.stamp = self.stamp
        m.ns, m.id, m.type, m.action = ns, int(mid), int(mtype), Marker.ADD
        p, o = m.pose.position, m.pose.orientation
        p.x, p.y, p.z = (float(v) for v in position)
        o.x, o.y, o.z, o.w = (float(v) for v in quat)
        m.scale.x, m.scale.y, m.scale.z = (float(v) for v in scale)
        m.color = _rgba(colour)
        if points is not None:
            m.points = [_point(r) for r in np.asarray(points, float).reshape(-1, 3)]
        if colours is not None:
            m.colors = [_rgba(c) for c in np.asarray(colours, float).reshape(-1, 4)]
        m.text = text
        self.array.markers.append(m)
        return m


def _rgba(c: Sequence[float]) -> Any:
    from std_msgs.msg import ColorRGBA
    return ColorRGBA(r=float(c[0]), g=float(c[1]), b=float(c[2]), a=float(c[3]) if len(c) > 3 else 1.0)


def _point(r: Sequence[float]) -> Any:
    from geometry_msgs.msg import Point
    return Point(x=float(r[0]), y=float(r[1]), z=float(r[2]))


def _ground(xy: np.ndarray, z: float = 0.0) -> np.ndarray:
    xy = np.asarray(xy, float).reshape(-1, 2)
    return np.column_stack([xy, np.full(len(xy), z)])


def scene_markers(scn: Scenario, grid: bm.GroundGrid, state: SceneState,
                  style: MarkerStyle = MarkerStyle()) -> Any:
    """The complete MarkerArray of ``state`` (see the module table)."""
    from visualization_msgs.msg import Marker
    b = _Builder(state.stamp_ns)
    th_w = np.asarray(state.thresholds_w if state.thresholds_w is not None else scn.gain_thresholds_w, float)

    # users, coloured by rate (grey before the first rates)
    m_users = len(scn.users)
    users, present = np.asarray(scn.users, float)[:, :2], np.ones(m_users, bool)
    if state.users_xy is not None and np.shape(state.users_xy) == (m_users, 2) \
            and np.all(np.isfinite(state.users_xy)):   # the scene is measurement: where the users are
        users = np.asarray(state.users_xy, float)
        if state.users_present is not None and np.shape(state.users_present) == (m_users,):
            present = np.asarray(state.users_present, bool)
    rates = None if state.user_rates is None or len(state.user_rates) != m_users else np.asarray(state.user_rates)
    ucol = bm.rate_colours(rates, style.rate_range) if rates is not None else np.tile(style.grey, (m_users, 1))
    ucol = np.where(present[:, None], ucol, np.asarray(style.grey))
    b.add('users', 0, Marker.SPHERE_LIST, scale=(9.0, 9.0, 9.0), points=_ground(users), colours=ucol)
    for i, (x, y) in enumerate(users):
        label = f'u{i}' + ((f' {rates[i]:.2f}' if rates is not None else '') if present[i] else ' (out)')
        b.add('user_labels', i, Marker.TEXT_VIEW_FACING, position=(x, y, LABEL_HEIGHT_M + 4.0),
              scale=(0.0, 0.0, 7.0), text=label)

    # targets and the sensing rectangle, by gain margin (22a)
    gains = None
    if state.target_gains_w is not None and len(state.target_gains_w) == len(scn.targets) == len(th_w):
        gains = np.asarray(state.target_gains_w, float)
    tcol = bm.margin_colours(gains, th_w) if gains is not None else np.tile(style.grey, (len(scn.targets), 1))
    b.add('targets', 0, Marker.CUBE_LIST, scale=(5.0, 5.0, 5.0), points=_ground(scn.targets), colours=tcol)
    x0, y0 = scn.targets.min(axis=0) - 4.0
    x1, y1 = scn.targets.max(axis=0) + 4.0
    below = gains is not None and bool(np.any(gains < th_w))
    rect_col = style.grey if gains is None else (bm.RED if below else bm.GREEN)
    b.add('sensing_area', 0, Marker.LINE_STRIP, scale=(1.5, 0.0, 0.0), colour=rect_col,
          points=_ground([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]], 1.0))
    if gains is not None:
        margin = float(np.min(10.0 * np.log10(np.maximum(gains, 1e-300) / np.maximum(th_w, 1e-300))))
        text = f'sensing: min margin {margin:+.2f} dB' + (' (BELOW threshold)' if below else '')
    else:
        text = 'sensing area'
    b.add('sensing_label', 0, Marker.TEXT_VIEW_FACING, position=(0.5 * (x0 + x1), y1 + 12.0, LABEL_HEIGHT_M),
          scale=(0.0, 0.0, 8.0), colour=rect_col, text=text)

    # start and goal
    for k, (name, xy) in enumerate((('start', scn.start), ('goal', scn.goal))):
        b.add('start_goal', k, Marker.SPHERE, position=(xy[0], xy[1], scn.altitude), scale=(8.0, 8.0, 8.0),
              colour=(1.0, 0.55, 0.0, 1.0))
        b.add('start_goal', k + 2, Marker.TEXT_VIEW_FACING, position=(xy[0], xy[1], scn.altitude + 12.0),
              scale=(0.0, 0.0, 8.0), text=name)

    # planned path
    if state.path_xyz is not None and len(state.path_xyz) >= 2:
        b.add('plan', 0, Marker.LINE_STRIP, scale=(1.5, 0.0, 0.0), colour=(0.2, 0.5, 1.0, 1.0),
              points=decimate(state.path_xyz))

    # the UAV with its tilt
    if state.uav_xyz is not None:
        q = state.uav_quat_xyzw if state.uav_quat_xyzw is not None else np.array([0.0, 0.0, 0.0, 1.0])
        b.add('uav', 0, Marker.CUBE, position=state.uav_xyz, quat=q, scale=style.uav_size_m,
              colour=(0.9, 0.9, 0.95, 1.0))
        b.add('uav_heading', 0, Marker.ARROW, position=state.uav_xyz, quat=q, scale=(22.0, 2.5, 2.5),
              colour=(1.0, 0.3, 0.3, 1.0))
        parts = ['UAV']
        if state.t_plan is not None:
            parts.append(f't={state.t_plan:.2f} s')
        if state.slot is not None:
            parts.append(f'slot {state.slot}')
        parts.append(f'tilt {tilt_deg(q):.1f} deg')
        if state.extra_label:
            parts.append(state.extra_label)
        b.add('uav_label', 0, Marker.TEXT_VIEW_FACING,
              position=(state.uav_xyz[0], state.uav_xyz[1], state.uav_xyz[2] + 14.0),
              scale=(0.0, 0.0, 8.0), text='  '.join(parts))

    # the beam pattern on the ground, its threshold contour, and the legend
    th_dbm = float(w_to_dbm(np.max(th_w)))
    if state.beams is not None and state.uav_xyz is not None:
        w, gd = state.beams
        dbm = bm.grid_gains_dbm(scn, grid, np.asarray(state.uav_xyz)[:2], w, gd)
        col = bm.gain_colours(dbm, style.gain_range_dbm).reshape(-1, 4)
        col[:, 3] = 0.85
        cell = grid.cell_m
        b.add('beam_grid', 0, Marker.CUBE_LIST, position=(0.0, 0.0, -GRID_HEIGHT_M),
              scale=(cell, cell, GRID_HEIGHT_M), points=_ground(grid.points), colours=col)
        segs = []
        for line in bm.threshold_contour(grid, dbm, th_dbm):
            segs.extend([line[i], line[i + 1]] for i in range(len(line) - 1))
        if segs:
            b.add('beam_threshold', 0, Marker.LINE_LIST, scale=(1.2, 0.0, 0.0), colour=(1.0, 1.0, 1.0, 1.0),
                  points=_ground(np.asarray(segs).reshape(-1, 2), 0.3))
    _legend(b, grid, th_dbm, style)
    return b.array


def _legend(b: _Builder, grid: bm.GroundGrid, th_dbm: float, style: MarkerStyle) -> None:
    """The fixed gain colour scale as a vertical bar right of the grid, Theta_th ticked."""
    from visualization_msgs.msg import Marker
    x0, x1, y0, y1 = grid.extent
    n = style.legend_cells
    lo, hi = style.gain_range_dbm
    h = (y1 - y0) / n
    levels = lo + (hi - lo) * (np.arange(n) + 0.5) / n
    xs = np.full(n, x1 + 20.0)
    ys = y0 + h * (np.arange(n) + 0.5)
    b.add('legend', 0, Marker.CUBE_LIST, scale=(12.0, h, GRID_HEIGHT_M),
          points=_ground(np.column_stack([xs, ys])), colours=bm.gain_colours(levels, style.gain_range_dbm))
    y_th = y0 + (y1 - y0) * (min(max(th_dbm, lo), hi) - lo) / (hi - lo)
    b.add('legend_threshold', 0, Marker.LINE_LIST, scale=(1.5, 0.0, 0.0), colour=(1.0, 0.1, 0.1, 1.0),
          points=_ground([[x1 + 10.0, y_th], [x1 + 30.0, y_th]], 0.5))
    for k, (y, text) in enumerate(((y0, f'{lo:.0f} dBm'), (y1, f'{hi:.0f} dBm'),
                                   (y_th, f'Theta_th {th_dbm:.0f} dBm'))):
        b.add('legend_labels', k, Marker.TEXT_VIEW_FACING, position=(x1 + 55.0, y, 2.0),
              scale=(0.0, 0.0, 7.0), text=text)
