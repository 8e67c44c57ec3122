import numpy as np
import pytest
from _toy import tiny_policy

from dtpolicy.envs.tasks import task_family
from dtpolicy.evaluation import EvaluationResult, TaskResult, episode_seeds, evaluate, run_episodes
from dtpolicy.rollout import FunctionController


@pytest.mark.parametrize("task, obs_dim, act_dim", [("he1", 1, 2), ("cdr", 10, 5)])
def test_batched_path_reproduces_sequential_episodes(task, obs_dim, act_dim):
    spec = task_family(task, "test_out")[2]
    policy = tiny_policy(obs_dim=obs_dim, act_dim=act_dim)
    seeds = episode_seeds(spec, 3, seed=0)
    batched, div_b, traj_b = run_episodes(policy, spec, seeds, batched=True, record=True)
    single, div_s, traj_s = run_episodes(policy, spec, seeds, batched=False, record=True)
    np.testing.assert_allclose(batched, single, rtol=1e-5)
    assert not div_b.any() and not div_s.any()
    for a, b in zip(traj_b, traj_s, strict=True):
        assert len(a) == len(b)
        np.testing.assert_allclose(a.observations, b.observations, rtol=1e-5, atol=1e-6)


def test_evaluate_with_a_factory_and_normalisation():
    specs = task_family("he1", "test_in")[:2]
    zero = evaluate(FunctionController(lambda obs: np.zeros(2)), "he1", specs=specs, n_episodes=3, progress=False)
    again = evaluate(lambda spec, env: FunctionController(lambda obs: np.zeros(env.n_action)), "he1", specs=specs,
                     n_episodes=3, progress=False, name="zero")
    assert zero.mean_returns().tolist() == again.mean_returns().tolist()
    assert again.controller == "zero" and len(again.tasks) == 2 and all(len(t.returns) == 3 for t in again.tasks)
    assert episode_seeds(specs[0], 3, 0) != episode_seeds(specs[1], 3, 0)


def test_scores(tmp_path):
    result = EvaluationResult("x", "test_in", "c", 2, [TaskResult({}, [2.0, 4.0]), TaskResult({}, [-1.0])])
    np.testing.assert_allclose(result.normalized_scores([4.0, 1.0], [2.0, -3.0]), [0.5, 0.5])
    np.testing.assert_allclose(result.ceiling_fraction([0.0, -2.0], [6.0, 0.0]), [0.5, 0.5])
    with pytest.raises(ValueError, match="one expert and one medium return per task"):
        result.normalized_scores([1.0], [0.0])
    assert '"mean_returns"' in result.save(tmp_path / "r.json").read_text()


def test_reference_seeds_reproduce_the_datasets_reference_returns():
    from pathlib import Path

    from dtpolicy.data.offline import OfflineDataset
    from dtpolicy.evaluation import named_controller, reference_seeds, summarize

    root = Path(__file__).resolve().parents[1] / "datasets"
    dataset = OfflineDataset(root, "he1")
    specs = dataset.specs("test_out")[:2]
    refs = dataset.reference_returns("test_out")[:2]
    seeds = reference_seeds(dataset, "test_out")
    for name in ("expert", "zero"):
        result = evaluate(named_controller(name, dataset, "test_out"), "he1", "test_out", 0, specs=specs,
                          env_seeds=seeds, progress=False)
        np.testing.assert_allclose(result.mean_returns(), [r[name] for r in refs], rtol=1e-6)
    summary = summarize(result, refs)
    np.testing.assert_allclose(summary["ceiling_fraction"], [0.0, 0.0], atol=1e-9)


def test_trajectory_plot(tmp_path):
    from _toy import random_trajectories

    from dtpolicy.plots import plot_trajectories

    path = plot_trajectories({"a": random_trajectories(3, 12), "b": random_trajectories(2, 10, seed=1)},
                             tmp_path / "fig.png", title="t")
    assert path.stat().st_size > 10_000 and path.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match="at least one controller"):
        plot_trajectories({}, tmp_path / "x.png")
