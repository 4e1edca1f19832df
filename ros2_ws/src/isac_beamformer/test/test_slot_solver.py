"""SCA + SDR slot solver (P2.5)^(k) with Proposition 1 (paper Section III-A) on the paper scenario."""
import numpy as np
import pytest

from isac_beamformer import channel as ch
from isac_beamformer import slot_solver as ss
from isac_beamformer.scenario import load_scenario

SCN = load_scenario('paper')
POSITIONS = [(450.0, 525.0), (500.0, 420.0), (550.0, 525.0)]
EXPECTED = {(450.0, 525.0): 32.841, (500.0, 420.0): 22.275, (550.0, 525.0): 32.841}  # BEAMFORMING-NOTES
_CACHE: dict = {}


def solve(pos, scn=SCN, **opt):
    key = (tuple(pos), float(scn.gain_thresholds_w[0]), tuple(sorted(opt.items())))
    if key not in _CACHE:
        _CACHE[key] = ss.solve_slot(scn, np.array(pos), options=ss.SolverOptions(**opt))
    return _CACHE[key]


def assert_valid(res: ss.SlotResult, scn=SCN) -> None:
    """Acceptance checks on a returned solution (issue 4)."""
    assert res.status == 'optimal', res.message
    P = scn.p_max_w
    # Proposition 1 on every SCA solve: objective equal, G_d~ PSD
    assert res.prop1_max_rel_error <= 1e-9
    assert res.prop1_min_eig_gd >= -1e-7
    assert np.linalg.eigvalsh(res.gd)[0] >= -1e-7 * P
    assert np.allclose(res.gd, res.gd.conj().T)
    # power (25a) and all J sensing constraints (25b) on the rank-one beams, re-evaluated here
    power = float(np.sum(np.abs(res.w) ** 2) + np.trace(res.gd).real)
    assert (P - power) / P >= -1e-7
    gains = ch.beam_pattern_gains(res.position, res.w, res.gd, scn)
    assert np.all((gains - scn.gain_thresholds_w) / scn.gain_thresholds_w >= -1e-7)
    assert np.allclose(gains, res.target_gains_w)
    rates = ch.user_rates(res.position, res.w, res.gd, scn)
    assert np.allclose(rates, res.user_rates)
    assert res.weighted_sum_rate == pytest.approx(float(rates @ scn.user_weights), rel=1e-12)
    # SCA: the true sum rate never decreases over iterations
    h = np.array(res.history)
    assert len(h) == res.sca_iterations + 1
    assert np.all(np.diff(h) >= -1e-7 * abs(h[-1]))
    # surrogate optimum of (P2.5)^(k) bounds the next true rate from below (A1)-(A2)
    assert np.all(np.array(res.surrogate_history) <= h[1:] + 1e-7 * abs(h[-1]))
    assert res.sca_iterations >= 1 and res.solve_time_s > 0


@pytest.mark.parametrize('pos', POSITIONS)
def test_paper_positions_valid(pos) -> None:
    res = solve(pos)
    assert_valid(res)
    assert res.weighted_sum_rate == pytest.approx(EXPECTED[pos], rel=3e-4)
    # at Theta = 1e-7 W sensing is slack by a large factor
    assert res.min_gain_ratio > 10
    # only a few users get power at the sum-rate optimum
    assert 1 <= int(np.sum(np.linalg.norm(res.w, axis=1) > 0)) <= 4


@pytest.mark.parametrize('pos', POSITIONS)
def test_cross_check_scs(pos) -> None:
    ref = solve(pos, solver='SCS', scs_eps=1e-8)
    assert_valid(ref)
    assert solve(pos).weighted_sum_rate == pytest.approx(ref.weighted_sum_rate, rel=1e-3)


def test_full_space_all_users_same_answer() -> None:
    """Reduced basis + user dropping reproduce the plain full-space all-user SDP iterations."""
    pos = (500.0, 420.0)
    full = solve(pos, basis_tol=0.0, drop_users=False)
    assert_valid(full)
    assert solve(pos).weighted_sum_rate == pytest.approx(full.weighted_sum_rate, rel=1e-4)


def test_binding_regime() -> None:
    scn = SCN.with_threshold(1e-4)
    res = solve((450.0, 525.0), scn)
    assert_valid(res, scn)
    assert res.min_gain_ratio == pytest.approx(1.0, abs=1e-4)     # sensing active
    assert 31.0 < res.weighted_sum_rate < solve((450.0, 525.0)).weighted_sum_rate - 0.5


def test_infeasible_threshold_and_just_below() -> None:
    pos = np.array([450.0, 525.0])
    sl = ss._slot(SCN, pos)
    t_star, _ = ss._max_min_ratio(sl, ss.SolverOptions())
    theta_max = 1e-7 * t_star                       # largest uniform threshold reachable with P_max
    assert 1e-4 < theta_max < 1e-3
    bad = ss.solve_slot(SCN.with_threshold(1.05 * theta_max), pos)
    assert bad.status == 'infeasible'
    assert bad.min_gain_ratio == pytest.approx(1 / 1.05, rel=1e-5)
    assert bad.min_gain_ratio == pytest.approx(float(np.min(bad.target_gains_w / bad.gain_thresholds_w)), rel=1e-6)
    assert bad.power_w == pytest.approx(SCN.p_max_w, rel=1e-6)
    scn_ok = SCN.with_threshold(0.97 * theta_max)
    good = ss.solve_slot(scn_ok, pos)
    assert_valid(good, scn_ok)
    assert good.min_gain_ratio == pytest.approx(1.0, abs=1e-5)     # sensing constraints active
    assert good.weighted_sum_rate < 31.0


def test_warm_start_and_infeasible_warm_start() -> None:
    cold = solve((450.0, 525.0))
    warm = ss.solve_slot(SCN, np.array([453.0, 523.0]), warm_start=cold)
    assert_valid(warm)
    ref = ss.solve_slot(SCN, np.array([453.0, 523.0]))
    assert warm.weighted_sum_rate == pytest.approx(ref.weighted_sum_rate, rel=5e-4)
    assert warm.sca_iterations <= ref.sca_iterations
    # a warm start that violates the thresholds here is replaced by the feasible default start
    scn = SCN.with_threshold(1e-4)
    res = ss.solve_slot(scn, np.array([450.0, 525.0]), warm_start=(np.zeros((8, 12)), np.zeros((12, 12))))
    assert_valid(res, scn)
    assert 'warm start infeasible' in res.message


def test_schedule_order_and_determinism() -> None:
    t = np.linspace(0.0, 1.0, 8)
    pos = np.stack([450 + 100 * t, 525 - 60 * np.sin(np.pi * t)], axis=1)
    two = ss.solve_schedule(SCN, pos, workers=2, chunk_size=4)
    one = ss.solve_schedule(SCN, pos, workers=1, chunk_size=4)
    assert [tuple(r.position) for r in two] == [tuple(p) for p in pos]
    for a, b in zip(one, two):
        assert a.status == b.status == 'optimal'
        assert a.weighted_sum_rate == b.weighted_sum_rate
        assert np.array_equal(a.w, b.w)
    for r in two:
        assert_valid(r)
    with pytest.raises(ValueError):
        ss.solve_schedule(SCN, pos, warm_starts=[None])
