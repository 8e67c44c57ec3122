"""The controlgym adapter (dtpolicy.envs.controlgym_env), the task families (dtpolicy.envs.tasks) and registration."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import dtpolicy.envs as E
from dtpolicy.envs import ControlGymEnv, TaskSpec, make, task_family
from dtpolicy.envs.controlgym_env import continuous_matrices
from dtpolicy.envs.tasks import (
    BURGERS_OOD,
    CDR_OOD,
    DIMS,
    PERTURBATION_SIZES,
    actuator_points,
    perturbation_matrices,
    validate_params,
)

LINEAR = ("he1", "ac4", "cm3")


def _episode(env: ControlGymEnv, seed: int | None, n_steps: int | None = None):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(123)
    observations, rewards, flags = [obs], [], []
    for _ in range(n_steps or env.n_steps):
        obs, reward, terminated, truncated, info = env.step(0.1 * rng.standard_normal(env.n_action))
        observations.append(obs)
        rewards.append(reward)
        flags.append((terminated, truncated))
        if terminated or truncated:
            break
    return np.array(observations), np.array(rewards), flags


# ---------------------------------------------------------------------------------------------- gymnasium API
@pytest.mark.parametrize("task", E.TASKS)
def test_check_env_spaces_and_settings(task):
    env = make(task)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gymnasium's advice about unbounded Box spaces
        check_env(env)
    n_s, n_a, n_o = DIMS[task]
    assert (env.n_state, env.n_action, env.n_observation) == (n_s, n_a, n_o)
    assert env.inner.n_state == n_s and env.inner.n_action == n_a and env.inner.n_observation == n_o
    for space, n in ((env.observation_space, n_o), (env.action_space, n_a)):
        assert isinstance(space, gymnasium.spaces.Box) and space.dtype == np.float64 and space.shape == (n,)
        assert np.all(np.isinf(space.low)) and np.all(np.isinf(space.high))
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float64 and obs in env.observation_space and info["state"].shape == (n_s,)
    assert env.task == task and env.task_spec.split == "nominal" and env.spec_params == env.task_spec.params
    settings = {"he1": (50, 0.05), "ac4": (50, 0.05), "cm3": (50, 0.25), "cdr": (100, 0.1), "burgers": (100, 0.05)}
    assert (env.n_steps, env.sample_time) == settings[task]
    if task in LINEAR:
        assert env.inner.noise_cov == 0.01 and env.perturbation is None
    else:
        assert env.inner.process_noise_cov == 0 and env.inner.sensor_noise_cov == 0.25


def test_pde_targets_and_parameters():
    cdr = make("cdr", {"nu": 0.02, "c": 0.15, "zeta": -0.05, "phi": 0.09})
    x, length = cdr.inner.domain_coordinates, cdr.inner.domain_length
    assert np.allclose(cdr.inner.target_state, 0.5 - 0.5 / np.cosh(20 * x - 10 * length))
    assert np.array_equal(cdr.target_state, cdr.inner.target_state)
    i = cdr.inner
    assert (i.diffusivity_constant, i.convective_velocity, i.reaction_constant, i.control_sup_width) == (
        0.02, 0.15, -0.05, 0.09)
    burgers = make("burgers", {"nu": 0.003, "phi": 0.15})
    assert np.allclose(burgers.inner.target_state, -0.1 * np.cos(2 * np.pi * x / length))
    assert burgers.inner.diffusivity_constant == 0.003 and burgers.inner.control_sup_width == 0.15
    assert burgers.task_spec.split == "custom"


@pytest.mark.parametrize("task", ["he1", "cm3", "cdr"])
def test_same_seed_same_episode(task):
    a, b, c = (_episode(make(task), seed) for seed in (7, 7, 8))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])
    # time limit is truncation, never termination
    assert all(not t for t, _ in a[2][:-1]) and a[2][-1] == (False, True) and len(a[1]) == make(task).n_steps
    # a following unseeded reset continues deterministically
    env1, env2 = make(task), make(task)
    _episode(env1, 3, 2)
    _episode(env2, 3, 2)
    assert np.array_equal(_episode(env1, None, 3)[0], _episode(env2, None, 3)[0])


def test_burgers_same_seed_and_make_seed():
    a, b = (_episode(make("burgers"), 5, n_steps=2) for _ in range(2))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    # make(seed=...) seeds the first reset()
    env = make("he1", seed=11)
    assert np.array_equal(_episode(env, None)[0], _episode(make("he1"), 11)[0])


def test_step_api_rules():
    env = make("he1")
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step([0.0, 0.0])
    env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step([0.1, -0.2])  # a list is fine
    assert isinstance(reward, float) and not terminated and not truncated and info["diverged"] is False
    for bad in ([0.0], [[0.0, 0.0]], 0.0, np.zeros(3), "ab"):
        with pytest.raises(ValueError, match=r"\(2,\)"):
            env.step(bad)
    with pytest.raises(ValueError, match="finite"):
        env.step([np.nan, 0.0])
    for _ in range(49):
        *_, truncated, _ = env.step(np.zeros(2))
    assert truncated
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros(2))
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"foo": 1})
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        env.reset(options={"state": np.zeros(3)})
    x0 = np.array([0.1, -0.2, 0.3, 0.0])
    _, info = env.reset(seed=1, options={"state": x0})
    assert np.array_equal(info["state"], x0) and np.array_equal(env.inner.state, x0)
    _, info = env.reset(seed=1)
    assert not np.allclose(info["state"], x0) and np.array_equal(env.inner.init_state, np.zeros(4))


def test_gymnasium_make_and_vector_envs():
    for task, env_id in E.ENV_IDS.items():
        assert env_id == f"dtpolicy/{task}-v0" and env_id in gymnasium.registry
    assert E.TOY_ID in gymnasium.registry
    env = gymnasium.make("dtpolicy/burgers-v0")
    assert env.unwrapped.task == "burgers"
    spec = task_family("cdr", "test_out")[2]
    env = gymnasium.make("dtpolicy/cdr-v0", params=spec)
    assert env.unwrapped.task_spec == spec and env.unwrapped.inner.reaction_constant == CDR_OOD[2][2]
    env = gymnasium.make("dtpolicy/ac4-v0", params={"perturbation_seed": 1, "size_A": 0.1, "size_B2": 0.1})
    assert env.unwrapped.perturbation is not None

    def fn():
        return gymnasium.wrappers.RecordEpisodeStatistics(gymnasium.make("dtpolicy/he1-v0"))

    vec = gymnasium.vector.SyncVectorEnv([fn, fn])
    obs, _ = vec.reset(seed=[1, 2])
    assert obs.shape == (2, 1)
    done_at = None
    for t in range(50):
        obs, reward, terminated, truncated, info = vec.step(np.zeros((2, 2)))
        assert not terminated.any()
        if truncated.all():
            done_at = t
    assert done_at == 49
    final = info["final_info"][0] if "final_info" in info else info  # gymnasium 0.29 / 1.x
    assert "episode" in final
    vec.close()
    vec = gymnasium.vector.AsyncVectorEnv([lambda: make("ac4"), lambda: make("ac4")])
    obs, _ = vec.reset(seed=3)
    for _ in range(3):
        obs, reward, terminated, truncated, info = vec.step(np.zeros((2, 1)))
    assert obs.shape == (2, 2) and np.all(np.isfinite(obs)) and reward.shape == (2,)
    vec.close()


# ---------------------------------------------------------------------------------------------- warnings
_WARNINGS_SCRIPT = textwrap.dedent("""
    import sys, warnings
    # third-party packages install their own (benign) filters at import; load them first
    import numpy, scipy.linalg, scipy.signal, scipy.io, gymnasium, torch, transformers, peft, matplotlib
    before = list(warnings.filters)
    import dtpolicy, dtpolicy.envs
    assert warnings.filters == before, "import changed warnings.filters"
    assert "controlgym" not in sys.modules, "import dtpolicy.envs imported controlgym"
    env = dtpolicy.envs.make("he1")
    env.reset(seed=0)
    env.step([0.0, 0.0])
    assert "controlgym" in sys.modules
    assert warnings.filters == before, "making/stepping an env changed warnings.filters"
    # the user's own 'error' filter is respected elsewhere, and does not break making an env
    warnings.simplefilter("error")
    env = dtpolicy.envs.make("cm3")
    env.reset(seed=0)
    env.step([0.0])
    print("OK")
