"""Batched simulators (dtpolicy.envs.batched) reproduce controlgym's own single-env trajectories.

Every comparison runs the same episodes through controlgym and the batched simulator with the same seeds: the
batched simulator draws the same random numbers in the same order (per-row generators), so observations (with
sensor noise), rewards and states agree to round-off, not just in distribution.
"""

from __future__ import annotations

import inspect
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest

from dtpolicy.envs.batched import (
    BURGERS_DEFAULTS,
    CDR_DEFAULTS,
    BatchedBurgersEnv,
    BatchedCDREnv,
    BatchedLinearEnv,
    GroupedLinearMap,
    control_support,
    from_envs,
    make_batched,
    sensor_indices,
)

with warnings.catch_warnings():  # controlgym installs a process-wide "error" filter on import
    cg = pytest.importorskip("controlgym")
    import controlgym.envs as cg_envs

RTOL, ATOL = 1e-9, 1e-10
L = 1.0
X64 = np.linspace(0, L - L / 64, 64)
LINEAR = {"he1": 0.05, "ac4": 0.05, "cm3": 0.25}
PDE_COMMON = {"n_state": 64, "n_action": 5, "n_observation": 10, "process_noise_cov": 0.0, "sensor_noise_cov": 0.25}
CDR_COMMON = {**PDE_COMMON, "n_steps": 100, "sample_time": 0.1, "target_state": 0.5 - 0.5 / np.cosh(20 * X64 - 10 * L)}
BURGERS_COMMON = {**PDE_COMMON, "n_steps": 100, "sample_time": 0.05, "target_state": -0.1 * np.cos(2 * np.pi * X64)}
CDR_ROWS = [
    {"diffusivity_constant": 0.01, "convective_velocity": 0.1, "reaction_constant": 0.1, "control_sup_width": 0.1},
    {"diffusivity_constant": 0.005, "convective_velocity": 0.3, "reaction_constant": -0.2, "control_sup_width": 0.14},
    {"diffusivity_constant": 0.02, "convective_velocity": -0.1, "reaction_constant": 0.3, "control_sup_width": 0.08},
]
BURGERS_ROWS = [
    {"diffusivity_constant": 0.01, "control_sup_width": 0.1},
    {"diffusivity_constant": 0.001, "control_sup_width": 0.16},
    {"diffusivity_constant": 0.05, "control_sup_width": 0.07},
]


def _cg_make(env_id: str, **kwargs: Any) -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # importlib.resources.path in LinearControlEnv
        return cg.make(env_id, **kwargs)


def _perturbed_linear(env_id: str, seed: int = 1, scale: float = 0.05) -> Any:
    env = _cg_make(env_id, n_steps=50, sample_time=LINEAR[env_id], noise_cov=0.01)
    rng = np.random.default_rng(seed)
    dA = rng.standard_normal(env.A.shape)
    dB = rng.standard_normal(env.B2.shape)
    env.A = env.A + scale * dA / np.linalg.norm(dA)
    env.B2 = env.B2 + scale * dB / np.linalg.norm(dB)
    return env


def _run_controlgym(
    env: Any, actions: np.ndarray, seed: int | None = None, state: np.ndarray | None = None, reset: bool = True
) -> dict[str, np.ndarray]:
    """One controlgym episode, with the RuntimeWarning->error filter its PDE integrator relies on."""
    obs, rewards, states, outputs = [], [], [], []
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        if reset:
            o, _ = env.reset(seed=seed, state=state)
            obs.append(o)
        for a in actions:
            o, r, terminated, truncated, info = env.step(np.asarray(a, dtype=float))
            obs.append(o)
            rewards.append(r)
            states.append(info["state"])
            if "output" in info:
                outputs.append(info["output"])
    return {"obs": np.array(obs), "rewards": np.array(rewards), "states": np.array(states),
            "outputs": np.array(outputs), "terminated": terminated}  # fmt: skip


