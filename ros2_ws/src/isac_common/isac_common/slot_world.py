"""The world of one slot as the beamformer believes it (beyond the paper: issue 26, users move,
leave and join, sensing tasks come and go): user positions p_m and weights rho_m, sensing points
q_j and thresholds Theta_j^th, held for the slot.

The paper's slot problem (P2.2n) has one fixed set of M users and J targets; here each slot may
have its own.  A user with weight 0 is absent in that slot: it gets no beam (w_m = 0) and rate 0.
The slot solver divides by rho_m (slot_solver.geometry._true_rate), so absent users are not given to it
at all: :func:`slot_scenario` builds the slot's Scenario of the present users only, and
:func:`expand_result` maps its result back to all M users (zero rows of ``w``, zero rates).  That
mapping lives here and nowhere else (isac_beamformer.world_solve puts the two around
``slot_solver.solve_slot`` / ``solve_schedule``).

No rclpy import: the nodes convert messages into a :class:`SlotWorld`.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import InputError
from .scenario import Scenario

NO_TARGET_THRESHOLD_W = 1e-20   # W (-170 dBm): the placeholder point of a slot without sensing

__all__ = ['SlotWorld', 'scenario_world', 'slot_scenario', 'expand_result', 'restrict_beams',
           'is_scenario_world', 'truth_at', 'NO_TARGET_THRESHOLD_W']


def _frozen(a: Any, shape: tuple, name: str) -> np.ndarray:
    try:
        x = np.array(a, dtype=float)
    except (TypeError, ValueError):
        raise InputError('not numbers', field=name) from None
    if x.size == 0 and len(shape) == 2:
        x = x.reshape(0, 2)
    if x.ndim != len(shape) or any(s is not None and x.shape[i] != s for i, s in enumerate(shape)):
        raise InputError(f'shape {x.shape}, expected {tuple("?" if s is None else s for s in shape)}', field=name)
    if not np.all(np.isfinite(x)):
        raise InputError('not finite', field=name)
    x.setflags(write=False)
    return x


@dataclass(frozen=True, eq=False)
class SlotWorld:
    """Users (M, 2) [m], user_weights (M,) (rho_m of (P2.2n); 0 = absent in this slot), targets
    (J, 2) [m] and gain_thresholds_w (J,) [W] of one slot.  Validated on construction
    (:class:`InputError`): shapes, finite, weights >= 0, thresholds >= 0, at least one present user."""

    users: np.ndarray
    user_weights: np.ndarray
    targets: np.ndarray
    gain_thresholds_w: np.ndarray

    def __post_init__(self) -> None:
        users = _frozen(self.users, (None, 2), 'users')
        m = users.shape[0]
        wts = _frozen(self.user_weights, (m,), 'user_weights')
        targets = _frozen(self.targets, (None, 2), 'targets')
        th = _frozen(self.gain_thresholds_w, (targets.shape[0],), 'gain_thresholds_w')
        if m == 0:
            raise InputError('no users', field='users')
        if np.any(wts < 0):
            raise InputError('weights must be >= 0 (0: absent)', field='user_weights')
        if not np.any(wts > 0):
            raise InputError('no user present (all weights 0)', field='user_weights')
        if np.any(th < 0):
            raise InputError('thresholds must be >= 0', field='gain_thresholds_w')
        for k, v in (('users', users), ('user_weights', wts), ('targets', targets), ('gain_thresholds_w', th)):
            object.__setattr__(self, k, v)

    @property
    def num_users(self) -> int:
        return int(self.users.shape[0])

    @property
    def present(self) -> np.ndarray:
        """(M,) bool: users present in the slot (weight > 0)."""
        return self.user_weights > 0

    def same_as(self, other: 'SlotWorld') -> bool:
        """Equal arrays (bitwise)."""
        return all(np.array_equal(getattr(self, k), getattr(other, k))
                   for k in ('users', 'user_weights', 'targets', 'gain_thresholds_w'))


def scenario_world(scn: Scenario) -> SlotWorld:
    """The scenario's own world (the paper: the same users and targets in every slot)."""
    return SlotWorld(users=scn.users, user_weights=scn.user_weights, targets=scn.targets,
                     gain_thresholds_w=scn.gain_thresholds_w)


