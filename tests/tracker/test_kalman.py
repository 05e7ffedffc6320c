"""Constant-velocity Kalman filter."""
import numpy as np
import pytest

from tracker.kalman import ConstantVelocityKF


def test_without_process_noise_equals_least_squares_line_fit(np_rng):
    # q -> 0 and a vague prior: the filter's estimate is the least-squares straight line
    t = np.arange(40.0)
    z = np.column_stack((3.0 + 1.5 * t, 7.0 - 0.5 * t)) + np_rng.normal(0, 0.5, (40, 2))
    kf = ConstantVelocityKF(z[0], q=1e-12, r=0.5, velocity_std=1e4)
    kf.P[:2, :2] = np.eye(2) * 0.25  # the first measurement, r^2
    for zi in z[1:]:
        kf.predict()
        kf.update(zi)
    A = np.column_stack((np.ones_like(t), t))
    (cx, vx), (cy, vy) = (np.linalg.lstsq(A, z[:, i], rcond=None)[0] for i in range(2))
    assert kf.x[2:] == pytest.approx((vx, vy), abs=1e-4)
    assert kf.position == pytest.approx((cx + vx * t[-1], cy + vy * t[-1]), abs=1e-3)
    assert kf.P == pytest.approx(kf.P.T)
    assert np.all(np.linalg.eigvalsh(kf.P) > 0)


def test_predict_grows_uncertainty_and_gate_distance():
    kf = ConstantVelocityKF((10.0, 10.0), q=0.5, r=0.5, velocity_std=1.0)
    kf.predict()
    d_near = kf.mahalanobis2((10.5, 10.0))
    d_far = kf.mahalanobis2((20.0, 10.0))
    assert d_near < 1.0 < 13.8 < d_far
    p0 = np.trace(kf.P)
    kf.predict()
    assert np.trace(kf.P) > p0


def test_matrices_follow_the_model():
    kf = ConstantVelocityKF((0.0, 0.0), q=2.0, r=0.5, velocity_std=1.0, dt=1.0)
    assert kf.F @ np.array([1.0, 2.0, 3.0, 4.0]) == pytest.approx((4.0, 6.0, 3.0, 4.0))
    assert kf.Q[0, 0] == pytest.approx(2.0 / 3) and kf.Q[0, 2] == pytest.approx(1.0)
    assert kf.Q[2, 2] == pytest.approx(2.0) and kf.Q[0, 1] == 0.0
    assert kf.R == pytest.approx(0.25 * np.eye(2))
