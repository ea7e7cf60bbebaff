"""The project's Kalman filter: hand-worked predict/update, batch == one-by-one, the
textbook formulas, and the Rauch-Tung-Striebel smoother."""

import numpy as np
import pytest

from pstrack.motion.kalman import KalmanBoxFilter, xyah_to_xyxy, xyxy_to_xyah


@pytest.fixture
def kf():
    return KalmanBoxFilter()


def test_box_conversions_round_trip():
    box = np.array([[10.0, 20.0, 30.0, 60.0]])
    xyah = xyxy_to_xyah(box)
    # centre (20, 40), w = 20, h = 40, a = w / h = 0.5
    np.testing.assert_allclose(xyah, [[20.0, 40.0, 0.5, 40.0]])
    np.testing.assert_allclose(xyah_to_xyxy(xyah), box)
    # the state's velocities are ignored
    np.testing.assert_allclose(xyah_to_xyxy(np.concatenate([xyah, np.ones((1, 4))], 1)), box)


def test_initiate_predict_update_by_hand(kf):
    # Box xyxy (10, 20, 30, 60): cx 20, cy 40, a 0.5, h 40.
    mean, cov = kf.initiate(xyxy_to_xyah([[10, 20, 30, 60]]))
    np.testing.assert_allclose(mean[0], [20, 40, 0.5, 40, 0, 0, 0, 0])
    # initiate std: position 2 * h / 20 = 4 (var 16) on cx, cy, h; aspect 1e-2 (var 1e-4);
    # velocity 10 * h / 160 = 2.5 (var 6.25) on vcx, vcy, vh; aspect velocity 1e-5 (1e-10).
    np.testing.assert_allclose(np.diag(cov[0]), [16, 16, 1e-4, 16, 6.25, 6.25, 1e-10, 6.25])
    assert np.count_nonzero(cov[0] - np.diag(np.diag(cov[0]))) == 0

    mean, cov = kf.predict(mean, cov)
    # zero velocity: the mean does not move.
    np.testing.assert_allclose(mean[0], [20, 40, 0.5, 40, 0, 0, 0, 0])
    # F P F^T for one coordinate with (p, v) variances (16, 6.25) and no cross term:
    # [[16 + 6.25, 6.25], [6.25, 6.25]]. Q: position std h / 20 = 2 (var 4), velocity std
    # h / 160 = 0.25 (var 0.0625), aspect 1e-2 (1e-4), aspect velocity 1e-5 (1e-10).
    # -> P[cx,cx] = 22.25 + 4 = 26.25, P[cx,vcx] = 6.25, P[vcx,vcx] = 6.25 + 0.0625 = 6.3125
    # -> P[a,a] = 1e-4 + 1e-10 + 1e-4, P[a,va] = 1e-10, P[va,va] = 1e-10 + 1e-10
    for i in (0, 1, 3):
        assert cov[0, i, i] == pytest.approx(26.25)
        assert cov[0, i, i + 4] == pytest.approx(6.25)
        assert cov[0, i + 4, i] == pytest.approx(6.25)
        assert cov[0, i + 4, i + 4] == pytest.approx(6.3125)
    assert cov[0, 2, 2] == pytest.approx(2e-4 + 1e-10, rel=1e-9)
    assert cov[0, 2, 6] == pytest.approx(1e-10, rel=1e-9)
    assert cov[0, 6, 6] == pytest.approx(2e-10, rel=1e-9)
    assert cov[0, 0, 1] == 0 and cov[0, 0, 5] == 0

    # Innovation covariance: S[cx,cx] = 26.25 + R, R = (h / 20)^2 = 4 -> 30.25;
    # S[a,a] = 2.000001e-4 + 0.1^2.
    proj_mean, s = kf.project(mean, cov)
    np.testing.assert_allclose(proj_mean[0], [20, 40, 0.5, 40])
    assert s[0, 0, 0] == pytest.approx(30.25)
    assert s[0, 2, 2] == pytest.approx(2.000001e-4 + 1e-2)

    # Measure cx = 20 + 3.025 (innovation 3.025 = S / 10), the rest as predicted.
    new_mean, new_cov = kf.update(mean, cov, [[23.025, 40, 0.5, 40]])
    # gain K[cx] = 26.25 / 30.25, K[vcx] = 6.25 / 30.25:
    # cx = 20 + 26.25 * 0.1 = 22.625, vcx = 6.25 * 0.1 = 0.625; cy, a, h, their velocities stay.
    np.testing.assert_allclose(new_mean[0], [22.625, 40, 0.5, 40, 0.625, 0, 0, 0], atol=1e-12)
    # P - K S K^T: P[cx,cx] = 26.25 - 26.25^2 / 30.25 = 26.25 * 4 / 30.25,
    # P[cx,vcx] = 6.25 - 26.25 * 6.25 / 30.25 = 6.25 * 4 / 30.25,
    # P[vcx,vcx] = 6.3125 - 6.25^2 / 30.25.
    assert new_cov[0, 0, 0] == pytest.approx(105 / 30.25)
    assert new_cov[0, 0, 4] == pytest.approx(25 / 30.25)
    assert new_cov[0, 4, 0] == pytest.approx(25 / 30.25)
    assert new_cov[0, 4, 4] == pytest.approx(6.3125 - 39.0625 / 30.25)
    # every coordinate was measured with the same gain structure
    assert new_cov[0, 1, 1] == pytest.approx(105 / 30.25)
    # the inputs are left alone
    assert mean[0, 0] == 20 and cov[0, 0, 0] == pytest.approx(26.25)


