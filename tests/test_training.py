import numpy as np
import pytest
import torch
from _toy import demonstrations, random_trajectories, tiny_policy

from dtpolicy import TrainConfig, Trainer
from dtpolicy.envs import ScalarLinearEnv
from dtpolicy.rollout import mean_return, rollout
from dtpolicy.sampler import SegmentSampler


def weights(policy):
    return {k: v.clone() for k, v in policy.model.state_dict().items()}


def test_fits_statistics_and_prompt_from_data():
    trajs = random_trajectories(5, 12)
    policy = tiny_policy()
    Trainer(policy, trajs, TrainConfig(steps=1, progress=False))
    obs = np.concatenate([t.observations for t in trajs])
    np.testing.assert_allclose(policy.config.normalization.obs_mean, obs.mean(0))
    np.testing.assert_allclose(policy.model.obs_std.numpy(), obs.std(0), rtol=1e-6)
    assert policy.config.target_return == pytest.approx(np.mean([t.episode_return for t in trajs]))
    assert policy.config.normalization.return_scale == pytest.approx(np.mean([abs(t.episode_return) for t in trajs]))


def test_sampler_windows_are_left_padded_suffixes():
    trajs = random_trajectories(2, 5)
    sampler = SegmentSampler(trajs, context_length=4)
    win = sampler.window(np.array([1, 1]), np.array([1, 4]))
    assert win["mask"].tolist() == [[False, False, True, True], [True, True, True, True]]
    np.testing.assert_allclose(win["observations"][0, 2:].numpy(), trajs[1].observations[:2], rtol=1e-6)
    np.testing.assert_allclose(win["returns_to_go"][1, :, 0].numpy(), trajs[1].returns_to_go()[1:5], rtol=1e-6)
    assert win["timesteps"][1].tolist() == [1, 2, 3, 4]
    assert len(sampler) == 10


def test_seeded_training_is_deterministic():
    runs = []
    for _ in range(2):
        policy = tiny_policy(seed=3)
        result = Trainer(policy, random_trajectories(4, 20), TrainConfig(steps=6, seed=11, progress=False)).train()
        runs.append((result.losses, weights(policy)))
    assert runs[0][0] == runs[1][0]
    assert all(torch.equal(runs[0][1][k], runs[1][1][k]) for k in runs[0][1])


def test_resume_from_checkpoint_matches_uninterrupted_run(tmp_path):
    data = random_trajectories(4, 20)
    full = tiny_policy(seed=3)
    reference = Trainer(full, data, TrainConfig(steps=8, warmup_steps=4, progress=False)).train()

    first = tiny_policy(seed=3)
    cfg = dict(warmup_steps=4, progress=False, checkpoint_dir=str(tmp_path / "ckpt"), checkpoint_every=2)
    trainer = Trainer(first, data, TrainConfig(steps=8, **cfg))
    calls = []
    real_loss = trainer.loss

    def crash_at_step_six(batch):
        calls.append(1)
        if len(calls) == 6:
            raise KeyboardInterrupt  # killed mid-run; the last checkpoint is step 4
        return real_loss(batch)

    trainer.loss = crash_at_step_six
    with pytest.raises(KeyboardInterrupt):
        trainer.train()
    resumed_policy = tiny_policy(seed=99)  # a fresh process: different initial weights
    resumed = Trainer(resumed_policy, data, TrainConfig(steps=8, **cfg)).train()
    assert resumed.resumed_from == 4
    assert resumed.losses == reference.losses[4:]
    final, ref = weights(resumed_policy), weights(full)
    assert all(torch.equal(final[k], ref[k]) for k in ref)


def test_checkpoint_for_another_model_is_refused(tmp_path):
    data = random_trajectories(2, 10)
    cfg = TrainConfig(steps=1, progress=False, checkpoint_dir=str(tmp_path))
    Trainer(tiny_policy(), data, cfg).train()
    with pytest.raises(ValueError, match="different policy configuration"):
        Trainer(tiny_policy(n_embd=16), data, cfg).train()


def test_invalid_train_config():
    with pytest.raises(ValueError, match="steps must be >= 1"):
        TrainConfig(steps=0)


def test_finetune_on_ten_demonstrations_improves_a_task_the_model_does_badly_on():
    policy = tiny_policy(obs_dim=1, act_dim=1, context_length=10)
    Trainer(policy, demonstrations(b=0.5, n=50, seed=0),
            TrainConfig(steps=150, warmup_steps=20, learning_rate=3e-3, progress=False)).train()
    new_task = ScalarLinearEnv(b=-0.5)  # the input acts the other way round
    before = mean_return(rollout(new_task, policy, 10, seed=500))
    demos = demonstrations(b=-0.5, n=10, seed=100)
    policy.finetune(demos, steps=300, progress=False)
    after = mean_return(rollout(new_task, policy, 10, seed=500))
    assert policy.config.target_return == pytest.approx(np.mean([t.episode_return for t in demos]))
    assert before < 10 * mean_return(demos)  # badly: far worse than the demonstrations
    assert after > mean_return(demos)  # at least as good as its ten demonstrations
    assert after > before + 100
