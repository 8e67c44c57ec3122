"""Table I pieces: the d3rlpy BC / CQL wrapper (dtpolicy.baselines), the single-task data (dtpolicy.data.single)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dtpolicy.trajectory import Trajectory

d3rlpy = pytest.importorskip("d3rlpy")

from dtpolicy.baselines import BaselineConfig, BaselineController, to_mdp_dataset, train_baseline  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _trajs(n=4, lengths=(5, 7, 6, 5), obs_dim=3, act_dim=2, seed=0):
    rng = np.random.default_rng(seed)
    return [Trajectory(rng.normal(size=(t, obs_dim)), 0.5 * np.tanh(rng.normal(size=(t, act_dim))),
                       -rng.random(t) * 100) for t in lengths[:n]]


def test_mdp_dataset_terminals_timeouts_and_shapes():
    trajs = _trajs()
    ds = to_mdp_dataset(trajs)
    assert len(ds.episodes) == 4
    for ep, t in zip(ds.episodes, trajs, strict=True):
        assert ep.observations.shape == (len(t), 3) and ep.observations.dtype == np.float32
        assert ep.actions.shape == (len(t), 2)
        assert ep.rewards.shape == (len(t), 1)
        np.testing.assert_allclose(ep.rewards[:, 0], t.rewards.astype(np.float32))
        np.testing.assert_allclose(ep.observations, t.observations.astype(np.float32))
        assert not ep.terminated  # time limit, not an absorbing state
        assert ep.transition_count == len(t) - 1  # d3rlpy: the last step of a timeout has no next observation


def test_mdp_dataset_bad_inputs():
    with pytest.raises(ValueError, match="at least one"):
        to_mdp_dataset([])
    with pytest.raises(TypeError):
        to_mdp_dataset([np.zeros((3, 2))])
    a, b = _trajs(1)[0], _trajs(1, obs_dim=4)[0]
    with pytest.raises(ValueError, match="share"):
        to_mdp_dataset([a, b])
    with pytest.raises(ValueError, match="fewer than 2"):
        to_mdp_dataset([Trajectory(np.zeros((1, 3)), np.zeros((1, 2)), np.zeros(1))])


def test_config_validation():
    with pytest.raises(ValueError, match="algorithm"):
        BaselineConfig(algorithm="iql")
    with pytest.raises(ValueError, match="steps"):
        BaselineConfig(steps=0)
    with pytest.raises(ValueError, match="hidden_units"):
        BaselineConfig(hidden_units=())
    assert json.loads(json.dumps(BaselineConfig().to_dict()))["hidden_units"] == [256, 256]


@pytest.mark.parametrize("algorithm", ["bc", "cql"])
def test_controller_interface_tiny_run(algorithm):
    import torch

    torch.set_num_threads(1)
    trajs = _trajs()
    cfg = BaselineConfig(algorithm=algorithm, steps=3, batch_size=8, hidden_units=(8,), n_action_samples=2)
    ctrl = train_baseline(trajs, cfg, action_bound=[0.1, 0.2])
    assert isinstance(ctrl, BaselineController) and ctrl.supports_batch
    assert ctrl.info["algorithm"] == algorithm and ctrl.info["train_seconds"] > 0
    ctrl.reset()
    ctrl.reset(target_return=-5.0)
    obs = np.random.default_rng(1).normal(size=(6, 3)) * 100  # far outside the data: exercises clipping
    u = ctrl.act(obs, reward=np.zeros(6), episode_start=np.ones(6, dtype=bool))
    assert u.shape == (6, 2) and np.all(np.isfinite(u))
    assert np.all(np.abs(u) <= np.array([0.1, 0.2]) + 1e-12)
    # memoryless and row-independent: one row alone gives the same action
    np.testing.assert_allclose(ctrl.act(obs[2]), u[2], rtol=1e-5, atol=1e-7)
    assert ctrl.act(obs[0]).shape == (2,)
    with pytest.raises(ValueError, match="shape"):
        ctrl.act(np.zeros((2, 4)))
    with pytest.raises(ValueError, match="NaN"):
        ctrl.act(np.full((1, 3), np.nan))


def test_seeded_and_bad_bound():
    cfg = BaselineConfig(algorithm="bc", steps=3, batch_size=8, hidden_units=(8,), seed=3)
    obs = np.ones((2, 3))
    a = train_baseline(_trajs(), cfg).act(obs)
    b = train_baseline(_trajs(), cfg).act(obs)
    np.testing.assert_allclose(a, b)
    with pytest.raises(ValueError, match="bound"):
        train_baseline(_trajs(), cfg, action_bound=[0.0, 1.0])
    with pytest.raises(ValueError, match="bounds"):
        BaselineController(None, np.array([1.0]), np.array([-1.0]), 3)


def test_controller_on_batched_simulator():
    """A few BC steps on he1's single-task data, scored on its recorded reference seeds."""
    from dtpolicy.data.single import SingleTaskDataset
    from dtpolicy.evaluation import run_seeded_episodes

    if not (ROOT / "datasets" / "he1" / "single" / "metadata.json").is_file():
        pytest.skip("no single-task he1 dataset")
    data = SingleTaskDataset(ROOT / "datasets", "he1")
    trajs = data.trajectories("expert")
    assert len(trajs) == 50 and all(t.metadata["role"] == "train" for t in trajs)
    assert data.spec.split == "nominal"
    ctrl = train_baseline(trajs[:5], BaselineConfig(algorithm="bc", steps=2, batch_size=16, hidden_units=(8,)),
                          data.action_bound)
    returns, diverged = run_seeded_episodes(ctrl, data.spec, data.reference_seeds(4))
    assert returns.shape == (4,) and np.all(np.isfinite(returns)) and not diverged.any()


