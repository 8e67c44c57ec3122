import gymnasium as gym
import numpy as np
import psutil
import pytest
import torch
from _toy import random_trajectories, tiny_policy

from dtpolicy import DTConfig, TrainConfig, Trainer, Trajectory
from dtpolicy.sampler import SegmentSampler


class FixedRewardEnv(gym.Env):
    """Rewards that do not depend on the actions, so a prompt can equal the episode return exactly."""

    def __init__(self, obs_dim=3, act_dim=2, horizon=30):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float64)
        self.action_space = gym.spaces.Box(-np.inf, np.inf, (act_dim,), np.float64)
        self.horizon = horizon

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.np_random.normal(size=self.observation_space.shape), {}

    def step(self, action):
        reward = -0.1 * (self.t + 1) + 0.05 * self.np_random.normal()
        self.t += 1
        return self.np_random.normal(size=self.observation_space.shape), reward, False, self.t >= self.horizon, {}


def fitted_policy():
    policy = tiny_policy()
    Trainer(policy, random_trajectories(4, 30), TrainConfig(steps=1, progress=False)).train()
    return policy


def test_act_before_reset_and_bad_inputs():
    policy = tiny_policy()
    with pytest.raises(RuntimeError, match="reset"):
        policy.act(np.zeros(3))
    policy.reset()
    with pytest.raises(ValueError, match=r"shape \(3,\) or \(n_envs, 3\), got shape \(4,\)"):
        policy.act(np.zeros(4))
    with pytest.raises(ValueError, match="NaN or inf"):
        policy.act(np.array([0.0, np.nan, 0.0]))
    assert policy.act(np.zeros(3)).shape == (2,)
    with pytest.raises(ValueError, match="needs the reward"):
        policy.act(np.zeros(3))
    with pytest.raises(ValueError, match="reward contains NaN"):
        policy.act(np.zeros(3), float("inf"))
    with pytest.raises(ValueError, match="switched between a single observation and a batch"):
        policy.act(np.zeros((2, 3)), np.zeros(2))
    with pytest.raises(ValueError, match="finite number"):
        policy.reset(target_return=float("nan"))
    policy.reset(target_return=[1.0, 2.0])
    with pytest.raises(ValueError, match="got 2 target returns for 3 environments"):
        policy.act(np.zeros((3, 3)))
    assert policy.act(np.zeros((2, 3))).shape == (2, 2)  # the failed call left nothing half-made


