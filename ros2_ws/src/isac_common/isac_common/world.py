"""The world the vehicle flies in: the ground users' true tracks and their presence (beyond the
paper, whose users stand still; issue 26).

- :class:`WaypointTrack`: piecewise-linear through waypoints ``(t, x, y)`` with strictly increasing
  times, held constant before the first and after the last one.
- :class:`VelocityTrack`: ``p(t) = p0 + v t`` at all t (a scenario's ``velocity`` entry).
- :class:`Presence`: the intervals ``[leave, rejoin)`` when a user is out of the service (churn).
- :class:`World`: M users; ``positions(t)``, ``velocities(t)``, ``present(t)`` for one time or an
  array of times (the beamformer and planner call it per slot and per path point).
- :class:`WorldProfile`: a named, seeded generator of tracks (``static``, ``walk``, ``drive``,
  ``churn``), its numbers in ``config/worlds.yaml`` (the one home: what each one does is written
  there); :func:`build_world` makes the world of (scenario, profile, seed), deterministically from
  the seed's ``world.tracks`` stream (:mod:`isac_common.seeds`).

The users' positions of the scenario stay the take-off (planning) positions; only measurement
(metrics, viewers, the sensing monitor) reads this ground truth, the planner sees reports of it
(:mod:`isac_common.reports`). Plain module (no rclpy).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence, Union

import numpy as np

from .errors import InputError
from . import seeds

PROFILES_PATH = Path(__file__).resolve().parent / 'config' / 'worlds.yaml'
DEFAULT_WORLD = 'static'
KINDS = ('static', 'walk', 'drive', 'churn')
# the keys of each kind (all required: a profile states every number it uses)
KIND_KEYS: dict[str, tuple[str, ...]] = {
    'static': (),
    'walk': ('speed_mps', 'heading_interval_s', 'margin_m'),
    'drive': ('speed_min_mps', 'speed_max_mps', 'margin_m'),
    'churn': ('mean_present_s', 'mean_absent_s', 'min_absent_s'),
}

Times = Union[float, np.ndarray]


class WorldError(InputError):
    """A world profile or track that cannot be built (one line)."""


# -- tracks ------------------------------------------------------------------------------------
class WaypointTrack:
    """Piecewise-linear track through ``waypoints`` (K, 3) rows ``(t, x, y)``, times strictly
    increasing; held constant outside ``[t_0, t_K-1]`` (velocity 0 there)."""

    def __init__(self, waypoints: Any) -> None:
        w = np.array(waypoints, dtype=float)
        if w.ndim != 2 or w.shape[1] != 3 or w.shape[0] < 1:
            raise ValueError(f'waypoints must be rows [t, x, y], got shape {w.shape}')
        if not np.all(np.isfinite(w)):
            raise ValueError('waypoints must be finite')
        bad = np.flatnonzero(np.diff(w[:, 0]) <= 0)
        if bad.size:
            k = int(bad[0]) + 1
            raise ValueError(f'waypoint times must be strictly increasing: waypoint {k} at t = {w[k, 0]:g} '
                             f'after t = {w[k - 1, 0]:g}')
        w.setflags(write=False)
        self.waypoints = w

    @property
    def times(self) -> np.ndarray:
        return self.waypoints[:, 0]

    def position(self, t: Times) -> np.ndarray:
        """Position(s) at ``t``: (2,) for a scalar, (T, 2) for an array of T times."""
        tt = np.asarray(t, dtype=float)
        out = np.stack([np.interp(tt, self.times, self.waypoints[:, 1]),
                        np.interp(tt, self.times, self.waypoints[:, 2])], axis=-1)
        return out

    def velocity(self, t: Times) -> np.ndarray:
        """Velocity at ``t``: the slope of the segment ``[t_k, t_k+1)`` holding t, 0 outside."""
        tt = np.asarray(t, dtype=float)
        w = self.waypoints
        if w.shape[0] < 2:
            return np.zeros(tt.shape + (2,))
        slopes = np.diff(w[:, 1:], axis=0) / np.diff(w[:, 0])[:, None]
        k = np.searchsorted(w[:, 0], tt, side='right') - 1
        inside = (k >= 0) & (k < w.shape[0] - 1)
        return np.where(inside[..., None], slopes[np.clip(k, 0, w.shape[0] - 2)], 0.0)

    def to_dict(self) -> dict:
        return {'waypoints': self.waypoints.tolist()}


class VelocityTrack:
    """Constant velocity from ``origin`` at t = 0: ``p(t) = origin + velocity t`` at all t."""

    def __init__(self, origin: Any, velocity: Any) -> None:
        o, v = np.array(origin, dtype=float), np.array(velocity, dtype=float)
        if o.shape != (2,) or v.shape != (2,):
            raise ValueError('velocity must be [vx, vy]')
        if not (np.all(np.isfinite(o)) and np.all(np.isfinite(v))):
            raise ValueError('velocity must be finite')
        o.setflags(write=False)
        v.setflags(write=False)
        self.origin, self.vel = o, v

    def position(self, t: Times) -> np.ndarray:
        tt = np.asarray(t, dtype=float)
        return self.origin + tt[..., None] * self.vel

    def velocity(self, t: Times) -> np.ndarray:
        tt = np.asarray(t, dtype=float)
        return np.broadcast_to(self.vel, tt.shape + (2,)).copy()

    def to_dict(self) -> dict:
        return {'velocity': self.vel.tolist()}


Track = Union[WaypointTrack, VelocityTrack]


@dataclass(frozen=True)
class Presence:
    """Absence intervals ``[leave, rejoin)`` (A, 2), sorted, disjoint; present everywhere else."""

    absent: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    def __post_init__(self) -> None:
        a = np.array(self.absent, dtype=float).reshape(-1, 2)
        if not np.all(np.isfinite(a)) or np.any(a[:, 1] <= a[:, 0]) or np.any(a[1:, 0] < a[:-1, 1]):
            raise ValueError('absence intervals must be finite, non-empty, sorted and disjoint')
        a.setflags(write=False)
        object.__setattr__(self, 'absent', a)

    def present(self, t: Times) -> np.ndarray:
        tt = np.asarray(t, dtype=float)
        inside = (tt[..., None] >= self.absent[:, 0]) & (tt[..., None] < self.absent[:, 1])
        return ~np.any(inside, axis=-1)


ALWAYS = Presence()


class World:
    """M users: a track and a presence each. Every query takes a time ``t`` (float) or an array of
    times of any shape S: ``positions(t)`` is (M, 2) or S + (M, 2) (e.g. (P, K+1, M, 2) for P slots of
    K+1 path points); ``velocities`` the same; ``present`` (M,) or S + (M,) booleans."""

    def __init__(self, tracks: Sequence[Track], presence: Optional[Sequence[Presence]] = None,
                 profile: str = DEFAULT_WORLD, seed: int = 0) -> None:
        if not tracks:
            raise ValueError('a world needs at least one user')
        self.tracks = tuple(tracks)
        self.presence = tuple(presence) if presence is not None else (ALWAYS,) * len(self.tracks)
        if len(self.presence) != len(self.tracks):
            raise ValueError(f'{len(self.presence)} presences for {len(self.tracks)} users')
        self.profile, self.seed = profile, int(seed)

    @property
    def num_users(self) -> int:
        return len(self.tracks)

    def positions(self, t: Times) -> np.ndarray:
        """True positions [m]: (M, 2) at a time, (T, M, 2) at an array of T times."""
        return np.stack([tr.position(t) for tr in self.tracks], axis=-2)

    def velocities(self, t: Times) -> np.ndarray:
        """True velocities [m/s], shaped as :meth:`positions`."""
        return np.stack([tr.velocity(t) for tr in self.tracks], axis=-2)

    def present(self, t: Times) -> np.ndarray:
        """True where a user is in the service: (M,) at a time, (T, M) at T times."""
        return np.stack([p.present(t) for p in self.presence], axis=-1)


# -- profiles ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class WorldProfile:
    name: str
    kind: str
    description: str = ''
    values: Mapping[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {'name': self.name, 'kind': self.kind, 'description': self.description, **dict(self.values)}


def _positive(name: str, key: str, v: Any, source: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise WorldError(f'profile {name!r}: {key} must be a finite number > 0, got {v!r}', source=source)
    return float(v)


def profile_from_dict(name: str, body: Any, source: str = '') -> WorldProfile:
    """Validate one profile mapping (``kind`` and exactly the numbers of its kind)."""
    if not isinstance(body, Mapping):
        raise WorldError(f'profile {name!r} must be a mapping', source=source)
    body = dict(body)
    description = body.pop('description', '')
    kind = body.pop('kind', None)
    if kind not in KINDS:
        raise WorldError(f'profile {name!r}: kind must be one of {", ".join(KINDS)}, got {kind!r}', source=source)
    keys = KIND_KEYS[kind]
    unknown = sorted(set(body) - set(keys))
    missing = [k for k in keys if k not in body]
    if unknown or missing:
        raise WorldError(f'profile {name!r} ({kind}): ' + (f'unknown key {unknown[0]!r}' if unknown else
                         f'missing {missing[0]!r}') + f' (keys: {", ".join(keys) or "none"})', source=source)
    values = {k: _positive(name, k, body[k], source) for k in keys}
    if kind == 'drive' and values['speed_max_mps'] < values['speed_min_mps']:
        raise WorldError(f'profile {name!r}: speed_max_mps < speed_min_mps', source=source)
    return WorldProfile(name=name, kind=kind, description=str(description), values=values)


def load_world_profiles(path: Optional[Path] = None) -> dict[str, WorldProfile]:
    """All profiles of a profiles file (``profiles: {name: {...}}``; default the shipped one)."""
    from .files import read_mapping
    path = Path(path) if path is not None else PROFILES_PATH
    try:
        doc = read_mapping(path, what='world profiles file')
    except InputError as exc:
        raise WorldError(str(exc)) from None
    if set(doc) != {'profiles'} or not isinstance(doc['profiles'], Mapping):
        raise WorldError('expected `profiles: {name: {...}}`', source=str(path))
    return {str(n): profile_from_dict(str(n), b, str(path)) for n, b in doc['profiles'].items()}


def world_names() -> list[str]:
    """Names of the shipped world profiles."""
    return list(load_world_profiles())


def world_profile(name: str) -> WorldProfile:
    """A shipped profile by name (:class:`WorldError`, one line, for an unknown one)."""
    shipped = load_world_profiles()
    if name not in shipped:
        raise WorldError(f'unknown world profile {name!r} (profiles: {", ".join(shipped)})')
    return shipped[name]


# -- generators ------------------------------------------------------------------------------
def users_box(users: np.ndarray, margin_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) corners of the users' axis-aligned bounding box grown by ``margin_m``."""
    u = np.asarray(users, dtype=float)
    return u.min(axis=0) - margin_m, u.max(axis=0) + margin_m