def _run_batched(
    env: Any, actions: np.ndarray, seed: Any = None, state: np.ndarray | None = None, reset: bool = True
) -> dict[str, np.ndarray]:
    """The same for a batched simulator; ``actions`` is ``(T, N, n_action)``; arrays come back ``(T, N, ...)``."""
    obs, rewards, states, outputs, diverged = [], [], [], [], []
    if reset:
        o, _ = env.reset(seed=seed, state=state)
        obs.append(o)
    for a in actions:
        o, r, terminated, truncated, info = env.step(a)
        obs.append(o)
        rewards.append(r)
        states.append(info["state"])
        diverged.append(info["diverged"])
        if "output" in info:
            outputs.append(info["output"])
    return {"obs": np.array(obs), "rewards": np.array(rewards), "states": np.array(states),
            "outputs": np.array(outputs), "terminated": terminated, "diverged": np.array(diverged)}  # fmt: skip


def _compare(batched: dict[str, np.ndarray], singles: Sequence[dict[str, np.ndarray]]) -> dict[str, float]:
    """Assert row ``i`` of the batched run equals controlgym run ``i``; return the max abs errors."""
    errors: dict[str, float] = {}
    assert not batched["diverged"].any()
    for i, single in enumerate(singles):
        for key in ("obs", "rewards", "states", "outputs"):
            if single[key].size == 0:
                continue
            np.testing.assert_allclose(batched[key][:, i], single[key], rtol=RTOL, atol=ATOL, err_msg=f"{key} row {i}")
            errors[key] = max(errors.get(key, 0.0), float(np.abs(batched[key][:, i] - single[key]).max()))
        assert bool(batched["terminated"][i]) == bool(single["terminated"])
    return errors


def _actions(steps: int, n_rows: int, n_action: int, scale: float = 1.0, seed: int = 123) -> np.ndarray:
    return scale * np.random.default_rng(seed).standard_normal((steps, n_rows, n_action))


# ---------------------------------------------------------------------------------------------------------- linear
@pytest.mark.parametrize("env_id", sorted(LINEAR))
def test_linear_matches_controlgym_with_same_noise_stream(env_id: str) -> None:
    """Nominal + perturbed (A, B2 reassigned) systems in one batch, process/sensor noise from the same stream."""
    envs = [_cg_make(env_id, n_steps=50, sample_time=LINEAR[env_id], noise_cov=0.01), _perturbed_linear(env_id)]
    batched = from_envs(envs)
    assert isinstance(batched, BatchedLinearEnv) and batched.A.n_groups == 2
    acts = _actions(50, 2, batched.n_action)
    out = _run_batched(batched, acts, seed=7)
    singles = [_run_controlgym(e, acts[:, i], seed=batched.row_seeds[i]) for i, e in enumerate(envs)]
    _compare(out, singles)
    assert out["terminated"].all()


def test_linear_from_params_and_explicit_seeds() -> None:
    """``make_batched`` with per-row (A, B2) overrides and row seeds given directly."""
    pert = _perturbed_linear("ac4", seed=3)
    batched = make_batched("ac4", [{}, {"A": pert.A, "B2": pert.B2}, {}], n_steps=50, sample_time=0.05, noise_cov=0.01)
    acts = _actions(50, 3, 1)
    out = _run_batched(batched, acts, seed=[11, 12, 13])
    nominal = [_cg_make("ac4", n_steps=50, sample_time=0.05, noise_cov=0.01) for _ in range(2)]
    singles = [
        _run_controlgym(nominal[0], acts[:, 0], seed=11),
        _run_controlgym(pert, acts[:, 1], seed=12),
        _run_controlgym(nominal[1], acts[:, 2], seed=13),
    ]
    _compare(out, singles)


def test_linear_continues_from_constructed_envs_without_reset() -> None:
    """``from_envs`` adopts the envs' current states and RNG states: stepping both gives the same episode."""
    envs = [_cg_make("he1", n_steps=50, sample_time=0.05, noise_cov=0.01, seed=s) for s in (5, 6)]
    batched = from_envs(envs)
    acts = _actions(20, 2, 2)
    out = _run_batched(batched, acts, reset=False)
    singles = [_run_controlgym(e, acts[:, i], reset=False) for i, e in enumerate(envs)]
    _compare(out, singles)


def test_linear_reset_state_is_the_mean_as_in_controlgym() -> None:
    env = _cg_make("cm3", n_steps=50, sample_time=0.25, noise_cov=0.01)
    batched = from_envs([env])
    x_mean = np.linspace(-0.2, 0.2, env.n_state)
    acts = _actions(10, 1, 1)
    out = _run_batched(batched, acts, seed=[3], state=x_mean[None])
    single = _run_controlgym(env, acts[:, 0], seed=3, state=x_mean)
    _compare(out, [single])