def test_inference_windows_equal_training_windows():
    """No off-by-one: with the prompt equal to the episode return, every context the policy builds
    equals the window the training sampler cuts from the recorded episode at that step."""
    env = FixedRewardEnv()
    policy = fitted_policy()
    model = policy.model
    # first pass: learn the episode return (rewards do not depend on actions)
    obs, _ = env.reset(seed=3)
    total = 0.0
    for _ in range(env.horizon):
        obs, reward, _, truncated, _ = env.step(np.zeros(2))
        total += reward
    obs, _ = env.reset(seed=3)
    policy.reset(target_return=total)
    reward, windows, observations, actions, rewards = None, [], [], [], []
    while True:
        action = policy.act(obs, reward)
        windows.append([w.clone() for w in policy._context.window()])
        observations.append(obs)
        actions.append(action)
        obs, reward, _, truncated, _ = env.step(action)
        rewards.append(reward)
        if truncated:
            break
    traj = Trajectory(np.array(observations), np.array(actions), np.array(rewards))
    assert traj.episode_return == pytest.approx(total)
    sampler = SegmentSampler([traj], policy.config.context_length)
    for t, (rtg, o, a, ts, mask) in enumerate(windows):
        ref = sampler.window(np.array([0]), np.array([t]))
        torch.testing.assert_close(mask, ref["mask"])
        torch.testing.assert_close(ts, ref["timesteps"])
        ref_rtg = model.normalize_return(ref["returns_to_go"])
        torch.testing.assert_close(rtg * mask[..., None], ref_rtg * mask[..., None], atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(o * mask[..., None], model.normalize_obs(ref["observations"]) * mask[..., None])
        torch.testing.assert_close(a * mask[..., None], model.normalize_action(ref["actions"]) * mask[..., None],
                                   atol=1e-5, rtol=1e-5)
        # and the action the policy took is what the training forward pass predicts for that window
        with torch.no_grad():
            pred = model(model.normalize_return(ref["returns_to_go"]), model.normalize_obs(ref["observations"]),
                         model.normalize_action(ref["actions"]), ref["timesteps"], ref["mask"])[0, -1]
        np.testing.assert_allclose(model.denormalize_action(pred).numpy(), actions[t], atol=1e-5)


def test_batched_equals_unbatched_with_independent_resets():
    policy = fitted_policy()
    rng = np.random.default_rng(0)
    n_envs, steps = 4, 25
    obs = rng.normal(size=(steps, n_envs, 3))
    rewards = rng.normal(size=(steps, n_envs))
    starts = np.zeros((steps, n_envs), dtype=bool)
    starts[7, 1] = starts[12, 3] = starts[13, 3] = starts[20, 0] = True
    targets = np.array([-1.0, -2.0, -3.0, -4.0])
    policy.reset(target_return=targets)
    batched = np.stack([policy.act(obs[t], rewards[t] if t else None, starts[t]) for t in range(steps)])
    for env in range(n_envs):
        single = []
        for t in range(steps):
            if t == 0 or starts[t, env]:
                policy.reset(target_return=targets[env])
                single.append(policy.act(obs[t, env]))
            else:
                single.append(policy.act(obs[t, env], rewards[t, env]))
        np.testing.assert_allclose(batched[:, env], np.stack(single), atol=1e-5, rtol=1e-5)


def test_works_with_gymnasium_vector_env():
    policy = fitted_policy()
    envs = gym.vector.SyncVectorEnv([lambda: FixedRewardEnv(horizon=10) for _ in range(3)])
    obs, _ = envs.reset(seed=0)
    policy.reset()
    reward, start = None, None
    for _ in range(25):  # crosses the autoreset boundary
        action = policy.act(obs, reward, start)
        assert action.shape == (3, 2)
        obs, reward, terminated, truncated, _ = envs.step(action)
        start = terminated | truncated  # gymnasium 0.29: obs already belongs to the next episode
    with pytest.raises(ValueError, match="episode_start must have shape"):
        policy.act(obs, reward, [True])
    with pytest.raises(ValueError, match="got 2 observations"):
        policy.act(obs[:2], reward[:2])


def test_long_episode_keeps_memory_flat():
    policy = tiny_policy()
    policy.reset()
    obs = np.zeros(3)
    process = psutil.Process()
    action = policy.act(obs)
    for _ in range(1000):
        action = policy.act(obs, -1.0)
    before = process.memory_info().rss
    buffers = policy._context.observations.data_ptr()
    for _ in range(9000):
        action = policy.act(obs, -1.0)
    growth = process.memory_info().rss - before
    assert policy._context.observations.data_ptr() == buffers
    assert policy._t[0] == 10_000 and np.all(np.isfinite(action))
    assert growth < 8 * 2**20, f"resident memory grew by {growth / 2**20:.1f} MiB over 9,000 steps"


def test_action_bounds_clip():
    policy = tiny_policy(obs_dim=1, act_dim=1)
    trajs = [Trajectory(np.ones((5, 1)) * i, np.ones((5, 1)) * 10 * i, -np.ones(5)) for i in range(4)]
    Trainer(policy, trajs, TrainConfig(steps=1, progress=False), action_low=[-0.5], action_high=[0.5]).train()
    policy.reset()
    for x in (-100.0, 0.0, 100.0):
        assert -0.5 <= policy.act(np.array([x]), None if x == -100.0 else 0.0)[0] <= 0.5


def test_action_inputs_off_makes_predictions_independent_of_past_actions():
    for flag in (True, False):
        policy = tiny_policy(action_inputs=flag)
        model = policy.model
        torch.manual_seed(0)
        rtg, obs = torch.randn(2, 8, 1), torch.randn(2, 8, 3)
        t, mask = torch.arange(8).repeat(2, 1), torch.ones(2, 8, dtype=torch.bool)
        a1, a2 = torch.randn(2, 8, 2), torch.randn(2, 8, 2)
        same = torch.allclose(model(rtg, obs, a1, t, mask), model(rtg, obs, a2, t, mask))
        assert same is (not flag)
    # and the setting survives a save/load round trip
    assert DTConfig.from_dict(tiny_policy(action_inputs=False).config.to_dict()).action_inputs is False