def _textbook_update(kf, mean, cov, z):
    """x + K (z - H x), P - K H P with K = P H^T (H P H^T + R)^-1, one state at a time."""
    H = np.eye(4, 8)
    h = mean[3]
    r = np.diag([(h / 20) ** 2, (h / 20) ** 2, kf.std_aspect ** 2, (h / 20) ** 2])
    k = cov @ H.T @ np.linalg.inv(H @ cov @ H.T + r)
    return mean + k @ (z - H @ mean), cov - k @ H @ cov


def _random_states(kf, rng, n):
    boxes = rng.uniform(0, 400, (n, 2))
    boxes = np.concatenate([boxes, boxes + rng.uniform(10, 120, (n, 2))], 1)
    mean, cov = kf.initiate(xyxy_to_xyah(boxes))
    mean[:, 4:6] = rng.normal(0, 2, (n, 2))
    return mean, cov


def test_batch_equals_one_by_one(kf):
    rng = np.random.default_rng(3)
    mean, cov = _random_states(kf, rng, 6)
    one_m, one_c = mean.copy(), cov.copy()
    for step in range(4):
        mean, cov = kf.predict(mean, cov)
        z = mean[:, :4] + rng.normal(0, 1, (6, 4)) * [3, 3, 0.01, 2]
        mean, cov = kf.update(mean, cov, z)
        for i in range(6):
            m, c = kf.predict(one_m[i], one_c[i:i + 1])
            m, c = kf.update(m, c, z[i:i + 1])
            one_m[i], one_c[i] = m[0], c[0]
    np.testing.assert_allclose(mean, one_m, rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(cov, one_c, rtol=1e-12, atol=1e-10)


def test_update_matches_textbook_formula_also_with_coupled_covariance(kf):
    rng = np.random.default_rng(4)
    mean, cov = _random_states(kf, rng, 4)
    mean, cov = kf.predict(mean, cov)
    # couple cx and cy (not produced by the model itself): the general solve path
    coupled = cov.copy()
    coupled[:, 0, 1] = coupled[:, 1, 0] = 5.0
    z = mean[:, :4] + rng.normal(0, 2, (4, 4)) * [1, 1, 0.01, 1]
    for c in (cov, coupled):
        new_m, new_c = kf.update(mean, c, z)
        for i in range(4):
            ref_m, ref_c = _textbook_update(kf, mean[i], c[i], z[i])
            np.testing.assert_allclose(new_m[i], ref_m, rtol=1e-10, atol=1e-10)
            np.testing.assert_allclose(new_c[i], ref_c, rtol=1e-9, atol=1e-10)


def test_predict_moves_by_velocity_and_empty_batches(kf):
    mean = np.array([[50.0, 60.0, 0.5, 40.0, 2.0, -1.0, 0.0, 0.5]])
    m, _ = kf.predict(mean, kf.initiate(mean[:, :4])[1])
    np.testing.assert_allclose(m[0], [52, 59, 0.5, 40.5, 2, -1, 0, 0.5])
    m0, c0 = kf.initiate(np.zeros((0, 4)))
    assert m0.shape == (0, 8) and c0.shape == (0, 8, 8)
    m1, c1 = kf.predict(m0, c0)
    assert m1.shape == (0, 8) and c1.shape == (0, 8, 8)
    m2, c2 = kf.update(m0, c0, np.zeros((0, 4)))
    assert m2.shape == (0, 8) and c2.shape == (0, 8, 8)


def _constant_velocity(T):
    t = np.arange(T, dtype=float)
    return np.stack([100 + 3 * t, 200 - 1.5 * t, np.full(T, 0.4), np.full(T, 80.0)], 1)


def _forward(kf, z, observed):
    m, c = kf.initiate(z[:1])
    out = [m[0]]
    for k in range(1, len(z)):
        m, c = kf.predict(m, c)
        if observed[k]:
            m, c = kf.update(m, c, z[k:k + 1])
        out.append(m[0])
    return np.array(out)


def test_smoother_recovers_noiseless_constant_velocity_track(kf):
    T = 60
    truth = _constant_velocity(T)
    observed = np.ones(T, bool)
    sm, sc = kf.smooth(truth, observed)
    assert sm.shape == (T, 8) and sc.shape == (T, 8, 8)
    err = np.abs(sm[:, :4] - truth).max(1)
    fwd = np.abs(_forward(kf, truth, observed)[:, :4] - truth).max(1)
    # The filter starts from zero velocity (a prior of std 10 h / 160 = 5 px/frame), which
    # pulls the very first frames by a fraction of a pixel; past them the smoothed track
    # is the true one, and its velocity converges to the true one.
    assert err.max() < 0.3
    assert err[10:].max() < 0.01
    assert err[-1] < 1e-3
    np.testing.assert_allclose(sm[30:, 4:6], np.tile([3.0, -1.5], (T - 30, 1)), atol=0.01)
    np.testing.assert_allclose(sm[-1, 4:8], [3.0, -1.5, 0.0, 0.0], atol=1e-3)
    # the forward filter lags while its velocity converges; the smoother does not
    assert fwd[1:10].mean() > 10 * err[1:10].mean()


def test_smoother_fills_gap_close_to_linear_interpolation(kf):
    T = 60
    truth = _constant_velocity(T)
    observed = np.ones(T, bool)
    observed[20:30] = False
    z = truth.copy()
    z[20:30] = -1e6            # values at unobserved frames must be ignored
    sm, _ = kf.smooth(z, observed)
    lerp = truth[19] + (truth[30] - truth[19]) * ((np.arange(20, 30) - 19) / 11)[:, None]
    assert np.abs(sm[20:30, :4] - lerp).max() < 0.1


def test_smoother_beats_forward_filter_on_noisy_track(kf):
    T = 80
    truth = _constant_velocity(T)
    rng = np.random.default_rng(0)
    noisy = truth + rng.normal(0, 1, truth.shape) * [3, 3, 0, 2]
    observed = np.ones(T, bool)
    sm, _ = kf.smooth(noisy, observed)
    fwd = _forward(kf, noisy, observed)

    def rmse(x):
        return np.sqrt(((x[:, [0, 1, 3]] - truth[:, [0, 1, 3]]) ** 2).mean())

    assert rmse(sm) < 0.8 * rmse(fwd)
    assert rmse(fwd) < rmse(noisy)


def test_smoother_needs_first_frame_observed(kf):
    with pytest.raises(ValueError):
        kf.smooth(np.zeros((3, 4)) + 10, np.array([False, True, True]))
    m, c = kf.smooth(np.zeros((0, 4)), np.zeros(0, bool))
    assert m.shape == (0, 8) and c.shape == (0, 8, 8)