# ---------------------------------------------------------------------------------------------------------- CDR
def test_cdr_matches_controlgym() -> None:
    """3 rows with different (nu, c, zeta, phi), full 100-step episodes with sensor noise."""
    batched = make_batched("convection_diffusion_reaction", CDR_ROWS, **CDR_COMMON)
    assert isinstance(batched, BatchedCDREnv)
    envs = [_cg_make("convection_diffusion_reaction", **CDR_COMMON, **p) for p in CDR_ROWS]
    for e, i in zip(envs, range(3), strict=True):
        np.testing.assert_array_equal(batched.A.matrix(i), e.A)  # same computation, same bits
        np.testing.assert_array_equal(batched.control_sup.matrix(i), e.control_sup)
    acts = _actions(100, 3, 5)
    out = _run_batched(batched, acts, seed=2024)
    singles = [_run_controlgym(e, acts[:, i], seed=batched.row_seeds[i]) for i, e in enumerate(envs)]
    _compare(out, singles)


def test_cdr_with_process_noise_and_given_initial_state() -> None:
    common = {**CDR_COMMON, "process_noise_cov": 0.01}
    rows = CDR_ROWS[:2]
    batched = make_batched("convection_diffusion_reaction", rows, **common)
    envs = [_cg_make("convection_diffusion_reaction", **common, **p) for p in rows]
    x0 = np.stack([np.sin(2 * np.pi * X64), 0.3 * np.ones(64)])
    acts = _actions(30, 2, 5)
    out = _run_batched(batched, acts, seed=[1, 2], state=x0)
    singles = [_run_controlgym(e, acts[:, i], seed=i + 1, state=x0[i]) for i, e in enumerate(envs)]
    _compare(out, singles)


def test_cdr_continues_from_constructed_envs_without_reset() -> None:
    envs = [_cg_make("convection_diffusion_reaction", **CDR_COMMON, **p, seed=10 + i) for i, p in enumerate(CDR_ROWS)]
    batched = from_envs(envs)
    acts = _actions(30, 3, 5)
    out = _run_batched(batched, acts, reset=False)
    singles = [_run_controlgym(e, acts[:, i], reset=False) for i, e in enumerate(envs)]
    _compare(out, singles)
    # a per-row "seed" parameter means what controlgym's constructor seed means (its constructor resets once)
    seeded = make_batched("convection_diffusion_reaction", [{**p, "seed": 10 + i} for i, p in enumerate(CDR_ROWS)],
                          **CDR_COMMON)  # fmt: skip
    _compare(_run_batched(seeded, acts, reset=False), singles)


# ---------------------------------------------------------------------------------------------------------- Burgers
def test_burgers_matches_controlgym() -> None:
    """3 rows with different (nu, phi), short episodes (controlgym runs ~250 steps/s)."""
    batched = make_batched("burgers", BURGERS_ROWS, **BURGERS_COMMON)
    assert isinstance(batched, BatchedBurgersEnv) and batched.n_substeps == 50
    envs = [_cg_make("burgers", **BURGERS_COMMON, **p) for p in BURGERS_ROWS]
    acts = _actions(15, 3, 5, scale=2.0)
    out = _run_batched(batched, acts, seed=99)
    singles = [_run_controlgym(e, acts[:, i], seed=batched.row_seeds[i]) for i, e in enumerate(envs)]
    _compare(out, singles)


def test_burgers_from_envs_process_noise_and_chunking() -> None:
    """Process noise on, rows split over several FFT blocks (chunk_rows=2), built from controlgym envs."""
    common = {**BURGERS_COMMON, "process_noise_cov": 1e-4}
    envs = [_cg_make("burgers", **common, **p) for p in BURGERS_ROWS]
    batched = BatchedBurgersEnv.from_envs(envs, chunk_rows=2)
    assert make_batched("burgers", 3, **common, chunk_rows=2).chunk_rows == 2
    acts = _actions(8, 3, 5)
    out = _run_batched(batched, acts, seed=[4, 5, 6])
    singles = [_run_controlgym(e, acts[:, i], seed=i + 4) for i, e in enumerate(envs)]
    _compare(out, singles)


