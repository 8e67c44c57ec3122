import numpy as np
import pytest
import torch
from _toy import demonstrations

from dtpolicy import DTConfig, Trajectory
from dtpolicy.envs import ScalarLinearEnv
from dtpolicy.model import DecisionTransformer
from dtpolicy.prompt_dt import (
    PromptDTController,
    PromptSampler,
    PromptSettings,
    PromptTrainer,
    load_prompt_dt,
    save_prompt_dt,
    train_prompt_dt,
)
from dtpolicy.rollout import run_episode
from dtpolicy.training import TrainConfig

SETTINGS = PromptSettings(context_length=4, prompt_segments=2, segment_length=3)  # Kp = 6, 10 steps in all
TINY = dict(n_layer=1, n_head=2, n_embd=32, dropout=0.0, max_timestep=64)


def tagged_tasks(n_tasks=3, n_episodes=4, length=12):
    """Episodes whose observations say (task, episode, step), so every gathered value names its origin."""
    tasks = []
    for task in range(n_tasks):
        episodes = []
        for ep in range(n_episodes):
            steps = np.arange(length)
            obs = np.stack([np.full(length, task), np.full(length, ep), steps], axis=1).astype(float)
            episodes.append(Trajectory(obs, -steps[:, None] / 10.0, -(1.0 + steps / length)))
        tasks.append(episodes)
    return tasks


def tiny_model(obs_dim=1, act_dim=1, seed=0, settings=SETTINGS):
    torch.manual_seed(seed)
    return DecisionTransformer(DTConfig(obs_dim=obs_dim, act_dim=act_dim, context_length=settings.total_length,
                                        **TINY)).eval()


def test_sampler_prompt_from_same_task_other_episode():
    tasks = tagged_tasks()
    sampler = PromptSampler(tasks, SETTINGS)
    batch = sampler.sample(500, np.random.default_rng(0))
    obs = batch["observations"].numpy()
    kp, seg = SETTINGS.prompt_length, SETTINGS.segment_length
    window_task, window_ep = obs[:, -1, 0], obs[:, -1, 1]  # the window's last step is always real
    np.testing.assert_array_equal(window_task, batch["task"].numpy())
    np.testing.assert_array_equal(window_ep, batch["episode"].numpy())
    assert batch["mask"][:, :kp].all()  # full prompt segments
    np.testing.assert_array_equal(obs[:, :kp, 0], np.repeat(window_task[:, None], kp, 1))  # same task
    prompt_ep = obs[:, :kp, 1].reshape(-1, SETTINGS.prompt_segments, seg)
    assert (prompt_ep == prompt_ep[..., :1]).all()  # one episode per segment
    prompt_ep = prompt_ep[..., 0]
    assert (prompt_ep != window_ep[:, None]).all()  # never the window's episode
    assert (prompt_ep[:, 0] != prompt_ep[:, 1]).all()  # distinct segments
    steps = obs[:, :kp, 2].reshape(-1, SETTINGS.prompt_segments, seg)
    np.testing.assert_array_equal(np.diff(steps, axis=-1), 1)  # contiguous segments
    np.testing.assert_array_equal(steps[..., 0], batch["prompt_start"].numpy())
    np.testing.assert_array_equal(batch["timesteps"][:, :kp].numpy(), steps.reshape(-1, kp))  # absolute times
    assert set(np.unique(steps[..., 0])) == set(range(12 - seg + 1))  # every full-segment start occurs
    # the prompt's returns-to-go are its own episode's
    np.testing.assert_allclose(batch["returns_to_go"][0, :seg, 0].numpy(),
                               tasks[int(obs[0, 0, 0])][int(obs[0, 0, 1])].returns_to_go()[steps[0, 0].astype(int)],
                               rtol=1e-6)


