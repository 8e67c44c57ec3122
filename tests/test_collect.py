"""Behaviour policies, offline datasets and ``dtpolicy collect`` (quick configurations, tiny PPO budgets)."""

from __future__ import annotations

import json
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("controlgym")

from dtpolicy import cli  # noqa: E402
from dtpolicy.behaviour import ACTION_BOUNDS, BehaviourPolicy, action_bound  # noqa: E402
from dtpolicy.data import collect as collect_mod  # noqa: E402
from dtpolicy.data.collect import DivergedEpisodesError, collect, default_config  # noqa: E402
from dtpolicy.data.offline import OfflineDataset, episode_path  # noqa: E402
from dtpolicy.envs import TASKS, task_family  # noqa: E402

N_UNITS_HE1 = 1 + 48 + (30 * 2 + 18 * 3) + 1  # base, fine-tunes, episode files, references


def _snapshot(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (relative path -> bytes), ignoring the wall-time-bearing JSON."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _strip_times(obj: object) -> object:
    if isinstance(obj, dict):
        return {k: _strip_times(v) for k, v in obj.items() if "wall_time" not in k and k not in ("bytes",)}
    if isinstance(obj, list):
        return [_strip_times(v) for v in obj]
    return obj


@pytest.fixture(scope="module")
def he1_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A quick he1 dataset made through the CLI."""
    root = tmp_path_factory.mktemp("datasets")
    assert cli.main(["collect", "he1", "--quick", "--root", str(root), "--no-progress"]) == 0
    return root


# ------------------------------------------------------------------------------------------------ end to end
def test_quick_collection_layout(he1_root: Path) -> None:
    d = he1_root / "he1"
    card = (d / "README.md").read_text()
    assert card.startswith("---\n") and "\n---\n" in card[4:]
    assert "task_categories:" in card and "license:" in card
    meta = json.loads((d / "metadata.json").read_text())
    assert meta["task"] == "he1" and meta["settings"]["quick"] is True
    assert {s: len(v) for s, v in meta["splits"].items()} == {"train": 30, "test_in": 9, "test_out": 9, "nominal": 1}
    assert len(list((d / "data").rglob("*.npz"))) == 30 * 2 + 18 * 3
    policies = {p.name for p in (d / "policies").iterdir() if p.is_dir()}
    assert {"base-expert", "base-medium", "base-ppo"} <= policies
    assert len([p for p in policies if p.endswith("-expert") and p != "base-expert"]) == 48
    # no pickle anywhere: only JSON, safetensors, npz (arrays + a unicode string) and the card
    suffixes = {p.suffix for p in d.rglob("*") if p.is_file()}
    assert suffixes <= {".json", ".safetensors", ".npz", ".md"}
    for npz in (d / "data").rglob("*.npz"):
        with np.load(npz, allow_pickle=False) as f:
            assert all(f[k].dtype != object for k in f.files)
    # behaviours record returns and training steps
    for name, info in meta["behaviours"].items():
        assert info["steps"] >= 0 and "task" in info, name
    sel = meta["base_training"]["selection"]
    assert sel["medium_steps"] < sel["expert_steps"]
    assert meta["ppo_steps"]["total"] >= meta["ppo_steps"]["base"]
    assert meta["reference_returns"]["test_in"][0]["ceiling_kind"] == "lqg_expected_return"


def test_second_run_does_no_work(he1_root: Path) -> None:
    before = _snapshot(he1_root / "he1")
    meta = collect("he1", he1_root, default_config("he1", quick=True), progress=False)
    assert meta["work_done"] == 0
    assert _snapshot(he1_root / "he1") == before


def test_interrupted_run_completes(he1_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Kill the run midway through the episodes; a rerun finishes and gives the same dataset."""
    calls = {"n": 0}
    original = collect_mod._Collector.episode_unit

    def flaky(self: collect_mod._Collector, *args: object) -> None:
        calls["n"] += 1
        if calls["n"] > 20:
            raise KeyboardInterrupt
        original(self, *args)

    monkeypatch.setattr(collect_mod._Collector, "episode_unit", flaky)
    with pytest.raises(KeyboardInterrupt):
        collect("he1", tmp_path, default_config("he1", quick=True), progress=False)
    assert not (tmp_path / "he1" / "metadata.json").exists()
    assert len(list((tmp_path / "he1" / "data").rglob("*.npz"))) == 20
    monkeypatch.setattr(collect_mod._Collector, "episode_unit", original)
    meta = collect("he1", tmp_path, default_config("he1", quick=True), progress=False)
    assert meta["work_done"] == 30 * 2 + 18 * 3 - 20 + 1  # remaining episode files + references
    reference = json.loads((he1_root / "he1" / "metadata.json").read_text())
    assert _strip_times(json.loads((tmp_path / "he1" / "metadata.json").read_text())) == _strip_times(reference)
    # deleting a policy and its episodes recomputes exactly those
    shutil.rmtree(tmp_path / "he1" / "policies" / "test_out-04-expert")
    for b in ("expert", "medium"):
        (tmp_path / "he1" / episode_path("train", 7, b)).unlink()
    meta = collect("he1", tmp_path, default_config("he1", quick=True), progress=False)
    assert meta["work_done"] == 3
    again = OfflineDataset(tmp_path, "he1").trajectories("train", "expert", 7)
    first = OfflineDataset(he1_root, "he1").trajectories("train", "expert", 7)
    assert all(np.array_equal(a.actions, b.actions) for a, b in zip(again, first, strict=True))


def test_settings_mismatch_refuses_to_resume(he1_root: Path, tmp_path: Path) -> None:
    shutil.copytree(he1_root / "he1", tmp_path / "he1")
    with pytest.raises(ValueError, match="other settings"):
        collect("he1", tmp_path, default_config("he1", quick=True, seed=1), progress=False)


# ------------------------------------------------------------------------------------------------ loader
def test_loader_api(he1_root: Path) -> None:
    ds = OfflineDataset(he1_root, "he1")
    assert ds.specs("test_out") == task_family("he1", "test_out")
    assert ds.specs("train")[4].index == 4
    trajs = ds.trajectories("train", "expert", task_index=4)
    cfg = ds.metadata["settings"]
    assert len(trajs) == cfg["train_episodes"]
    t = trajs[0]
    assert t.observations.shape == (50, 1) and t.actions.shape == (50, 2) and t.rewards.shape == (50,)
    assert t.metadata["task_spec"] == ds.specs("train")[4].to_dict()
    assert t.metadata["behaviour"] == "expert" and t.metadata["policy"] == "train-04-expert"
    assert np.all(np.abs(t.actions) <= action_bound("he1"))
    assert len(ds.trajectories("train", "medium")) == 30 * cfg["train_episodes"]
    test = ds.trajectories("test_in", "expert", task_index=1)
    assert len(test) == cfg["test_demos"] + cfg["test_episodes"]
    assert [x.metadata["role"] for x in ds.demonstrations("test_in", 1)] == ["demo"] * cfg["test_demos"]
    assert len(ds.demonstrations("test_in", 1, k=1)) == 1
    zero = ds.trajectories("test_in", "zero", task_index=1)
    assert all(np.all(z.actions == 0) for z in zero)
    # reference episodes of every behaviour share simulator seeds
    ref_expert = [x.metadata["env_seed"] for x in test if x.metadata["role"] == "reference"]
    assert ref_expert == [z.metadata["env_seed"] for z in zero]
    with pytest.raises(LookupError):
        ds.trajectories("train", "zero")
    with pytest.raises(ValueError):
        ds.specs("nope")


def test_reference_returns_and_normalized_score(he1_root: Path) -> None:
    ds = OfflineDataset(he1_root, "he1")
    for split in ("test_in", "test_out"):
        refs = ds.reference_returns(split)
        assert len(refs) == 9
        for i, r in enumerate(refs):
            assert {"expert", "medium", "zero", "ceiling"} <= set(r)
            assert r["ceiling"] > max(r["expert"], r["medium"], r["zero"])  # LQG is the physical limit
            assert ds.normalized_score(split, i, r["expert"]) == pytest.approx(1.0)
            assert ds.normalized_score(split, i, r["medium"]) == pytest.approx(0.0)
            mid = 0.5 * (r["expert"] + r["medium"])
            assert ds.normalized_score(split, i, mid) == pytest.approx(0.5)
            ref = [x for x in ds.trajectories(split, "expert", i) if x.metadata["role"] == "reference"]
            assert r["expert"] == pytest.approx(np.mean([x.episode_return for x in ref]))
    assert len(ds.reference_returns("train")) == 30


def test_behaviour_policy_from_dataset_reproduces_episode(he1_root: Path) -> None:
    """Replaying a stored episode's seed with the saved policy gives the stored actions."""
    from dtpolicy.behaviour.rollout import run_batch
    from dtpolicy.behaviour.vec_env import batched_env

    ds = OfflineDataset(he1_root, "he1")
    spec = ds.specs("test_out")[2]
    traj = ds.trajectories("test_out", "expert", 2)[0]
    env = batched_env("he1", [spec])
    batch = run_batch(env, ds.policy("test_out-02-expert"), seed=[traj.metadata["env_seed"]])
    np.testing.assert_allclose(batch.actions[0], traj.actions, rtol=1e-6, atol=1e-7)
    assert batch.returns[0] == pytest.approx(traj.episode_return, rel=1e-6)


# ------------------------------------------------------------------------------------------------ policies
def _random_policy(seed: int = 0, obs_dim: int = 3, act_dim: int = 2) -> BehaviourPolicy:
    rng = np.random.default_rng(seed)
    layers = [(rng.standard_normal((16, obs_dim)), rng.standard_normal(16)),
              (rng.standard_normal((16, 16)), rng.standard_normal(16))]
    return BehaviourPolicy(layers, (rng.standard_normal((act_dim, 16)), rng.standard_normal(act_dim)),
                           log_std=np.full(act_dim, -1.0), action_scale=[2.0, 0.5], obs_mean=rng.standard_normal(3),
                           obs_std=np.ones(obs_dim) * 2, info={"name": "random", "steps": 7})


def test_behaviour_policy_save_load_identical(tmp_path: Path) -> None:
    pol = _random_policy()
    pol.save(tmp_path / "p")
    assert sorted(p.name for p in (tmp_path / "p").iterdir()) == ["config.json", "model.safetensors"]
    assert not zipfile.is_zipfile(tmp_path / "p" / "model.safetensors")
    obs = np.random.default_rng(1).standard_normal((32, 3)) * 3
    for det in (True, False):
        a = pol.copy(deterministic=det, seed=5)
        b = BehaviourPolicy.load(tmp_path / "p", deterministic=det, seed=5)
        a.reset()
        b.reset()
        assert np.array_equal(a.act(obs), b.act(obs))
        assert np.array_equal(a.act(obs[0]), b.act(obs[0]))
    loaded = BehaviourPolicy.load(tmp_path / "p")
    assert loaded.info == {"name": "random", "steps": 7}
    # deterministic: a batch equals row-by-row; actions respect the bound
    det = loaded.copy(deterministic=True)
    batch = det.act(obs)
    assert np.allclose(batch, np.stack([det.act(o) for o in obs]))
    assert np.all(np.abs(batch) <= [2.0, 0.5])
    # stochastic: seeded, reseeded by reset(seed=...), and different from the mean
    sto = loaded.copy(deterministic=False, seed=3)
    first = sto.act(obs)
    sto.reset(seed=3)
    assert np.array_equal(sto.act(obs), first)
    assert not np.array_equal(first, batch)
    with pytest.raises(ValueError):
        det.act(np.zeros(4))
    with pytest.raises(FileNotFoundError):
        BehaviourPolicy.load(tmp_path / "missing")


def test_from_sb3_matches_sb3_predict() -> None:
    """The exported actor gives SB3's deterministic action (after the env adapter's normalisation/scaling)."""
    import torch

    from dtpolicy.behaviour.ppo import PPOConfig, _make_vec, _new_ppo

    spec = task_family("ac4", "train")[0]
    cfg = PPOConfig(n_envs=4)
    scale, mean, std = action_bound("ac4"), np.array([0.1, -0.2]), np.array([0.5, 2.0])
    vec = _make_vec("ac4", [spec], 4, cfg, scale, mean, std, seed=0)
    model = _new_ppo(vec, cfg, 50, 4, 3e-4, seed=0)
    with torch.no_grad():  # make the head non-trivial
        model.policy.action_net.weight.normal_()
    pol = BehaviourPolicy.from_sb3(model.policy, scale, mean, std, clip_obs=cfg.clip_obs, deterministic=True)
    raw = np.random.default_rng(0).standard_normal((20, 2))
    normalised = np.clip((raw - mean) / std, -10, 10).astype(np.float32)
    sb3, _ = model.predict(normalised, deterministic=True)
    np.testing.assert_allclose(pol.act(raw), np.clip(sb3, -1, 1) * scale, rtol=1e-5, atol=1e-6)
    assert np.allclose(pol.log_std, model.policy.log_std.detach().numpy())


def test_ppo_state_round_trip(he1_root: Path, tmp_path: Path) -> None:
    from dtpolicy.behaviour.ppo import PPOState

    state = PPOState.load(he1_root / "he1" / "policies" / "base-ppo")
    state.save(tmp_path / "s")
    again = PPOState.load(tmp_path / "s")
    assert again.tensors.keys() == state.tensors.keys()
    assert all(np.array_equal(again.tensors[k], state.tensors[k]) for k in state.tensors)
    assert again.config == state.config and again.steps == state.steps


def test_vec_env_truncates_at_horizon() -> None:
    from dtpolicy.behaviour.vec_env import BatchedVecEnv, batched_env

    specs = task_family("he1", "train")[:2]
    env = BatchedVecEnv(batched_env("he1", specs * 2), action_bound("he1"), np.zeros(1), np.ones(1), seed=3)
    obs = env.reset()
    assert obs.shape == (4, 1) and obs.dtype == np.float32
    for t in range(50):
        obs, rew, done, infos = env.step(np.ones((4, 2)))
        assert done.all() == (t == 49)
    assert all(i["TimeLimit.truncated"] and "terminal_observation" in i for i in infos)
    assert env.env.step_count == 0 and len(env.episode_returns) == 1


def test_action_bounds_cover_all_tasks() -> None:
    assert set(ACTION_BOUNDS) == set(TASKS)
    for task in TASKS:
        assert np.all(action_bound(task) > 0)


# ------------------------------------------------------------------------------------------------ divergence
def test_diverged_episodes_are_dropped_and_counted(tmp_path: Path) -> None:
    """With a low threshold a third of zero-control he1 episodes 'diverge': dropped, counted, replaced."""
    from dtpolicy.references import ZeroController

    cfg = default_config("he1", quick=True, divergence_threshold=3.0, max_retries=10)
    col = collect_mod._Collector(tmp_path, cfg, progress=False)
    spec = col.specs["test_in"][0]
    out, dropped, dropped_returns = col.run_episodes(spec, ZeroController(2), 12, seed=1,
                                                     meta=lambda i, s: {"env_seed": s})
    assert len(out) == 12 and dropped > 0 and len(dropped_returns) == dropped
    assert all(not t.metadata.get("diverged") for t in out)
    assert len({t.metadata["env_seed"] for t in out}) == 12
    # every episode diverges: fail loudly
    col.cfg.divergence_threshold = 1e-3
    with pytest.raises(DivergedEpisodesError, match="diverged"):
        col.run_episodes(spec, ZeroController(2), 4, seed=1, meta=lambda i, s: {})


def test_divergence_recorded_in_file_metadata(tmp_path: Path) -> None:
    cfg = default_config("he1", quick=True, divergence_threshold=3.0, max_retries=10, test_episodes=12)
    col = collect_mod._Collector(tmp_path, cfg, progress=False)
    spec = col.specs["test_in"][0]
    col.episode_unit("test_in", spec, "zero")
    from dtpolicy.data.storage import read_metadata

    meta = read_metadata(tmp_path / "he1" / episode_path("test_in", 0, "zero"))
    assert meta["n_diverged_dropped"] > 0 and meta["n_episodes"] == cfg.test_episodes


# ------------------------------------------------------------------------------------------------ PDE
def test_quick_collection_cdr(tmp_path: Path) -> None:
    meta = collect("cdr", tmp_path, default_config("cdr", quick=True), progress=False)
    ds = OfflineDataset(tmp_path, "cdr")
    t = ds.trajectories("test_out", "expert", 8)[0]
    assert t.observations.shape == (100, 10) and t.actions.shape == (100, 5)
    refs = ds.reference_returns("test_in")
    assert refs[0]["ceiling_kind"] == "lq_tracking_measured" and refs[0]["ceiling"] is not None
    assert meta["diverged"]["dropped_episodes"] == 0
