"""The compiled per-slot channel evaluation (:mod:`isac_planner.fast_channel`) against the reference
model :mod:`isac_beamformer.channel`: rates (11), received gains (12) and their exact (x, y)
gradients, at random positions and random per-slot beams, to 1e-10 relative."""
import numpy as np
import pytest

from isac_beamformer import channel
from isac_common.scenario import load_scenario

from isac_planner import fast_channel
from isac_planner.fast_channel import SlotChannel, toeplitz_coefficients
from isac_common.accel import is_compiled

RTOL = 1e-10
# R_m = log2(T + sigma^2) - log2(I + sigma^2) (the reference's form of (11)): each log2 of a power
# ~1e-14 W carries ~5e-15 of rounding, so a rate near 0 (far from every user) is only defined to
# ~1e-14 bit/s/Hz absolute in either implementation.
RATE_ATOL = 1e-13


def _beams(scn, P, rng, kind):
    M, N = scn.num_users, scn.num_antennas
    W = rng.standard_normal((P, M, N)) + 1j * rng.standard_normal((P, M, N))
    B = rng.standard_normal((P, N, 3)) + 1j * rng.standard_normal((P, N, 3))
    Gd = B @ B.conj().transpose(0, 2, 1)
    if kind == 'zero_forcing':     # w_i orthogonal to g_m (m != i) at one position: tiny interference
        G = channel.channels(scn.users.mean(axis=0), scn)                # (M, N)
        for p in range(P):
            Q = np.linalg.pinv(G.conj())                                 # G^* Q = I
            W[p] = Q.T
    if kind in ('no_sensing', 'zero_forcing'):
        Gd[:] = 0.0
    elif kind == 'isotropic':
        Gd = np.tile(np.eye(N, dtype=complex), (P, 1, 1))
    for p in range(P):     # power-normalise to P_max as the beamformer does
        s = np.sum(np.abs(W[p]) ** 2) + np.trace(Gd[p]).real
        W[p] *= np.sqrt(scn.p_max_w / s)
        Gd[p] *= scn.p_max_w / s
    return W, Gd


def _close(fast, ref, what, atol=0.0):
    """|fast - ref| < RTOL * |ref| + atol elementwise; gradients relative to the larger of the entry
    and 1e-6 x the largest entry of the same quantity at that point (a component can pass through 0)."""
    fast, ref = np.asarray(fast), np.asarray(ref)
    assert fast.shape == ref.shape, what
    floor = np.max(np.abs(ref), axis=tuple(range(1, ref.ndim)), keepdims=True) * 1e-6 if ref.ndim > 2 else 0.0
    err = (np.abs(fast - ref) - atol) / np.maximum(np.abs(ref), np.maximum(floor, 1e-300))
    assert np.max(err) < RTOL, (what, float(np.max(err)))


# Without numba SlotChannel *is* the reference (numpy fallback): comparing would prove nothing.
needs_numba = pytest.mark.skipif(not fast_channel.AVAILABLE,
                                 reason='numba not installed (or ISAC_DISABLE_NUMBA set): no compiled kernel to check')


@needs_numba
@pytest.mark.parametrize('scenario', ['paper', 'quick'])
@pytest.mark.parametrize('kind', ['low_rank', 'isotropic', 'no_sensing', 'zero_forcing'])
def test_slot_channel_matches_reference(scenario, kind):
    scn = load_scenario(scenario)
    rng = np.random.default_rng([['paper', 'quick'].index(scenario), len(kind), 7])
    P = 7
    W, Gd = _beams(scn, P, rng, kind)
    lo = np.minimum(scn.users.min(axis=0), scn.targets.min(axis=0)) - 200.0
    hi = np.maximum(scn.users.max(axis=0), scn.targets.max(axis=0)) + 200.0
    pos = rng.uniform(lo, hi, (400, 2))
    pos[:scn.num_users] = scn.users + rng.normal(0.0, 1e-3, (scn.num_users, 2))    # right above a user
    pos[scn.num_users:scn.num_users + scn.num_targets] = scn.targets                # right above a target
    pos[-5:] = scn.users.mean(axis=0) + rng.normal(0.0, 1e-2, (5, 2))               # where ZF beams null
    slot = rng.integers(0, P, pos.shape[0])
    fc = SlotChannel(scn, W, Gd)
    assert fc.compiled and is_compiled(fast_channel._rates_jit) and is_compiled(fast_channel._gains_jit)
    r, dr = fc.user_rates_and_gradients(pos, slot)
    r0, dr0 = channel.user_rates_and_gradients(pos, W[slot], Gd[slot], scn)
    _close(r, r0, 'rates', RATE_ATOL)
    _close(dr, dr0, 'rate gradients')
    s, ds = fc.weighted_sum_rate_and_gradient(pos, slot)
    s0, ds0 = channel.weighted_sum_rate_and_gradient(pos, W[slot], Gd[slot], scn)
    _close(s, s0, 'weighted sum rate', RATE_ATOL)
    _close(ds, ds0, 'weighted sum rate gradient')
    g, dg = fc.beam_pattern_gains_and_gradients(pos, slot)
    g0, dg0 = channel.beam_pattern_gains_and_gradients(pos, W[slot], Gd[slot], scn)
    _close(g, g0, 'gains')
    _close(dg, dg0, 'gain gradients')
    # the value-only kernels (SLSQP's line search) give the same numbers, bit for bit
    assert np.array_equal(fc.user_rates(pos, slot), r)
    assert np.array_equal(fc.weighted_sum_rate(pos, slot), s)
    assert np.array_equal(fc.beam_pattern_gains(pos, slot), g)
    # the numbers above came from machine code: both kernels have a compiled signature now
    assert fast_channel._rates_jit.signatures and fast_channel._gains_jit.signatures