def test_loss_mask_is_the_window_only():
    tasks = tagged_tasks()
    sampler = PromptSampler(tasks, SETTINGS)
    batch = sampler.batch(np.array([0, 1]), np.array([0, 2]), np.array([1, 11]), np.array([[1, 2], [0, 3]]),
                          np.array([[0, 9], [4, 5]]))
    kp = SETTINGS.prompt_length
    assert not batch["loss_mask"][:, :kp].any()
    assert batch["loss_mask"][:, kp:].tolist() == [[False, False, True, True], [True] * 4]
    assert batch["mask"][:, kp:].tolist() == batch["loss_mask"][:, kp:].tolist()

    # a head that predicts 0: the loss is the mean squared target over window steps; huge prompt actions
    # would dominate it if the prompt counted
    from dtpolicy.policy import DTPolicy

    policy = DTPolicy(DTConfig(obs_dim=3, act_dim=1, context_length=SETTINGS.total_length, **TINY))
    trainer = PromptTrainer(policy, tasks, SETTINGS, TrainConfig(steps=1, progress=False))

    class Zero(torch.nn.Module):
        def forward(self, x):
            return torch.zeros(*x.shape[:-1], 1)

    policy.model.predict_action = Zero()
    batch["actions"][:, :kp] = 1e3
    target = policy.model.normalize_action(batch["actions"])[..., 0]
    keep = batch["loss_mask"]
    expected = float((target[keep] ** 2).mean())
    assert float(trainer.loss(batch)) == pytest.approx(expected, rel=1e-5)
    assert expected < 100


def test_padding_between_prompt_and_window_changes_nothing():
    """Position ids count real tokens: a left-padded window sits right after the prompt, as if unpadded."""
    tasks = tagged_tasks(1, 3)
    sampler = PromptSampler(tasks, SETTINGS)
    kp = SETTINGS.prompt_length
    batch = sampler.batch(np.array([0]), np.array([0]), np.array([1]), np.array([[1, 2]]), np.array([[3, 0]]))
    assert batch["mask"][0].tolist() == [True] * kp + [False, False, True, True]
    model = tiny_model(obs_dim=3)
    keep = batch["mask"][0]
    for train_mode in (False, True):  # the fast inference pass and GPT2Model
        model.train(train_mode)
        args = (batch["returns_to_go"], batch["observations"], batch["actions"], batch["timesteps"])
        padded = model(*args, batch["mask"])[0, keep]
        compact = model(*(a[:, keep] for a in args), batch["mask"][:, keep])[0]
        torch.testing.assert_close(padded, compact, rtol=1e-5, atol=1e-5)
    # and another prompt changes the window's predictions
    other = sampler.batch(np.array([0]), np.array([0]), np.array([1]), np.array([[1, 2]]), np.array([[7, 5]]))
    model.eval()
    a = model(batch["returns_to_go"], batch["observations"], batch["actions"], batch["timesteps"], batch["mask"])
    b = model(other["returns_to_go"], other["observations"], other["actions"], other["timesteps"], other["mask"])
    assert (a[0, -1] - b[0, -1]).abs().max() > 1e-6  # small at random init, but there