def _walk(p0: np.ndarray, rng: np.random.Generator, horizon: float, speed: float, interval: float,
          lo: np.ndarray, hi: np.ndarray) -> WaypointTrack:
    """Constant speed, a new uniform heading every ``interval``, specular reflection at the box."""
    t, p = 0.0, p0.astype(float).copy()
    heading = rng.uniform(0.0, 2.0 * math.pi)
    v = speed * np.array([math.cos(heading), math.sin(heading)])
    rows = [(0.0, p[0], p[1])]
    next_change = interval
    while t < horizon:
        t_stop = min(next_change, horizon)
        hit = np.full(2, math.inf)
        for a in range(2):   # time to each wall the velocity points at
            if v[a] > 0:
                hit[a] = (hi[a] - p[a]) / v[a]
            elif v[a] < 0:
                hit[a] = (lo[a] - p[a]) / v[a]
        to_stop = t_stop - t
        dt = max(0.0, min(to_stop, float(hit.min())))
        p = np.clip(p + v * dt, lo, hi)
        t = t_stop if dt >= to_stop else t + dt
        if t > rows[-1][0]:
            rows.append((t, p[0], p[1]))
        v = np.where(hit <= dt + 1e-12, -v, v)    # reflect the normal component(s) at a wall; |v| stays
        if t >= t_stop and t_stop == next_change:
            heading = rng.uniform(0.0, 2.0 * math.pi)
            v = speed * np.array([math.cos(heading), math.sin(heading)])
            next_change += interval
    return WaypointTrack(rows)