def test_single_dataset_reference_episodes_replay():
    """The stored reference episodes are reproduced exactly by their recorded simulator seeds."""
    from dtpolicy.data.single import SingleTaskDataset
    from dtpolicy.evaluation import run_seeded_episodes

    if not (ROOT / "datasets" / "he1" / "single" / "metadata.json").is_file():
        pytest.skip("no single-task he1 dataset")
    data = SingleTaskDataset(ROOT / "datasets", "he1")
    refs = data.reference_returns()
    assert refs["medium"] < refs["expert"]
    seeds = data.reference_seeds()
    assert len(seeds) == 50 and [int(t.metadata["env_seed"]) for t in data.reference("expert")] == seeds
    expert = data.reference("expert")
    policy = __import__("dtpolicy.behaviour", fromlist=["BehaviourPolicy"]).BehaviourPolicy.load(
        ROOT / "datasets" / "he1" / "policies" / "base-expert", deterministic=True)
    returns, _ = run_seeded_episodes(policy, data.spec, seeds[:5])
    np.testing.assert_allclose(returns, [t.episode_return for t in expert[:5]], rtol=1e-5)
    assert float(data.normalized_score(refs["expert"])) == pytest.approx(1.0)
    assert float(data.normalized_score(refs["medium"])) == pytest.approx(0.0)
    with pytest.raises(ValueError, match="asked for"):
        data.reference_seeds(51)
    with pytest.raises(LookupError):
        data.trajectories("zero")


def test_collect_single_small(tmp_path):
    """collect_single writes the layout, refuses other settings, and needs the behaviour policies."""
    import shutil

    from dtpolicy.data.single import SingleConfig, SingleTaskDataset, collect_single

    src = ROOT / "datasets" / "he1" / "policies"
    if not (src / "base-expert").is_dir():
        pytest.skip("no he1 behaviour policies")
    for name in ("base-expert", "base-medium"):
        shutil.copytree(src / name, tmp_path / "he1" / "policies" / name)
    cfg = SingleConfig(train_episodes=3, reference_episodes=2)
    meta = collect_single("he1", tmp_path, cfg, progress=False)
    assert sorted(p.name for p in (tmp_path / "he1" / "single").iterdir()) == [
        "metadata.json", "reference-expert.npz", "reference-medium.npz", "reference-zero.npz",
        "train-expert.npz", "train-medium.npz"]
    data = SingleTaskDataset(tmp_path, "he1")
    assert len(data.trajectories("medium")) == 3 and len(data.reference_seeds()) == 2
    # training episodes of expert and medium share simulator seeds; reference ones use other seeds
    assert ([t.metadata["env_seed"] for t in data.trajectories("expert")]
            == [t.metadata["env_seed"] for t in data.trajectories("medium")])
    assert set(data.reference_seeds()).isdisjoint(t.metadata["env_seed"] for t in data.trajectories("expert"))
    assert collect_single("he1", tmp_path, cfg, progress=False) == meta  # complete: read back
    with pytest.raises(ValueError, match="collected with"):
        collect_single("he1", tmp_path, SingleConfig(train_episodes=4, reference_episodes=2), progress=False)
    with pytest.raises(FileNotFoundError):
        SingleTaskDataset(tmp_path, "ac4")