def test_controller_context_matches_training_layout_on_a_recorded_episode():
    demos = demonstrations(0.5, 3, seed=1)
    env = ScalarLinearEnv(b=0.5, horizon=15)
    model = tiny_model()
    controller = PromptDTController(model, SETTINGS, demos, target_return=-7.0, seed=3)
    inputs, choices = [], []
    real_act = controller.act

    def spy(obs, reward=None, episode_start=None):
        action = real_act(obs, reward, episode_start)
        inputs.append({k: v.copy() for k, v in controller.last_inputs.items()})
        choices.append(controller.last_prompt_choice)
        return action

    controller.act = spy
    episode = run_episode(env, controller, seed=5)
    assert len(inputs) == len(episode) == 15
    assert all(c is choices[0] for c in choices)  # one prompt, drawn at the start, for the whole episode
    prompt_eps, prompt_starts = choices[0]
    sampler = PromptSampler([demos + [episode]], SETTINGS)
    kp = SETTINGS.prompt_length
    offset = -7.0 - episode.episode_return  # controller RTG = target - rewards so far; data RTG = R - same
    for t, got in enumerate(inputs):
        want = {k: v[0].numpy() for k, v in sampler.batch(np.array([0]), np.array([len(demos)]), np.array([t]),
                                                           prompt_eps, prompt_starts).items()}
        np.testing.assert_array_equal(got["mask"][0], want["mask"])
        np.testing.assert_array_equal(got["timesteps"][0], want["timesteps"])
        np.testing.assert_allclose(got["observations"][0], want["observations"], rtol=1e-6, atol=1e-7)
        real = want["mask"].copy()
        real[:kp] = False
        np.testing.assert_allclose(got["returns_to_go"][0, :kp], want["returns_to_go"][:kp], rtol=1e-6)
        np.testing.assert_allclose(got["returns_to_go"][0, real, 0] - want["returns_to_go"][real, 0], offset,
                                   rtol=1e-5, atol=1e-5)
        past = real.copy()
        past[-1] = False  # the current step's action is still a placeholder
        np.testing.assert_allclose(got["actions"][0, :kp], want["actions"][:kp], rtol=1e-6)
        np.testing.assert_allclose(got["actions"][0, past], want["actions"][past], rtol=1e-6, atol=1e-7)
        # the controller's action is the model's prediction at the window's last step on these inputs
        norm = model
        pred = model(norm.normalize_return(torch.from_numpy(got["returns_to_go"])),
                     norm.normalize_obs(torch.from_numpy(got["observations"])),
                     norm.normalize_action(torch.from_numpy(got["actions"])),
                     torch.from_numpy(got["timesteps"]), torch.from_numpy(got["mask"]))[:, -1]
        np.testing.assert_allclose(model.denormalize_action(pred).detach().numpy()[0], episode.actions[t],
                                   rtol=1e-5, atol=1e-6)


def test_batched_rows_match_single_episodes_and_restart_independently():
    demos = demonstrations(0.5, 3, seed=1)
    model = tiny_model()
    fixed = PromptSampler([demos], SETTINGS).prompt(np.array([0]), np.array([[0, 2]]), np.array([[4, 7]]))
    fixed = {k: v[0] for k, v in fixed.items()}
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(6, 3, 1))
    single = []
    for row in range(3):
        c = PromptDTController(model, SETTINGS, target_return=-5.0, prompt=fixed)
        c.reset()
        single.append([c.act(obs[0, row])] + [c.act(obs[t, row], -0.5) for t in range(1, 6)])
    batched = PromptDTController(model, SETTINGS, target_return=-5.0, prompt=fixed)
    batched.reset()
    out = [batched.act(obs[0])] + [batched.act(obs[t], np.full(3, -0.5)) for t in range(1, 6)]
    np.testing.assert_allclose(np.stack(out)[:, :, 0], np.array(single)[:, :, 0].T, rtol=1e-5, atol=1e-6)
    # restarting row 1 at step 3 makes it repeat its first action on the same observation
    batched.reset()
    batched.act(obs[0])
    batched.act(obs[1], np.full(3, -0.5))
    again = batched.act(obs[0], np.full(3, -0.5), episode_start=[False, True, False])
    np.testing.assert_allclose(again[1], single[1][0], rtol=1e-5, atol=1e-6)
    assert batched.last_inputs["mask"][1].sum() == SETTINGS.prompt_length + 1


