"""Message helpers that planners rely on: re-sampling predictions to their own times."""
import numpy as np

from common.messages import PedestrianPredictions


def _predictions(rng):
    n, k = 3, 11
    pos = rng.normal(size=(n, k, 2)).cumsum(axis=1)
    m = rng.normal(size=(n, k, 2, 2))
    cov = np.einsum("nkij,nklj->nkil", m, m)           # symmetric positive semi-definite
    return PedestrianPredictions(stamp_s=10.0, dt_s=0.1, radius_m=0.3, ids=np.arange(n), positions_m=pos,
                                 velocities_mps=rng.normal(size=(n, 2)), covariances_m2=cov)


def test_position_std_is_the_largest_eigenvalue_at_the_steps_and_interpolates_between():
    pred = _predictions(np.random.default_rng(0))
    at_steps = pred.position_std_at(10.0 + 0.1 * np.arange(11))
    want = np.sqrt(np.linalg.eigvalsh(pred.covariances_m2)[..., -1])
    assert np.allclose(at_steps, want, atol=1e-12)
    mid = pred.position_std_at(np.array([10.05]))[:, 0]
    cov_mid = 0.5 * (pred.covariances_m2[:, 0] + pred.covariances_m2[:, 1])
    assert np.allclose(mid, np.sqrt(np.linalg.eigvalsh(cov_mid)[:, -1]), atol=1e-12)
    beyond = pred.position_std_at(np.array([99.0]))[:, 0]   # held at the last step
    assert np.allclose(beyond, want[:, -1])


def test_positions_interpolate_between_steps_and_extrapolate_with_the_velocity():
    pred = _predictions(np.random.default_rng(1))
    mid = pred.positions_at(np.array([10.25]))[:, 0]
    assert np.allclose(mid, 0.5 * (pred.positions_m[:, 2] + pred.positions_m[:, 3]))
    late = pred.positions_at(np.array([11.5]))[:, 0]      # 0.5 s past the last step (t = 11.0)
    assert np.allclose(late, pred.positions_m[:, -1] + 0.5 * pred.velocities_mps)