def is_scenario_world(scn: Scenario, world: SlotWorld) -> bool:
    """True if ``world`` is the scenario's own (then the slot problem is the paper's, unchanged)."""
    return world.same_as(scenario_world(scn))


def slot_scenario(scn: Scenario, world: SlotWorld) -> tuple[Scenario, np.ndarray]:
    """The slot's Scenario: ``scn`` with the world's *present* users (weights > 0), targets and
    thresholds; and the indices (into the M users) of those present users, in order.

    The scenario's M must equal the world's (user m is the same person in every slot).  A slot
    with no sensing point (J = 0) gets one at the origin with threshold NO_TARGET_THRESHOLD_W (a
    constraint (12) that the solver's isotropic start meets by orders of magnitude: the solver needs
    J >= 1, and a slot path one threshold > 0); :func:`expand_result` drops it again."""
    if world.num_users != scn.num_users:
        raise InputError(f'{world.num_users} users; the scenario has M = {scn.num_users}', field='users')
    idx = np.flatnonzero(world.present)
    users, wts = world.users[idx].copy(), world.user_weights[idx].copy()
    for a in (users, wts, idx):
        a.setflags(write=False)
    # dataclasses.replace: the arrays are validated by SlotWorld (a Scenario from a file needs J >= 1;
    # a slot may have no sensing point)
    targets, th = world.targets, world.gain_thresholds_w
    if len(targets) == 0:
        targets, th = np.zeros((1, 2)), np.full(1, NO_TARGET_THRESHOLD_W)
        targets.setflags(write=False)
        th.setflags(write=False)
    return dataclasses.replace(scn, users=users, user_weights=wts, targets=targets, gain_thresholds_w=th), idx


def restrict_beams(warm: Any, present: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """A warm start (a SlotResult or (w (M, N), G_d)) for the present users only (rows of ``w``)."""
    if warm is None:
        return None
    w, gd = (warm.w, warm.gd) if hasattr(warm, 'w') else warm
    w = np.asarray(w, complex)
    if w.shape[0] != len(present):
        return None      # not for these users: no warm start
    return w[present], np.asarray(gd, complex)


def expand_result(res: Any, present_idx: np.ndarray, num_users: int, num_targets: int | None = None) -> Any:
    """A slot_solver.SlotResult of :func:`slot_scenario`'s problem as a result for all M users:
    absent users get a zero beam row and rate 0; the weighted sum rate is unchanged (their weight
    is 0); ``active_users`` names the original indices.  ``num_targets`` 0 (the world's J): the
    placeholder sensing point of :func:`slot_scenario` is dropped from the gains."""
    idx = np.asarray(present_idx, int)
    w = np.zeros((num_users, res.w.shape[1]), complex)
    w[idx] = res.w
    rates = np.zeros(num_users)
    rates[idx] = np.asarray(res.user_rates, float)
    extra = {}
    if num_targets == 0:
        extra = dict(target_gains_w=np.zeros(0), gain_thresholds_w=np.zeros(0), min_gain_ratio=float('inf'),
                     binding_target=-1, binding_point=-1)
    return dataclasses.replace(res, w=w, user_rates=rates,
                               active_users=tuple(int(idx[k]) for k in res.active_users), **extra)



def truth_at(times: np.ndarray, stamps: np.ndarray, present: np.ndarray, positions: np.ndarray,
             velocities: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The true users at ``times`` (K,) from samples of the ground truth (isac/world/users):
    per-user sample times ``stamps`` (L, M) (non-decreasing down each column), ``present`` (L, M),
    ``positions`` and ``velocities`` (L, M, 2).  Each user at t is its last sample at or before t
    (the first one before it), moved on with that sample's velocity: exact between samples of a
    piecewise-linear track, and what measurement (the sensing monitor, the bag's metrics) uses.
    Returns positions (K, M, 2) and present (K, M)."""
    t = np.asarray(times, float).reshape(-1)
    st = np.asarray(stamps, float)
    L, M = st.shape
    pos = np.empty((len(t), M, 2))
    pres = np.empty((len(t), M), bool)
    for m in range(M):
        i = np.clip(np.searchsorted(st[:, m], t, side='right') - 1, 0, L - 1)
        pos[:, m] = positions[i, m] + velocities[i, m] * (t - st[i, m])[:, None]
        pres[:, m] = present[i, m]
    return pos, pres