""")


def test_warnings_filters_untouched_in_fresh_process():
    out = subprocess.run([sys.executable, "-c", _WARNINGS_SCRIPT], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().endswith("OK")


def test_warnings_filters_untouched_in_process():
    before = list(warnings.filters)
    for task in ("ac4", "burgers"):
        env = make(task)
        env.reset(seed=0)
        env.step(np.zeros(env.n_action))
    assert warnings.filters == before
    assert not any(f[0] == "error" for f in warnings.filters if f not in before)


# ---------------------------------------------------------------------------------------------- divergence
def test_burgers_divergence_is_flagged_even_with_warnings_ignored():
    env = make("burgers")
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        obs, reward, terminated, truncated, info = env.step(np.full(5, 1e3))
    assert terminated and not truncated and info["diverged"] is True
    assert "floating-point" in info["divergence_reason"]
    assert np.all(np.isfinite(obs)) and np.isfinite(reward)
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.zeros(5))
    obs, _ = env.reset(seed=0)
    assert np.all(np.isfinite(obs))


def test_linear_divergence_is_flagged():
    env = make("he1")
    env.reset(seed=0, options={"state": np.full(4, 1e12)})  # beyond max_abs_state
    obs, reward, terminated, truncated, info = env.step([0.0, 0.0])
    assert terminated and not truncated and info["diverged"] and "max_abs_state" in info["divergence_reason"]
    assert np.all(np.isfinite(obs)) and np.isfinite(reward)

    env.reset(seed=0, options={"state": np.full(4, 1e200)})  # the quadratic cost overflows
    obs, reward, terminated, truncated, info = env.step([0.0, 0.0])
    assert terminated and info["diverged"] and "floating-point" in info["divergence_reason"]
    assert np.all(np.isfinite(obs)) and reward == -np.finfo(np.float64).max

    relaxed = make("he1", max_abs_state=None)
    relaxed.reset(seed=0, options={"state": np.full(4, 1e12)})
    *_, terminated, truncated, info = relaxed.step([0.0, 0.0])
    assert not terminated and info["diverged"] is False

    relaxed = make("ac4", max_abs_state=None)  # an infinite state is caught without a threshold
    relaxed.reset(seed=0)
    relaxed.inner.A = np.full_like(relaxed.inner.A, np.inf)
    *_, terminated, truncated, info = relaxed.step([0.0])
    assert terminated and info["diverged"]

    env = make("cm3")  # a NaN appearing in the state (e.g. corrupted matrices) is caught too
    env.reset(seed=0)
    env.inner.A = env.inner.A.copy()
    env.inner.A[0, 0] = np.nan
    obs, reward, terminated, truncated, info = env.step([0.0])
    assert terminated and info["diverged"] and np.all(np.isfinite(obs))


def test_nominal_episodes_do_not_diverge():
    for task in ("he1", "ac4", "cm3", "cdr"):
        for spec in (task_family(task, "test_out")[0], task_family(task, "test_out")[-1]):
            env = make(task, spec)
            _, rewards, flags = _episode(env, 0)
            assert flags[-1] == (False, True) and np.all(np.isfinite(rewards))


# ---------------------------------------------------------------------------------------------- task families
@pytest.mark.parametrize("task", E.TASKS)
def test_task_family_sizes_determinism_json(task):
    families = {split: task_family(task, split, seed=0) for split in ("train", "test_in", "test_out", "nominal")}
    assert {s: len(f) for s, f in families.items()} == {"train": 30, "test_in": 9, "test_out": 9, "nominal": 1}
    for split, family in families.items():
        assert [s.index for s in family] == list(range(len(family)))
        assert all(s.task == task and s.split == split for s in family)
        assert family == task_family(task, split, seed=0)
        for spec in family:
            back = TaskSpec.from_dict(json.loads(json.dumps(spec.to_dict())))
            assert back == spec and hash(back) == hash(spec)
            assert validate_params(task, spec.params) == spec.params  # specs are complete and valid
    assert task_family(task, "train", seed=1) != families["train"]
    key = (lambda s: s.params["perturbation_seed"]) if task in LINEAR else (lambda s: tuple(s.params.values()))
    seen = [key(s) for split in ("train", "test_in", "test_out") for s in families[split]]
    assert len(set(seen)) == len(seen), "splits must not share members"


def test_pde_families_follow_the_paper():
    cdr_train = task_family("cdr", "train") + task_family("cdr", "test_in")
    for s in cdr_train:
        p = s.params
        assert 1e-3 <= p["nu"] <= 1e-1 and 0 <= p["c"] <= 0.2 and -0.1 <= p["zeta"] <= 0.1 and 0.08 <= p["phi"] <= 0.12
    burgers = task_family("burgers", "train") + task_family("burgers", "test_in")
    assert all(1e-3 <= s.params["nu"] <= 1e-1 and 0.09 <= s.params["phi"] <= 0.16 for s in burgers)
    nus = np.log10([s.params["nu"] for s in burgers])
    assert nus.min() < -2.3 and nus.max() > -1.7  # log-uniform over two decades
    assert [tuple(s.params[k] for k in ("nu", "c", "zeta", "phi")) for s in task_family("cdr", "test_out")] == \
        list(CDR_OOD)
    assert [(s.params["nu"], s.params["phi"]) for s in task_family("burgers", "test_out", seed=5)] == \
        list(BURGERS_OOD)
    assert BURGERS_OOD[0] == (1e-3, 0.09) and (5.5e-4, 0.08) in BURGERS_OOD and (1e-4, 0.07) in BURGERS_OOD
    assert task_family("burgers", "nominal")[0].params == {"nu": 1e-2, "phi": 0.125}


def test_phi_quantisation_matches_controlgym():
    assert actuator_points(0.07) == actuator_points(0.08) == actuator_points(0.09) == [5] * 5
    assert actuator_points(0.10) == actuator_points(0.12) == [7] * 5
    for phi in (0.07, 0.1, 0.16):
        env = make("burgers", {"phi": phi})
        assert list(env.inner.control_sup.sum(axis=0).astype(int)) == actuator_points(phi)


@pytest.mark.parametrize("task", LINEAR)
def test_linear_perturbation_norms(task):
    nominal = make(task).inner
    size_in, size_out = PERTURBATION_SIZES[task]
    for split, size in (("train", size_in), ("test_out", size_out)):
        spec = task_family(task, split, mode="discrete")[0]
        env = make(task, spec)
        assert np.isclose(np.linalg.norm(env.inner.A - nominal.A), size)
        assert np.isclose(np.linalg.norm(env.inner.B2 - nominal.B2), size)
        assert np.array_equal(env.inner.B1, nominal.B1)
    spec = task_family(task, "train")[1]
    assert spec.params["mode"] == E.DEFAULT_MODE == "continuous"
    env = make(task, spec)
    d_a, d_b = env.perturbation
    assert np.isclose(np.linalg.norm(d_a), size_in) and np.isclose(np.linalg.norm(d_b), size_in)
    expect = perturbation_matrices(*DIMS[task][:2], spec.params["perturbation_seed"], size_in, size_in)
    assert np.array_equal(d_a, expect[0]) and np.array_equal(d_b, expect[1])
    from scipy.linalg import expm

    mat = continuous_matrices(task)
    assert np.allclose(env.inner.A, expm((mat["A"] + d_a) * env.sample_time), rtol=1e-8, atol=1e-10)
    assert not np.allclose(env.inner.A, nominal.A, rtol=0, atol=1e-12)
    assert np.array_equal(make(task, spec).inner.A, env.inner.A)  # rebuilt deterministically


# ---------------------------------------------------------------------------------------------- bad inputs
@pytest.mark.parametrize(("task", "params", "match"), [
    ("burgers", {"phi": 0.25}, "phi"),
    ("burgers", {"phi": 0.0}, "phi"),
    ("burgers", {"nu": 0.0}, "nu"),
    ("burgers", {"nu": -1e-3}, "nu"),
    ("burgers", {"nu": 1e-7}, r"nu.*\[1e-05, 1\]"),
    ("burgers", {"nu": 5.0}, "nu"),
    ("burgers", {"c": 0.1}, "unknown parameter"),
    ("cdr", {"viscosity": 0.1}, "unknown parameter"),
    ("cdr", {"c": 3.0}, "'c'"),
    ("cdr", {"zeta": float("nan")}, "zeta"),
    ("cdr", {"nu": "big"}, "nu"),
    ("he1", {"size_A": -0.1, "perturbation_seed": 1}, "size_A"),
    ("he1", {"size_A": 0.1}, "perturbation_seed"),
    ("ac4", {"mode": "sideways"}, "mode"),
    ("cm3", {"perturbation_seed": -1}, "perturbation_seed"),
])
def test_invalid_params(task, params, match):
    with pytest.raises(ValueError, match=match):
        make(task, params)


def test_invalid_tasks_and_specs():
    with pytest.raises(ValueError, match="he1, ac4, cm3, cdr, burgers"):
        make("pendulum")
    with pytest.raises(ValueError, match="valid tasks"):
        task_family("ac1", "train")
    assert make("convection_diffusion_reaction").task == "cdr"
    with pytest.raises(ValueError, match="split"):
        task_family("he1", "validation")
    with pytest.raises(ValueError, match="seed"):
        task_family("he1", "train", seed=-1)
    with pytest.raises(ValueError, match="task"):
        make("he1", task_family("ac4", "train")[0])
    with pytest.raises(ValueError, match="keys"):
        TaskSpec.from_dict({"task": "he1", "split": "train", "index": 0})
    with pytest.raises(ValueError, match="split"):
        TaskSpec("he1", "dev", 0, {})
    with pytest.raises(ValueError, match="JSON"):
        TaskSpec("he1", "custom", 0, {"perturbation_seed": np.zeros(3)})
    with pytest.raises(ValueError, match="render_mode"):
        make("he1", render_mode="human")
