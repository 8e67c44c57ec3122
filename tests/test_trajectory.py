import numpy as np
import pytest

from dtpolicy import Trajectory, returns_to_go
from dtpolicy.trajectory import check_trajectories


def test_returns_to_go_is_suffix_sum():
    np.testing.assert_allclose(returns_to_go(np.array([1.0, 2.0, 3.0])), [6.0, 5.0, 3.0])


def test_shapes_are_normalised():
    traj = Trajectory(np.zeros(4), np.zeros(4), np.zeros((4, 1)))
    assert traj.observations.shape == (4, 1) and traj.actions.shape == (4, 1) and traj.rewards.shape == (4,)


@pytest.mark.parametrize("obs, act, rew, match", [
    (np.zeros((5, 2)), np.zeros((4, 1)), np.zeros(5), "share their length"),
    (np.zeros((5, 2, 2)), np.zeros((5, 1)), np.zeros(5), "observations must have shape"),
    (np.zeros((5, 2)), np.zeros((5, 1)), np.zeros((5, 2)), "rewards must have shape"),
    (np.zeros((0, 2)), np.zeros((0, 1)), np.zeros(0), "at least one step"),
    (np.full((5, 2), np.nan), np.zeros((5, 1)), np.zeros(5), "observations contain NaN"),
    (np.zeros((5, 2)), np.zeros((5, 1)), np.array([0, 0, np.inf, 0, 0]),
     "rewards contain NaN or inf \\(first at step 2"),
])
def test_invalid_trajectories(obs, act, rew, match):
    with pytest.raises(ValueError, match=match):
        Trajectory(obs, act, rew)


def test_check_trajectories_against_policy_dims():
    traj = Trajectory(np.zeros((3, 2)), np.zeros((3, 1)), np.zeros(3))
    with pytest.raises(ValueError, match="policy expects obs_dim=3"):
        check_trajectories([traj], 3, 1)
    with pytest.raises(ValueError, match="at least one"):
        check_trajectories([], 2, 1)
    with pytest.raises(TypeError, match="expected dtpolicy.Trajectory"):
        check_trajectories([(1, 2, 3)], 2, 1)
