"""Validators of every message a node takes from the graph (subscriptions, service requests
and responses), shared by the nodes so that each check has one home.

Every validator takes the message (any object with the fields of the isac_msgs / nav_msgs
type; no rclpy import here), checks sizes against :class:`~isac_common.limits.Limits`
*before* building arrays from them, and either returns what the caller needs (e.g. the beam
arrays) or raises :class:`MessageError` (an :class:`~isac_common.errors.InputError`) with one
line naming the field. Nothing else escapes: a node passes its message through
:meth:`DropLog.admit`, which drops it on InputError (logging the first drop per topic and
counting the rest, so a flood of bad messages cannot flood the log either).

Checks: NaN/inf anywhere the node computes with; array lengths that match the declared
sizes (``w`` is M x N, ``G_d`` N x N, eq. (3)); slot indices and slot counts consistent
with the scenario (P slots of (39)); known control models (the registered vehicle models'
sizes, passed in by the caller: ``uav_dynamics_sim.vehicle_models.profile_sizes()``, or ``none``);
strictly increasing times.
"""
from __future__ import annotations

import math
from typing import Any, Callable, Mapping, Optional, Sequence, TypeVar

import numpy as np

from .errors import InputError
from .limits import DEFAULT_LIMITS, LimitError, Limits
from .vehicle import PLANT_MODEL

__all__ = ['MessageError', 'DropLog', 'DROPPED', 'finite', 'odometry_position', 'odometry_state',
           'applied_control', 'slot_beams',
           'beamforming_schedule', 'solve_request', 'slot_fields', 'solve_response', 'user_reports', 'user_positions', 'scenario_sizes',
           'waypoints', 'control_profile', 'NO_MODEL']

NO_MODEL = 'none'         # the control profile of a model-free plan (P0): no controls
_PLANT_CONTROLS = 3       # (u1, u2, u3) of (34): the plant's ControlInput
MAX_GAIN_MARGIN = 10.0   # a relative margin of (12) beyond 10 dB is a mistake, not a design


class MessageError(InputError):
    """A message a node refuses; ``field`` names the offending field."""