def _drive(p0: np.ndarray, rng: np.random.Generator, horizon: float, vmin: float, vmax: float,
           lo: np.ndarray, hi: np.ndarray) -> WaypointTrack:
    """Back and forth along the straight road through ``p0`` cut by the box, U-turn at its ends."""
    heading = rng.uniform(0.0, math.pi)
    speed = rng.uniform(vmin, vmax)
    sense = 1.0 if rng.uniform() < 0.5 else -1.0
    d = np.array([math.cos(heading), math.sin(heading)])
    # the road's extent s in [s_lo, s_hi] around p0 (p0 + s d inside the box)
    s_lo, s_hi = -math.inf, math.inf
    for a in range(2):
        if abs(d[a]) > 1e-12:
            s1, s2 = (lo[a] - p0[a]) / d[a], (hi[a] - p0[a]) / d[a]
            s_lo, s_hi = max(s_lo, min(s1, s2)), min(s_hi, max(s1, s2))
    t, s = 0.0, 0.0
    rows = [(0.0, *(p0 + s * d))]
    while t < horizon:
        end = s_hi if sense > 0 else s_lo
        dt = min(abs(end - s) / speed, horizon - t)
        s = s + sense * speed * dt if dt < abs(end - s) / speed else end
        t += dt
        if t > rows[-1][0]:
            rows.append((t, *(p0 + s * d)))
        if s == end:
            sense = -sense           # the U-turn
    return WaypointTrack(rows)