# ---------------------------------------------------------------------------------------------------------- details
@pytest.mark.parametrize("phi", [0.07, 0.08, 0.09, 0.1, 0.12, 0.14, 0.16, 0.2])
def test_actuators_and_sensors_match_controlgym(phi: float) -> None:
    env = _cg_make("burgers", **BURGERS_COMMON, control_sup_width=phi)
    np.testing.assert_array_equal(control_support(64, 5, phi), env.control_sup)
    C = np.zeros((10, 64))
    C[np.arange(10), sensor_indices(64, 10)] = 1
    np.testing.assert_array_equal(C, env.C)


def test_defaults_are_controlgyms() -> None:
    pairs = ((cg_envs.BurgersEnv, BURGERS_DEFAULTS), (cg_envs.ConvectionDiffusionReactionEnv, CDR_DEFAULTS))
    for cls, defaults in pairs:
        sig = {k: p.default for k, p in inspect.signature(cls.__init__).parameters.items() if k != "self"}
        assert sig == defaults


def test_divergence_is_flagged_never_nan() -> None:
    """A row that blows up is flagged, truncated and frozen at its last finite state; others are unaffected."""
    env = _cg_make("he1", n_steps=50, sample_time=0.05, noise_cov=0.01)
    A = np.stack([env.A, 1e120 * np.identity(4)])
    batched = BatchedLinearEnv(
        A, env.B1, env.B2, env.C, env.D21, env.Q, env.R, env.S, n_steps=50, noise_cov=0.01, seed=0
    )
    batched.reset(seed=0)
    for _ in range(6):
        obs, rewards, terminated, truncated, info = batched.step(np.zeros((2, 2)))
        assert np.isfinite(obs).all() and np.isfinite(rewards).all() and np.isfinite(info["state"]).all()
    assert info["diverged"].tolist() == [False, True] and truncated.tolist() == [False, True]
    assert batched.diverged_at.tolist() == [-1, 0]  # 1e120 * x0 already exceeds the 1e100 threshold

    burgers = make_batched("burgers", BURGERS_ROWS[:2], **BURGERS_COMMON, divergence_threshold=np.inf)
    x0 = np.stack([np.zeros(64), 1e200 * np.ones(64)])  # u^2 overflows to inf inside the first substep
    burgers.reset(seed=0, state=x0)
    obs, rewards, terminated, truncated, info = burgers.step(np.zeros((2, 5)))
    assert info["diverged"].tolist() == [False, True]
    assert np.isfinite(obs[0]).all() and np.isfinite(rewards[0]) and np.isfinite(info["state"]).all()
    np.testing.assert_array_equal(info["state"][1], x0[1])


def test_seeding_and_shared_rng() -> None:
    a = make_batched("burgers", [BURGERS_ROWS[0]] * 4, **BURGERS_COMMON)
    b = make_batched("burgers", [BURGERS_ROWS[0]] * 4, **BURGERS_COMMON)
    oa, _ = a.reset(seed=3)
    ob, _ = b.reset(seed=3)
    np.testing.assert_array_equal(oa, ob)
    assert len(set(a.row_seeds)) == 4 and not np.allclose(oa[0], oa[1])
    shared = make_batched("he1", 64, n_steps=50, sample_time=0.05, noise_cov=0.01, rng="shared")
    o1, _ = shared.reset(seed=1)
    x1 = shared.state
    o2, _ = shared.reset(seed=1)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(x1, shared.state)
    assert abs(shared.state.var() - 0.1) < 0.05  # x0 ~ N(0, 0.1 I)
    with pytest.raises(ValueError):
        shared.step(np.zeros((3, 2)))


def test_grouped_linear_map_paths() -> None:
    rng = np.random.default_rng(0)
    mats = rng.standard_normal((3, 4, 5))
    x = rng.standard_normal((12, 5))
    for rows in (np.arange(12) % 3, np.zeros(12, dtype=int), np.array([0, 1] + [2] * 10)):
        stacked = mats[rows]
        gm = GroupedLinearMap(stacked, 12)
        assert gm.n_groups == len(set(rows.tolist()))
        np.testing.assert_allclose(gm(x), np.einsum("nij,nj->ni", stacked, x), rtol=1e-13, atol=1e-13)
    distinct = rng.standard_normal((12, 4, 5))
    np.testing.assert_allclose(GroupedLinearMap(distinct, 12)(x), np.einsum("nij,nj->ni", distinct, x), rtol=1e-13)
    assert GroupedLinearMap(np.zeros((4, 5)), 12)(x).shape == (12, 4)
