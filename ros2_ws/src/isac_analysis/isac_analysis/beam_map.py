"""The beam pattern on the ground: received beam-pattern gain (paper eq. 12) at every cell of a
fixed ground grid, its fixed colour scale, the threshold contour, and the beams in force read
back from a bag. No rclpy, no pyplot: the visualiser node, the figures and the animation share it.

Gain over the ground
    A ground point q "sees" the beams in force like a sensing target does: with the UAV at p,
    Theta_r(q) = b(p, q)^H (sum_m w_m w_m^H + G_d) b(p, q) / d(p, q)^alpha, eq. (12) with q in
    place of o_j. It is computed by :func:`isac_beamformer.channel.beam_pattern_gains` (the one
    implementation the sensing monitor uses) with the grid cells as the targets. The array is a
    vertical ULA, so b depends on d(p, q) only and the pattern is a set of rings around the
    UAV's nadir: it moves with the UAV.

Colour scales (fixed: the same for every frame, scheme and viewer)
    gain: ``GAIN_CMAP`` over ``GAIN_RANGE_DBM`` dBm, clipped; the threshold Theta_th is marked
    by a contour line and a tick on the legend. user rates: ``RATE_CMAP`` over
    ``RATE_RANGE`` bits/s/Hz.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from isac_beamformer import channel
from isac_common.scenario import Scenario, scenario_from_dict
from isac_common.units import w_to_dbm

GAIN_RANGE_DBM: tuple[float, float] = (-60.0, 0.0)   # N P_max / z_u^2 = -2.2 dBm is the most any point gets
GAIN_CMAP = 'viridis'
RATE_RANGE: tuple[float, float] = (0.0, 8.0)
RATE_CMAP = 'plasma'
DEFAULT_CELL_M = 10.0
DEFAULT_MARGIN_M = 60.0
GREEN = (0.1, 0.75, 0.2, 1.0)   # gain at or above its threshold
RED = (0.9, 0.1, 0.1, 1.0)      # below


# --------------------------------------------------------------------------- grid
@dataclass(frozen=True)
class GroundGrid:
    """Cell centres ``xs`` (nx,) and ``ys`` (ny,) of a regular grid on the ground (z = 0)."""

    xs: np.ndarray
    ys: np.ndarray

    @property
    def cell_m(self) -> float:
        return float(self.xs[1] - self.xs[0]) if len(self.xs) > 1 else DEFAULT_CELL_M

    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx): rows are y, as for ``pcolormesh(xs, ys, values)``."""
        return len(self.ys), len(self.xs)

    @property
    def points(self) -> np.ndarray:
        """Cell centres (ny * nx, 2), row-major over (y, x)."""
        gx, gy = np.meshgrid(self.xs, self.ys)
        return np.column_stack([gx.ravel(), gy.ravel()])

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) of the cell edges."""
        h = 0.5 * self.cell_m
        return float(self.xs[0] - h), float(self.xs[-1] + h), float(self.ys[0] - h), float(self.ys[-1] + h)


def scene_extent(points: Sequence[np.ndarray], margin_m: float = DEFAULT_MARGIN_M) -> tuple[float, float, float, float]:
    """Bounding box (xmin, xmax, ymin, ymax) of the given (K, >=2) point sets plus ``margin_m``."""
    xy = np.vstack([np.asarray(p, float).reshape(-1, np.shape(p)[-1])[:, :2] for p in points if np.size(p)])
    return (float(xy[:, 0].min() - margin_m), float(xy[:, 0].max() + margin_m),
            float(xy[:, 1].min() - margin_m), float(xy[:, 1].max() + margin_m))


def scenario_grid(scn: Scenario, cell_m: float = DEFAULT_CELL_M, margin_m: float = DEFAULT_MARGIN_M) -> GroundGrid:
    """The grid over the scenario's users, targets, start and goal (plus a margin): the same
    for every scheme flown in the scenario, so maps of different runs line up."""
    if not (cell_m > 0 and math.isfinite(cell_m)):
        raise ValueError(f'grid cell size must be positive, not {cell_m!r}')
    x0, x1, y0, y1 = scene_extent([scn.users, scn.targets, scn.start[None], scn.goal[None]], margin_m)
    nx, ny = max(2, int(math.ceil((x1 - x0) / cell_m))), max(2, int(math.ceil((y1 - y0) / cell_m)))
    return GroundGrid(xs=x0 + cell_m * (np.arange(nx) + 0.5), ys=y0 + cell_m * (np.arange(ny) + 0.5))


def ground_gains(scn: Scenario, uav_xy: np.ndarray, w: np.ndarray, gd: np.ndarray,
                 points: np.ndarray) -> np.ndarray:
    """Received beam-pattern gain [W] (eq. 12) at ground ``points`` (K, 2) with the UAV at
    ``uav_xy`` (2,) (scenario altitude) and beams ``w`` (M, N), ``G_d`` (N, N); shape (K,)."""
    pts = np.asarray(points, float).reshape(-1, 2)
    probe = dataclasses.replace(scn, targets=pts, gain_thresholds_w=np.zeros(len(pts)))
    return channel.beam_pattern_gains(np.asarray(uav_xy, float)[:2], w, gd, probe)


def grid_gains_dbm(scn: Scenario, grid: GroundGrid, uav_xy: np.ndarray, w: np.ndarray,
                   gd: np.ndarray) -> np.ndarray:
    """:func:`ground_gains` over ``grid`` in dBm, shape (ny, nx)."""
    return w_to_dbm(ground_gains(scn, uav_xy, w, gd, grid.points)).reshape(grid.shape)


def threshold_dbm(scn: Scenario) -> float:
    """The threshold marked on maps: the strictest Theta_j^th [dBm] (all equal in the shipped
    scenarios)."""
    return float(w_to_dbm(np.max(scn.gain_thresholds_w)))


# --------------------------------------------------------------------------- colours
def _cmap(name: str) -> Any:
    import matplotlib  # the registry only: no pyplot, no backend
    return matplotlib.colormaps[name]


def gain_colours(dbm: np.ndarray, gain_range: tuple[float, float] = GAIN_RANGE_DBM) -> np.ndarray:
    """RGBA (…, 4) of gains [dBm] on the fixed gain scale (clipped to ``gain_range``)."""
    lo, hi = gain_range
    return _cmap(GAIN_CMAP)(np.clip((np.asarray(dbm, float) - lo) / (hi - lo), 0.0, 1.0))


def rate_colours(rates: np.ndarray, rate_range: tuple[float, float] = RATE_RANGE) -> np.ndarray:
    """RGBA (…, 4) of user rates [bits/s/Hz] on the fixed rate scale."""
    lo, hi = rate_range
    return _cmap(RATE_CMAP)(np.clip((np.asarray(rates, float) - lo) / (hi - lo), 0.0, 1.0))


def margin_colours(gains_w: np.ndarray, thresholds_w: np.ndarray) -> np.ndarray:
    """(J, 4): green where the gain reaches its threshold, red below (constraint (22a))."""
    below = np.asarray(gains_w, float) < np.asarray(thresholds_w, float)
    return np.where(below[:, None], np.array(RED), np.array(GREEN))


def threshold_contour(grid: GroundGrid, dbm: np.ndarray, level_dbm: float) -> list[np.ndarray]:
    """Polylines (each (L, 2), metres) where the gain map crosses ``level_dbm``."""
    import contourpy  # matplotlib's contouring library (no pyplot)
    gen = contourpy.contour_generator(grid.xs, grid.ys, np.asarray(dbm, float))
    return [np.asarray(line, float) for line in gen.lines(level_dbm) if len(line) >= 2]


# --------------------------------------------------------------------------- bags
def scenario_from_mission(d: Mapping[str, Any]) -> Scenario:
    """A :class:`Scenario` from the analysis' scenario dict (the bag's /isac/scenario);
    the vehicle and initial states, which the channel does not use, are defaults/zeros."""
    return scenario_from_dict({
        'name': d.get('name') or 'bag', 'altitude': d['altitude'], 'num_antennas': int(d['num_antennas']),
        'p_max_w': d['p_max_w'], 'beta0': d['beta0'], 'noise_power_w': d['noise_power_w'],
        'path_loss_exponent': d['path_loss_exponent'], 'v_max': d['v_max'],
        'users': np.asarray(d['users'])[:, :2].tolist(), 'user_weights': np.asarray(d['user_weights']).tolist(),
        'targets': np.asarray(d['targets'])[:, :2].tolist(),
        'gain_thresholds_w': np.asarray(d['gain_thresholds_w']).tolist(),
        'start': list(d['start'][:2]), 'goal': list(d['goal'][:2]), 'horizon_s': d['horizon_s'],
        'num_slots': int(d['num_slots']), 'initial_state_3dof': [0.0] * 4, 'initial_state_6dof': [0.0] * 10,
    }, source='bag')


def read_beams_in_force(bag: Path, namespace: str | None = None) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Slot -> (w (M, N), G_d (N, N)) of the beams in force in flight (``isac/beamforming`` in
    ``namespace``, default the bag's own; with online beams they differ from the plan's). The
    last message of a slot wins; an undecodable or malformed one is skipped. Empty if the bag has
    none."""
    from isac_common import topics

    from .bag_io import open_reader
    from .provenance import bag_namespace
    name = topics.qualified(topics.BEAMFORMING, bag_namespace(Path(bag)) if namespace is None else namespace)
    out: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    reader = open_reader(Path(bag))
    try:
        conns = [c for c in reader.connections if c.topic == name]
        for conn, _t, raw in reader.messages(connections=conns):
            try:
                m = reader.deserialize(raw, conn.msgtype)
                n, k = int(m.num_antennas), int(m.num_users)
                w = (np.asarray(m.w_real, float) + 1j * np.asarray(m.w_imag, float)).reshape(k, n)
                gd = (np.asarray(m.gd_real, float) + 1j * np.asarray(m.gd_imag, float)).reshape(n, n)
            except Exception:  # noqa: BLE001 - one bad message must not end the figures
                continue
            out[int(m.slot)] = (w, gd)
    finally:
        reader.close()
    return out


def beams_of_mission(data: Any, in_force: Mapping[int, tuple[np.ndarray, np.ndarray]] | None
                     ) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Beams per slot: those in force in flight where recorded, else the plan's (equal in the
    default ``planned`` beam mode)."""
    beams: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    if data.schedule is not None:
        for i, (w, gd) in enumerate(zip(data.schedule['w'], data.schedule['gd'])):
            beams[i] = (np.asarray(w), np.asarray(gd))
    beams.update(in_force or {})
    return beams