def test_toeplitz_coefficients_give_the_quadratic_form():
    rng = np.random.default_rng(1)
    N = 9
    S = rng.standard_normal((N, N)) + 1j * rng.standard_normal((N, N))    # not Hermitian on purpose
    h = toeplitz_coefficients(S)
    for th in rng.uniform(0, np.pi, 5):
        b = np.exp(1j * th * np.arange(N))
        assert np.real(h @ b) == pytest.approx(np.real(b.conj() @ S @ b), rel=1e-12)


def test_fallback_dispatch_and_bad_indices():
    """use_numba=False (or no numba) evaluates the reference module itself; bad slot indices and
    mismatched lengths are refused before any kernel runs."""
    scn = load_scenario('quick')
    rng = np.random.default_rng(2)
    W, Gd = _beams(scn, 3, rng, 'low_rank')
    pos = rng.uniform(0.0, 500.0, (20, 2))
    for use_numba in (False, True):
        fc = SlotChannel(scn, W, Gd, use_numba=use_numba)
        assert fc.compiled == (use_numba and fast_channel.AVAILABLE)
        with pytest.raises(ValueError, match='slot index out of range'):
            fc.beam_pattern_gains_and_gradients(pos, np.full(20, 3))
        with pytest.raises(ValueError, match='pos and slot lengths differ'):
            fc.user_rates_and_gradients(pos, np.zeros(19, dtype=int))


@pytest.mark.parametrize('use_numba', [True, False])
def test_users_that_move_per_slot_match_the_reference_at_each_slots_users(use_numba):
    """Per-slot users (P, M, 2) and weights (P, M): slot s's rates, gradients and weighted sum equal the
    reference model evaluated with the scenario's users replaced by slot s's (users that walk ~20 m,
    one absent user of weight 0); gradients also against central finite differences."""
    import dataclasses
    scn = load_scenario('quick')
    rng = np.random.default_rng(7)
    P, M = 4, scn.num_users
    W, Gd = _beams(scn, P, rng, 'low_rank')
    users = scn.users[None] + rng.normal(0.0, 20.0, (P, M, 2))
    weights = np.tile(np.asarray(scn.user_weights, float), (P, 1))
    weights[2, 0] = 0.0
    ch = SlotChannel(scn, W, Gd, use_numba=use_numba, slot_users=users, slot_user_weights=weights)
    pos = scn.users.mean(axis=0) + rng.uniform(-150.0, 150.0, (3 * P, 2))
    slot = np.repeat(np.arange(P), 3)
    r, dr = ch.user_rates_and_gradients(pos, slot)
    wsr, dwsr = ch.weighted_sum_rate_and_gradient(pos, slot)
    for s in range(P):
        sel = slot == s
        scn_s = dataclasses.replace(scn, users=users[s])
        rr, drr = channel.user_rates_and_gradients(pos[sel], W[slot[sel]], Gd[slot[sel]], scn_s)
        _close(r[sel], rr, f'rates slot {s}', atol=RATE_ATOL)
        _close(dr[sel], drr, f'rate gradients slot {s}')
        np.testing.assert_allclose(wsr[sel], rr @ weights[s], rtol=1e-10, atol=1e-12)
    assert not np.allclose(r, SlotChannel(scn, W, Gd, use_numba=use_numba).user_rates(pos, slot))
    h = 1e-4
    for i in range(2):
        e = np.zeros(2)
        e[i] = h
        fd = (ch.weighted_sum_rate(pos + e, slot) - ch.weighted_sum_rate(pos - e, slot)) / (2 * h)
        np.testing.assert_allclose(dwsr[:, i], fd, rtol=1e-5, atol=1e-9)
    with pytest.raises(ValueError, match='slot_users'):
        SlotChannel(scn, W, Gd, slot_users=users[:2])
    with pytest.raises(ValueError, match='slot_user_weights'):
        SlotChannel(scn, W, Gd, slot_users=users, slot_user_weights=-weights)