def _churn(rng: np.random.Generator, horizon: float, mean_present: float, mean_absent: float,
           min_absent: float) -> Presence:
    t, out = 0.0, []
    while True:
        t += rng.exponential(mean_present)
        if t >= horizon:
            break
        back = t + max(min_absent, rng.exponential(mean_absent))
        out.append((t, back))
        t = back
    return Presence(np.array(out, dtype=float).reshape(-1, 2))


def static_world(users: Any) -> World:
    """Every user at its position at all t, all present (the paper's world)."""
    u = np.asarray(users, dtype=float)
    return World([WaypointTrack([[0.0, x, y]]) for x, y in u], profile=DEFAULT_WORLD)


def build_world(scenario: Any, profile: Union[str, WorldProfile] = DEFAULT_WORLD, seed: int = 0,
                horizon_s: Optional[float] = None) -> World:
    """The world of ``scenario`` (its ``users``, ``horizon_s``, optional ``user_tracks``) under
    ``profile`` (a name or a :class:`WorldProfile`) and the mission ``seed``, tracks generated for
    ``horizon_s`` (default the scenario's) and held after it. A scenario with its own
    ``user_tracks`` flies them, with the static profile only (:class:`WorldError` otherwise)."""
    prof = world_profile(profile) if isinstance(profile, str) else profile
    users = np.asarray(scenario.users, dtype=float)
    horizon = float(scenario.horizon_s if horizon_s is None else horizon_s)
    own = tuple(getattr(scenario, 'user_tracks', ()) or ())
    if own and prof.kind != 'static':
        raise WorldError(f'the scenario has its own user_tracks: world profile {prof.name!r} ({prof.kind}) '
                         'would replace them (use --world static)')
    if prof.kind == 'static':
        w = World(list(own), profile=prof.name, seed=seed) if own else static_world(users)
        w.profile, w.seed = prof.name, int(seed)
        return w
    rng = seeds.stream(seed, 'world.tracks')
    v = prof.values
    if prof.kind == 'walk':
        lo, hi = users_box(users, v['margin_m'])
        tracks = [_walk(p, rng, horizon, v['speed_mps'], v['heading_interval_s'], lo, hi) for p in users]
        return World(tracks, profile=prof.name, seed=seed)
    if prof.kind == 'drive':
        lo, hi = users_box(users, v['margin_m'])
        tracks = [_drive(p, rng, horizon, v['speed_min_mps'], v['speed_max_mps'], lo, hi) for p in users]
        return World(tracks, profile=prof.name, seed=seed)
    presence = [_churn(rng, horizon, v['mean_present_s'], v['mean_absent_s'], v['min_absent_s']) for _ in users]
    return World(static_world(users).tracks, presence, profile=prof.name, seed=seed)


def track_from_entry(entry: Any, origin: Any) -> Track:
    """A scenario ``user_tracks`` entry: ``{waypoints: [[t, x, y], ...]}`` or ``{velocity: [vx, vy]}``
    (from the user's scenario position ``origin`` at t = 0). ValueError (one line) if malformed."""
    if isinstance(entry, (WaypointTrack, VelocityTrack)):
        return entry
    if not isinstance(entry, Mapping) or len(entry) != 1 or next(iter(entry)) not in ('waypoints', 'velocity'):
        raise ValueError('each entry must be {waypoints: [[t, x, y], ...]} or {velocity: [vx, vy]}')
    (key, value), = entry.items()
    if isinstance(value, (str, bytes, Mapping)) or value is None:
        raise ValueError(f'{key} must be a numeric list')
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f'{key} must be a numeric list') from None
    if key == 'velocity':
        return VelocityTrack(origin, arr)
    return WaypointTrack(arr)


def oracle_tracks(scenario: Any, profile: Union[str, WorldProfile], seed: int) -> tuple[WaypointTrack, ...]:
    """The true future tracks of the world (scenario, profile, seed) as the scenario's own
    ``user_tracks`` (``isac mission --oracle``: the plan knows them; flown with the static profile
    on that scenario, the truth is the same world). :class:`WorldError` for a world with nothing to
    know (static) or whose users leave and join (tracks carry no presence)."""
    prof = world_profile(profile) if isinstance(profile, str) else profile
    if prof.kind == 'static':
        raise WorldError(f'world {prof.name!r} is static: the plan already knows it (nothing for an oracle)')
    w = build_world(scenario, prof, seed)
    if any(p.absent.size for p in w.presence) or prof.kind == 'churn':
        raise WorldError(f'world {prof.name!r} ({prof.kind}): users leave and join, and scenario tracks carry '
                         'no presence (no oracle of it)')
    if not all(isinstance(t, WaypointTrack) for t in w.tracks):
        raise WorldError(f'world {prof.name!r}: tracks that are not waypoints')
    return tuple(w.tracks)