def _num(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def finite(name: str, values: Any) -> None:
    """Raise MessageError unless ``values`` (a number or a sequence of numbers) is all finite."""
    if _num(values):
        if not math.isfinite(float(values)):
            raise MessageError(f'{values} is not finite', field=name)
        return
    for i, v in enumerate(values):
        if not _num(v):
            raise MessageError(f'entry {i} is not a number ({type(v).__name__})', field=name)
        if not math.isfinite(float(v)):
            raise MessageError(f'entry {i} is {v} (not finite)', field=name)


def _point(name: str, p: Any, z: bool = True) -> tuple[float, float, float]:
    try:
        xyz = (p.x, p.y, p.z) if z else (p.x, p.y, 0.0)
    except AttributeError:
        raise MessageError(f'not a point ({type(p).__name__})', field=name) from None
    finite(name, xyz)
    return float(xyz[0]), float(xyz[1]), float(xyz[2])


def _count(name: str, v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
        raise MessageError(f'expected a count, got {v!r}', field=name)
    return int(v)


def _stamp_ok(name: str, stamp: Any) -> None:
    try:
        sec, nsec = stamp.sec, stamp.nanosec
    except AttributeError:
        raise MessageError('no stamp', field=name) from None
    if not (isinstance(sec, (int, np.integer)) and isinstance(nsec, (int, np.integer))) or not 0 <= nsec < 10**9:
        raise MessageError(f'invalid stamp ({sec!r} s, {nsec!r} ns)', field=name)


def odometry_position(msg: Any) -> tuple[float, float]:
    """(x, y) of a nav_msgs/Odometry whose stamp and position are valid."""
    try:
        header, pose = msg.header, msg.pose.pose
    except AttributeError:
        raise MessageError('not an odometry message', field='pose') from None
    _stamp_ok('header.stamp', header.stamp)
    x, y, _ = _point('pose.pose.position', pose.position)
    return x, y


def odometry_state(msg: Any) -> tuple[float, float]:
    """:func:`odometry_position`, and the orientation and twist finite (the state (33) of a
    disturbance observer's sample); returns (x, y)."""
    xy = odometry_position(msg)
    try:
        o, tw = msg.pose.pose.orientation, msg.twist.twist
        finite('pose.pose.orientation', (o.x, o.y, o.z, o.w))
        finite('twist.twist', (tw.linear.x, tw.linear.y, tw.angular.x, tw.angular.y, tw.angular.z))
    except AttributeError:
        raise MessageError('not an odometry message', field='twist') from None
    return xy


def applied_control(msg: Any) -> list[float]:
    """The (u1, u2, u3) of an isac_msgs/ControlInput of the plant's model (34), all finite."""
    try:
        model, values = msg.model, msg.values
    except AttributeError:
        raise MessageError('not a control message', field='values') from None
    if model != PLANT_MODEL or len(values) != _PLANT_CONTROLS:
        raise MessageError(f'expected model {PLANT_MODEL} with {_PLANT_CONTROLS} values, got {model!r} with '
                           f'{len(values)}', field='values')
    finite('values', list(values))
    return [float(v) for v in values]


def slot_beams(msg: Any, num_antennas: int | None = None, num_users: int | None = None,
               num_slots: int | None = None, limits: Limits = DEFAULT_LIMITS,
               field: str = '') -> tuple[np.ndarray, np.ndarray]:
    """(w (M, N), G_d (N, N)) complex arrays of an isac_msgs/SlotBeamforming.

    The declared N, M must match ``num_antennas``/``num_users`` when given, and be within
    ``limits`` before any array is sized from them; ``slot`` must be below ``num_slots``."""
    pre = f'{field}.' if field else ''
    try:
        n, k, slot = _count(pre + 'num_antennas', msg.num_antennas), _count(pre + 'num_users', msg.num_users), msg.slot
        arrays = {name: getattr(msg, name) for name in ('w_real', 'w_imag', 'gd_real', 'gd_imag')}
    except AttributeError as exc:
        raise MessageError(f'not a SlotBeamforming ({exc})', field=field) from None
    if n < 1:
        raise MessageError('must be positive', field=pre + 'num_antennas')
    if num_antennas is not None and n != num_antennas:
        raise MessageError(f'{n} antennas; the scenario has N = {num_antennas}', field=pre + 'num_antennas')
    if num_users is not None and k != num_users:
        raise MessageError(f'{k} users; the scenario has M = {num_users}', field=pre + 'num_users')
    try:
        limits.check('max_antennas', pre + 'num_antennas', n)
        limits.check('max_users', pre + 'num_users', k)
    except LimitError as exc:
        raise MessageError(exc.detail, field=exc.field) from None
    slot = _count(pre + 'slot', slot)
    if num_slots is not None and slot >= num_slots:
        raise MessageError(f'slot {slot} of a {num_slots}-slot scenario', field=pre + 'slot')
    for name, size in (('w_real', k * n), ('w_imag', k * n), ('gd_real', n * n), ('gd_imag', n * n)):
        if len(arrays[name]) != size:
            raise MessageError(f'{len(arrays[name])} values, expected {size}', field=pre + name)
    try:
        w = (np.asarray(arrays['w_real'], float) + 1j * np.asarray(arrays['w_imag'], float)).reshape(k, n)
        gd = (np.asarray(arrays['gd_real'], float) + 1j * np.asarray(arrays['gd_imag'], float)).reshape(n, n)
    except (TypeError, ValueError, OverflowError):
        raise MessageError('beam values are not numbers', field=pre + 'w_real') from None
    if not (np.all(np.isfinite(w)) and np.all(np.isfinite(gd))):
        raise MessageError('beams contain NaN or inf', field=pre + ('w_real' if not np.all(np.isfinite(w)) else 'gd_real'))
    return w, gd


def beamforming_schedule(msg: Any, num_antennas: int, num_users: int, num_slots: int,
                         limits: Limits = DEFAULT_LIMITS) -> list[tuple[np.ndarray, np.ndarray]]:
    """The (w, G_d) of every slot of an isac_msgs/BeamformingSchedule: exactly ``num_slots``
    slots, in order (slot i has index i), each valid for the scenario's N, M; a plan revision
    (``revision`` > 0) has the slots first_slot .. num_slots - 1 (index first_slot + i at i)."""
    try:
        slots = msg.slots
        first = int(getattr(msg, 'first_slot', 0)) if int(getattr(msg, 'revision', 0)) > 0 else 0
    except AttributeError:
        raise MessageError('not a BeamformingSchedule', field='slots') from None
    if len(slots) > limits.max_slots:
        raise MessageError(LimitError('slots', len(slots), 'max_slots', limits.max_slots).detail, field='slots')
    if not 0 <= first < num_slots:
        raise MessageError(f'first_slot {first} outside 0 .. {num_slots - 1}', field='first_slot')
    if len(slots) != num_slots - first:
        raise MessageError(f'{len(slots)} slots; the scenario has P = {num_slots}'
                           + (f' (from first_slot {first}: {num_slots - first})' if first else ''), field='slots')
    out = []
    for i, s in enumerate(slots):
        out.append(slot_beams(s, num_antennas, num_users, num_slots, limits, field=f'slots[{i}]'))
        if int(s.slot) != first + i:
            raise MessageError(f'index {s.slot} at position {i} (slots must be in order)', field=f'slots[{i}].slot')
    return out


def scenario_sizes(m: Any, limits: Limits = DEFAULT_LIMITS, field: str = 'scenario') -> None:
    """Sizes of an isac_msgs/Scenario (e.g. a service's override) against ``limits``, before
    anything is built from it."""
    try:
        limits.check_scenario_sizes(num_antennas=m.num_antennas, num_users=len(m.users),
                                    num_targets=len(m.targets), num_slots=m.num_slots,
                                    horizon_s=m.horizon_s if _num(m.horizon_s) else None)
    except LimitError as exc:
        raise LimitError(f'{field}.{exc.field}', exc.value, exc.limit_name, exc.limit) from None
    except AttributeError:
        raise MessageError('not a Scenario message', field=field) from None


def solve_request(req: Any, num_antennas: int, num_users: int, limits: Limits = DEFAULT_LIMITS) -> None:
    """An isac_msgs/srv/SolveBeamforming request: position count within
    ``max_positions_per_request`` (first: nothing is looked at before), finite positions,
    optional per-position lists of the right lengths, warm starts for the scenario's N, M."""
    n = len(req.positions)
    limits.check('max_positions_per_request', 'positions', n)
    if n == 0:
        raise MessageError('no positions given', field='positions')
    for i, p in enumerate(req.positions):
        try:
            _point(f'positions[{i}]', p)
        except MessageError as exc:
            raise MessageError(f'position {i} is not finite ({exc.detail})', field='positions') from None
    margin = float(getattr(req, 'gain_margin', -1.0))
    if not math.isfinite(margin) or margin > MAX_GAIN_MARGIN:
        raise MessageError(f'gain_margin {margin!r}: expected a finite relative margin <= {MAX_GAIN_MARGIN:g} '
                           '(< 0: the server default)', field='gain_margin')
    pps = max(1, int(getattr(req, 'positions_per_slot', 0)))
    if n % pps:
        raise MessageError(f'{n} positions are not a whole number of slots of {pps}', field='positions_per_slot')
    n = n // pps    # slots: warm starts and slot times are one per slot
    if req.warm_start and len(req.warm_start) != n:
        raise MessageError(f'{len(req.warm_start)} entries for {n} slots (give none or one each)',
                           field='warm_start')
    for i, ws in enumerate(req.warm_start):
        if ws.num_antennas == 0 and not ws.w_real:
            continue  # an empty entry: no warm start for this position
        try:
            slot_beams(ws, num_antennas, num_users, limits=limits)
        except MessageError as exc:
            raise MessageError(f'warm_start {i}: {exc}', field='warm_start') from None
    for name in ('slot_start_s', 'slot_end_s'):
        values = getattr(req, name)
        if len(values) not in (0, n):
            raise MessageError(f'{len(values)} entries for {n} slots', field=name)
        finite(name, values)
    slot_fields(req, n, num_users, limits)


def slot_fields(req: Any, num_slots: int, num_users: int, limits: Limits = DEFAULT_LIMITS) -> None:
    """The optional per-slot world of a SolveBeamforming request (issue 26): ``slot_users`` and
    ``slot_user_weights`` empty or M per slot (finite; weights >= 0 with at least one user present
    in every slot); ``slot_target_counts`` empty or one per slot (each within ``max_targets``),
    summing to ``len(slot_targets)``, one finite threshold >= 0 per point.  Lengths are checked
    before anything is read."""
    users = getattr(req, 'slot_users', [])
    wts = getattr(req, 'slot_user_weights', [])
    counts = getattr(req, 'slot_target_counts', [])
    targets = getattr(req, 'slot_targets', [])
    th = getattr(req, 'slot_target_thresholds_w', [])
    for name, values in (('slot_users', users), ('slot_user_weights', wts)):
        if len(values) not in (0, num_users * num_slots):
            raise MessageError(f'{len(values)} entries; expected none or M x slots = {num_users} x {num_slots}',
                               field=name)
    if len(counts) not in (0, num_slots):
        raise MessageError(f'{len(counts)} entries for {num_slots} slots (give none or one each)',
                           field='slot_target_counts')
    if not counts and (targets or th):
        raise MessageError('slot_targets given without slot_target_counts', field='slot_targets')
    total = 0
    for i, c in enumerate(counts):
        c = _count(f'slot_target_counts[{i}]', c)
        try:
            limits.check('max_targets', f'slot_target_counts[{i}]', c)
        except LimitError as exc:
            raise MessageError(exc.detail, field=exc.field) from None
        total += c
    if len(targets) != total:
        raise MessageError(f'{len(targets)} points; slot_target_counts sum to {total}', field='slot_targets')
    if len(th) != total:
        raise MessageError(f'{len(th)} thresholds for {total} points', field='slot_target_thresholds_w')
    for i, p in enumerate(users):
        _point(f'slot_users[{i}]', p, z=False)
    for i, p in enumerate(targets):
        _point(f'slot_targets[{i}]', p, z=False)
    finite('slot_user_weights', wts)
    finite('slot_target_thresholds_w', th)
    if any(v < 0 for v in wts):
        raise MessageError('weights must be >= 0 (0: user absent in the slot)', field='slot_user_weights')
    if any(v < 0 for v in th):
        raise MessageError('thresholds must be >= 0', field='slot_target_thresholds_w')
    for k in range(num_slots if wts else 0):
        if not any(v > 0 for v in wts[k * num_users:(k + 1) * num_users]):
            raise MessageError(f'slot {k} has no user present (all weights 0)', field='slot_user_weights')


def solve_response(resp: Any, num_positions: int, num_antennas: int, num_users: int,
                   num_targets: int, limits: Limits = DEFAULT_LIMITS) -> None:
    """A SolveBeamforming response as a client uses it: one slot per position, beams for the
    scenario's N, M, M rates and J gains, all finite."""
    slots = resp.slots
    if len(slots) != num_positions:
        raise MessageError(f'{len(slots)} slots for {num_positions} positions: {resp.message}', field='slots')
    for i, s in enumerate(slots):
        slot_beams(s, num_antennas, num_users, limits=limits, field=f'slots[{i}]')
        for name, size in (('user_rates', num_users), ('target_gains_w', num_targets)):
            values = getattr(s, name)
            if len(values) != size:
                raise MessageError(f'{len(values)} values, expected {size}', field=f'slots[{i}].{name}')
            finite(f'slots[{i}].{name}', values)
        finite(f'slots[{i}].weighted_sum_rate', s.weighted_sum_rate)
        finite(f'slots[{i}].power_w', s.power_w)


def _increasing(name: str, t: Sequence[float]) -> None:
    for i in range(1, len(t)):
        if not t[i] > t[i - 1]:
            raise MessageError(f'not strictly increasing (t[{i - 1}] = {t[i - 1]}, t[{i}] = {t[i]})', field=name)


def waypoints(msg: Any, limits: Limits = DEFAULT_LIMITS, max_samples: int = 10_000_000) -> None:
    """An isac_msgs/Waypoints that can be flown: >= 2 finite, strictly increasing times over
    at most ``max_horizon_s``; one position per time; velocity/acceleration/attitude empty or
    one per time; all finite."""
    t = msg.t
    n = len(t)
    if n > max_samples:
        raise MessageError(f'{n} samples, more than {max_samples}', field='t')
    if n < 2:
        raise MessageError(f'{n} points; at least 2 are needed', field='t')
    for name in ('position', 'velocity', 'acceleration', 'attitude'):
        k = len(getattr(msg, name))
        if k not in (0, n) or (name == 'position' and k != n):
            raise MessageError(f'{k} entries for {n} times', field=name)
    finite('t', t)
    _increasing('t', t)
    if t[-1] - t[0] > limits.max_horizon_s:
        raise LimitError('t[-1] - t[0]', t[-1] - t[0], 'max_horizon_s', limits.max_horizon_s)
    for name in ('position', 'velocity', 'acceleration', 'attitude'):
        for i, v in enumerate(getattr(msg, name)):
            _point(f'{name}[{i}]', v)


def control_profile(msg: Any, limits: Limits = DEFAULT_LIMITS,
                    models: Optional[Mapping[str, tuple[int, int]]] = None) -> None:
    """An isac_msgs/ControlProfile (39): a known model (``none`` or a key of ``models``: id ->
    (controls per slot, state size), the registered vehicle models'), P = len(slot_times) - 1
    slots within ``max_slots``, ``values`` P x num_controls, the model's initial state size,
    finite, strictly increasing slot times."""
    model = msg.model
    models = dict(models or {})
    if model != NO_MODEL and model not in models:
        raise MessageError(f"unknown model {model!r} (known: {', '.join(sorted({NO_MODEL, *models}))})",
                           field='model')
    p = len(msg.slot_times) - 1
    if p > limits.max_slots:
        raise LimitError('slots (len(slot_times) - 1)', p, 'max_slots', limits.max_slots)
    if model != NO_MODEL:
        nu, nx = models[model]
        if p < 1:
            raise MessageError(f'{len(msg.slot_times)} slot times; at least 2 are needed', field='slot_times')
        if msg.num_controls != nu:
            raise MessageError(f'{msg.num_controls} for model {model} (expected {nu})', field='num_controls')
        if len(msg.values) != nu * p:
            raise MessageError(f'{len(msg.values)} values for {p} slots x {nu} controls', field='values')
        if len(msg.initial_state) != nx:
            raise MessageError(f'{len(msg.initial_state)} values, expected {nx} for {model}',
                               field='initial_state')
    for name in ('slot_times', 'values', 'initial_state'):
        finite(name, getattr(msg, name))
    finite('integration_step_s', msg.integration_step_s)
    if msg.integration_step_s < 0:
        raise MessageError('must be >= 0 (0: the vehicle default)', field='integration_step_s')
    _increasing('slot_times', msg.slot_times)
    if p >= 1 and msg.integration_step_s > 0:
        steps = (msg.slot_times[-1] - msg.slot_times[0]) / p / msg.integration_step_s
        if steps > limits.max_rk4_steps_per_slot:
            raise LimitError('RK4 steps per slot', f'{steps:.0f}', 'max_rk4_steps_per_slot',
                             limits.max_rk4_steps_per_slot)


_T = TypeVar('_T')


class _Dropped:
    def __repr__(self) -> str:
        return 'DROPPED'


DROPPED: Any = _Dropped()
"""What :meth:`DropLog.admit` returns for a message it dropped (a validator may return None)."""


class DropLog:
    """Drops bad messages with one log line per topic (the first), counting the rest.

    ``drop(topic, exc)`` logs ``dropped a message on TOPIC: REASON (...)`` once per topic
    through ``logger.warning`` and counts every drop; ``counts`` is {topic: drops}.
    ``admit(topic, check, msg, ...)`` is a subscription's one call: the validator's value, or
    :data:`DROPPED` (the message dropped) when it raised InputError.  A table name (relative,
    isac_common.topics) is logged and counted fully qualified in the node's ``namespace``."""

    def __init__(self, logger: Any, namespace: str = '/') -> None:
        self.logger = logger
        self.namespace = namespace
        self.counts: dict[str, int] = {}

    def drop(self, topic: str, exc: BaseException | str) -> None:
        from .topics import qualified
        topic = topic if topic.startswith('(') else qualified(topic, self.namespace)   # '(topics)': no name
        n = self.counts.get(topic, 0)
        self.counts[topic] = n + 1
        if n == 0:
            self.logger.warning(f'dropped a message on {topic}: {exc} '
                                f'(further bad messages on {topic} are dropped without a log line)')

    def admit(self, topic: str, check: Callable[..., _T], *args: Any, **kwargs: Any) -> _T:
        """``check(*args, **kwargs)`` (a validator of this module); :data:`DROPPED` when it raised
        InputError, the message then dropped as by :meth:`drop`."""
        try:
            return check(*args, **kwargs)
        except InputError as exc:
            self.drop(topic, exc)
            return DROPPED

    def summary(self) -> str:
        return ', '.join(f'{t}: {n}' for t, n in sorted(self.counts.items()))



def user_reports(msg: Any, num_users: int, limits: Limits = DEFAULT_LIMITS
                 ) -> list[tuple[int, bool, float, np.ndarray, np.ndarray]]:
    """The reports of an isac_msgs/UserReports (issue 26) as (user_id, present, report time [s of
    sim time], position (2,), covariance (2, 2)): a valid receipt stamp, at most ``max_users`` reports, ids below
    ``num_users``, valid stamps; a present user's position finite and its covariance finite,
    symmetric and positive semi-definite (an absent user's position and covariance are unset)."""
    try:
        reports, header = msg.reports, msg.header
    except AttributeError:
        raise MessageError('not a UserReports message', field='reports') from None
    _stamp_ok('header.stamp', header.stamp)
    if len(reports) > limits.max_users:
        raise MessageError(LimitError('reports', len(reports), 'max_users', limits.max_users).detail, field='reports')
    out = []
    for i, r in enumerate(reports):
        f = f'reports[{i}]'
        try:
            uid, present, stamp, cov = r.user_id, r.present, r.report_stamp, r.covariance
        except AttributeError:
            raise MessageError('not a UserReport', field=f) from None
        uid = _count(f + '.user_id', uid)
        if uid >= num_users:
            raise MessageError(f'user {uid} of a scenario with M = {num_users}', field=f + '.user_id')
        _stamp_ok(f + '.report_stamp', stamp)
        t = stamp.sec + 1e-9 * stamp.nanosec
        if not bool(present):
            out.append((uid, False, t, np.full(2, np.nan), np.full((2, 2), np.nan)))
            continue
        x, y, _ = _point(f + '.position', r.position, z=False)
        if len(cov) != 4:
            raise MessageError(f'{len(cov)} values, expected 4 (row-major 2 x 2)', field=f + '.covariance')
        finite(f + '.covariance', [float(v) for v in cov])
        c = np.asarray(cov, float).reshape(2, 2)
        if abs(c[0, 1] - c[1, 0]) > 1e-9 * max(1.0, abs(c[0, 0]) + abs(c[1, 1])) or \
                np.min(np.linalg.eigvalsh(0.5 * (c + c.T))) < -1e-9 * max(1.0, abs(c[0, 0]) + abs(c[1, 1])):
            raise MessageError('not a symmetric positive semi-definite 2 x 2 covariance', field=f + '.covariance')
        out.append((uid, True, t, np.array([x, y]), 0.5 * (c + c.T)))
    return out


def user_positions(msg: Any, num_users: int, limits: Limits = DEFAULT_LIMITS
                   ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """An isac_msgs/UserPositions (the ground truth, issue 26) as (stamp [s of sim time], ids (L,),
    present (L,), positions (L, 2), velocities (L, 2)): at most ``max_users`` entries, the four
    lists of one length, ids below ``num_users`` and distinct, all finite."""
    try:
        stamp, ids, present, pos, vel = (msg.header.stamp, msg.user_ids, msg.present, msg.positions,
                                         msg.velocities)
    except AttributeError:
        raise MessageError('not a UserPositions message', field='user_ids') from None
    _stamp_ok('header.stamp', stamp)
    n = len(ids)
    if n > limits.max_users:
        raise MessageError(LimitError('user_ids', n, 'max_users', limits.max_users).detail, field='user_ids')
    for name, values in (('present', present), ('positions', pos), ('velocities', vel)):
        if len(values) != n:
            raise MessageError(f'{len(values)} entries for {n} user_ids', field=name)
    idx = [_count(f'user_ids[{i}]', v) for i, v in enumerate(ids)]
    if any(i >= num_users for i in idx) or len(set(idx)) != n:
        raise MessageError(f'ids {idx} are not distinct users of M = {num_users}', field='user_ids')
    xy = np.array([_point(f'positions[{i}]', p, z=False)[:2] for i, p in enumerate(pos)], float).reshape(n, 2)
    v = np.array([_point(f'velocities[{i}]', p, z=False)[:2] for i, p in enumerate(vel)], float).reshape(n, 2)
    return stamp.sec + 1e-9 * stamp.nanosec, np.array(idx, int), np.array([bool(b) for b in present]), xy, v
