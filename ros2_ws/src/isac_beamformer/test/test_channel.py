"""Channel model (4)-(12): values against direct formulas, gradients against finite differences."""
import numpy as np
import pytest

from isac_beamformer import channel as ch
from isac_common.scenario import load_scenario

SCN = load_scenario('paper')


def _random_beams(K: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    M, N = SCN.num_users, SCN.num_antennas
    W = (rng.normal(size=(K, M, N)) + 1j * rng.normal(size=(K, M, N))) * 0.05
    B = rng.normal(size=(K, N, 3)) + 1j * rng.normal(size=(K, N, 3))
    return W, 0.01 * B @ B.conj().transpose(0, 2, 1)


def test_values_match_paper_formulas() -> None:
    p = np.array([431.0, 512.0])
    m, n = 2, np.arange(12)
    d = np.sqrt(np.sum((p - SCN.users[m]) ** 2) + 100.0 ** 2)
    b = np.exp(1j * np.pi * n * 100.0 / d)                       # (5)-(6), d = lambda/2
    g = np.sqrt(1e-6 / d ** 2) * b                               # (4), (7)
    assert np.allclose(ch.channels(p, SCN)[m], g)
    rng = np.random.default_rng(3)
    W, Gd = _random_beams(1, rng)
    W, Gd = W[0], Gd[0]
    G = ch.channels(p, SCN)
    sig = abs(G[m].conj() @ W[m]) ** 2
    intf = sum(abs(G[m].conj() @ W[i]) ** 2 for i in range(8) if i != m) + (G[m].conj() @ Gd @ G[m]).real
    assert ch.user_rates(p, W, Gd, SCN)[m] == pytest.approx(np.log2(1 + sig / (intf + 1e-14)), rel=1e-12)
    j = 5
    dj = np.sqrt(np.sum((p - SCN.targets[j]) ** 2) + 100.0 ** 2)
    bj = np.exp(1j * np.pi * n * 100.0 / dj)
    S = W.T @ W.conj() + Gd
    assert ch.beam_pattern_gains(p, W, Gd, SCN)[j] == pytest.approx((bj.conj() @ S @ bj).real / dj ** 2, rel=1e-12)
    assert ch.beam_pattern_gains(p, W, Gd, SCN, received=False)[j] == pytest.approx((bj.conj() @ S @ bj).real)


def test_vectorised_equals_loop() -> None:
    rng = np.random.default_rng(4)
    pos = np.array([450.0, 525.0]) + rng.normal(0, 60, (7, 2))
    W, Gd = _random_beams(7, rng)
    R = ch.user_rates(pos, W, Gd, SCN)
    T = ch.beam_pattern_gains(pos, W, Gd, SCN)
    for k in range(7):
        assert np.allclose(R[k], ch.user_rates(pos[k], W[k], Gd[k], SCN))
        assert np.allclose(T[k], ch.beam_pattern_gains(pos[k], W[k], Gd[k], SCN))
    assert np.allclose(ch.weighted_sum_rate(pos, W, Gd, SCN), R.sum(axis=1))


def test_gradients_match_finite_differences() -> None:
    rng = np.random.default_rng(5)
    pos = np.array([450.0, 525.0]) + rng.normal(0, 80, (6, 2))
    W, Gd = _random_beams(6, rng)
    r, dr = ch.user_rates_and_gradients(pos, W, Gd, SCN)
    t, dt = ch.beam_pattern_gains_and_gradients(pos, W, Gd, SCN)
    s, ds = ch.weighted_sum_rate_and_gradient(pos, W, Gd, SCN)
    assert np.allclose(r, ch.user_rates(pos, W, Gd, SCN)) and np.allclose(t, ch.beam_pattern_gains(pos, W, Gd, SCN))
    h = 1e-4
    for i in range(2):
        e = np.zeros(2)
        e[i] = h
        fd_r = (ch.user_rates(pos + e, W, Gd, SCN) - ch.user_rates(pos - e, W, Gd, SCN)) / (2 * h)
        fd_t = (ch.beam_pattern_gains(pos + e, W, Gd, SCN) - ch.beam_pattern_gains(pos - e, W, Gd, SCN)) / (2 * h)
        assert np.max(np.abs(fd_r - dr[..., i])) <= 1e-6 * np.max(np.abs(dr[..., i]))
        assert np.max(np.abs(fd_t - dt[..., i])) <= 1e-6 * np.max(np.abs(dt[..., i]))
        assert np.allclose(ds[:, i], dr[..., i].sum(axis=1))