def test_save_load_round_trip_and_training_smoke(tmp_path):
    tasks = [demonstrations(b, 3, seed=i) for i, b in enumerate((0.4, 0.6))]
    model, result, _ = train_prompt_dt(tasks, SETTINGS, dict(TINY, context_length=4),
                                       TrainConfig(steps=3, batch_size=8, progress=False), [-10.0], [10.0])
    assert len(result.losses) == 3 and np.all(np.isfinite(result.losses))
    assert model.config.context_length == SETTINGS.total_length and not model.training
    folder = save_prompt_dt(model, SETTINGS, tmp_path / "pdt", {"steps": 3})
    loaded, settings, info = load_prompt_dt(folder)
    assert settings == SETTINGS and info["steps"] == 3
    for key, value in model.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[key], value)
    assert loaded.config.normalization == model.config.normalization
    assert not any(p.suffix in (".pt", ".pkl", ".bin") for p in folder.iterdir())


def test_bad_inputs_raise_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="segment_length"):
        PromptSettings(4, 2, 0)
    short = [Trajectory(np.zeros((2, 1)), np.zeros((2, 1)), np.zeros(2))]
    with pytest.raises(ValueError, match="at least segment_length"):
        PromptSampler([short], SETTINGS)
    with pytest.raises(ValueError, match="at least one task"):
        PromptSampler([], SETTINGS)
    from dtpolicy.policy import DTPolicy

    policy = DTPolicy(DTConfig(obs_dim=3, act_dim=1, context_length=SETTINGS.total_length, **TINY))
    with pytest.raises(ValueError, match="at least 3 episodes per task"):
        PromptTrainer(policy, tagged_tasks(2, 2), SETTINGS, TrainConfig(steps=1, progress=False))
    wrong = DTPolicy(DTConfig(obs_dim=3, act_dim=1, context_length=SETTINGS.context_length, **TINY))
    with pytest.raises(ValueError, match="context_length"):
        PromptTrainer(wrong, tagged_tasks(), SETTINGS)
    sampler = PromptSampler(tagged_tasks(), SETTINGS)
    with pytest.raises(ValueError, match="inside its episode"):
        sampler.prompt(np.array([0]), np.array([[0, 1]]), np.array([[0, 10]]))
    with pytest.raises(IndexError, match="episode index"):
        sampler.prompt(np.array([0]), np.array([[0, 9]]), np.array([[0, 0]]))
    with pytest.raises(ValueError, match="shape"):
        sampler.prompt(np.array([0]), np.array([0, 1]), np.array([0, 1]))

    demos = demonstrations(0.5, 3, seed=1)
    model = tiny_model()
    with pytest.raises(ValueError, match="context_length"):
        PromptDTController(tiny_model(settings=PromptSettings(4, 1, 3)), SETTINGS, demos)
    with pytest.raises(ValueError, match="at least that many demonstrations"):
        PromptDTController(model, SETTINGS, demos[:1])
    with pytest.raises(ValueError, match="needs demonstrations"):
        PromptDTController(model, SETTINGS, [])
    with pytest.raises(ValueError, match=r"prompt\['observations'\] must have shape"):
        PromptDTController(model, SETTINGS, target_return=0.0, prompt={
            "returns_to_go": np.zeros((6, 1)), "observations": np.zeros((5, 1)), "actions": np.zeros((6, 1)),
            "timesteps": np.zeros(6, int), "mask": np.ones(6, bool)})
    controller = PromptDTController(model, SETTINGS, demos)
    assert controller.target_return == max(d.episode_return for d in demos)
    with pytest.raises(RuntimeError, match="reset"):
        controller.act(np.zeros(1))
    controller.reset()
    with pytest.raises(ValueError, match="shape"):
        controller.act(np.zeros((2, 3)))
    controller.act(np.zeros((2, 1)))
    with pytest.raises(ValueError, match="needs the reward"):
        controller.act(np.zeros((2, 1)))
    with pytest.raises(ValueError, match="batch size"):
        controller.act(np.zeros((3, 1)), np.zeros(3))
    with pytest.raises(ValueError, match="target returns"):
        controller.reset([1.0, 2.0, 3.0])
        controller.act(np.zeros((2, 1)))
    with pytest.raises(FileNotFoundError, match="not a Prompt-DT folder"):
        load_prompt_dt(tmp_path)
