"""Reference controllers (dtpolicy.references) against controlgym 1.0.0 and against independent computations."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest

from dtpolicy.references import (
    FiniteHorizonLQG,
    H2HinfController,
    H2HinfInfeasibleError,
    LinearModel,
    LQTrackingController,
    StaticOutputFeedback,
    ZeroController,
    cdr_initial_moments,
    closed_loop_expected_return,
    closed_loop_gain,
    expected_return,
    min_feasible_gamma,
)
from dtpolicy.references._tasks import episode_returns


def _controlgym():
    """``import controlgym`` without keeping its process-wide ``warnings.filterwarnings('error')``."""
    with warnings.catch_warnings():
        import controlgym
    return controlgym


try:
    controlgym = _controlgym()
except ImportError:  # pragma: no cover - controlgym is an optional dependency
    pytest.skip("controlgym not installed", allow_module_level=True)

LINEAR = {"he1": 0.05, "ac4": 0.05, "cm3": 0.25}


def make(task_id: str, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # importlib.resources.path inside controlgym.make
        return controlgym.make(task_id, **kwargs)


def make_linear(name: str):
    return make(name, n_steps=50, sample_time=LINEAR[name], noise_cov=0.01)


def make_cdr(nu=0.01, c=0.1, zeta=0.0, phi=0.1):
    env = make("convection_diffusion_reaction", n_steps=100, sample_time=0.1, n_state=64, n_action=5,
               n_observation=10, diffusivity_constant=nu, convective_velocity=c, reaction_constant=zeta,
               control_sup_width=phi, process_noise_cov=0.0, sensor_noise_cov=0.25)
    x = env.domain_coordinates
    env.set_target_state(0.5 - 0.5 / np.cosh(20 * x - 10 * env.domain_length))
    return env


_MODELS: dict[str, LinearModel] = {}


def model_of(name: str) -> LinearModel:
    if name not in _MODELS:
        _MODELS[name] = LinearModel.from_controlgym(make_cdr() if name == "cdr" else make_linear(name))
    return _MODELS[name]


def zero_return(model: LinearModel) -> float:
    return closed_loop_expected_return(model, StaticOutputFeedback(np.zeros((model.n_action, model.n_observation))))


def mc(env, ctrl, seeds) -> tuple[float, float]:
    rets = episode_returns(env, ctrl, seeds)
    return float(rets.mean()), float(rets.std(ddof=1) / np.sqrt(len(rets)))


# ---- hygiene --------------------------------------------------------------------------------------------------
def test_package_never_imports_controlgym_or_touches_warning_filters():
    code = ("import sys, warnings; import dtpolicy.references as r; "
            "assert 'controlgym' not in sys.modules, 'controlgym imported'; "
            "assert not [f for f in warnings.filters if f[0] == 'error'], warnings.filters; print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr


def test_controlgym_import_helper_restores_filters():
    before = list(warnings.filters)
    _controlgym()
    make_linear("he1")
    assert warnings.filters == before


# ---- the model ------------------------------------------------------------------------------------------------
def test_from_controlgym_reads_live_attributes_and_unwraps():
    import gymnasium

    env = make_linear("he1")
    m = LinearModel.from_controlgym(env)
    assert (m.n_state, m.n_action, m.n_observation, m.n_disturbance, m.n_steps) == (4, 2, 1, 2, 50)
    np.testing.assert_allclose(m.process_cov, 0.01 * env.B1 @ env.B1.T, rtol=1e-12)
    np.testing.assert_array_equal(m.x0_cov, 0.1 * np.eye(4))
    assert m.target is None and not np.any(m.measurement_cov)

    env.A = env.A * 1.01  # perturbed tasks reassign A / B2 after construction
    np.testing.assert_array_equal(LinearModel.from_controlgym(env).A, env.A)

    class Adapter:  # dtpolicy's gymnasium adapter exposes the raw env as .inner
        def __init__(self, inner):
            self.inner = inner

    class Wrapped(gymnasium.Wrapper):
        pass

    for obj in (Adapter(env), Wrapped(env), Wrapped(Adapter(env))):
        np.testing.assert_array_equal(LinearModel.from_controlgym(obj).A, env.A)
    with pytest.raises(TypeError):
        LinearModel.from_controlgym(object())


def test_model_validation():
    m = model_of("he1")
    with pytest.raises(ValueError, match="positive definite"):
        m.replace(R=np.zeros((2, 2)))
    with pytest.raises(ValueError, match="x0_mean"):
        m.replace(x0_mean=np.zeros(3))
    assert not m.A.flags.writeable


def test_information_structure_and_noise_covariances_match_controlgym():
    """step(u) returns C x_t + D21 w_t (pre-transition), the reward is on (x_t, u_t), and w_t also drives x_{t+1}."""
    env = make_linear("he1")  # D21 = 0: the observation is exactly C x_t
    env.reset(seed=0)
    x, u = env.state.copy(), np.array([0.3, -0.2])
    obs, reward, *_ = env.step(u)
    m = LinearModel.from_controlgym(env)
    np.testing.assert_allclose(obs, m.C @ x, rtol=1e-12)
    assert reward == pytest.approx(-float(m.stage_cost(x, u)), rel=1e-12)

    env = make_linear("cm3")  # correlated: the same scalar w_t enters the state and the second sensor
    m = LinearModel.from_controlgym(env)
    env.reset(seed=1)
    samples = []
    for _ in range(3000):
        env.state = np.zeros(m.n_state)
        obs, *_ = env.step(np.zeros(m.n_action))
        samples.append(np.concatenate([env.state, obs]))  # (B1 w, D21 w)
    emp = np.cov(np.array(samples).T, bias=True)
    n = m.n_state
    model_cov = np.block([[m.process_cov, m.cross_cov], [m.cross_cov.T, m.measurement_cov]])
    scale = np.sqrt(np.outer(np.diag(model_cov), np.diag(model_cov))) + 1e-30
    assert np.max(np.abs(emp - model_cov) / scale) < 0.1  # ~5 standard errors of a correlation at N = 3000
    assert np.abs(m.cross_cov).max() > 0.1 * np.sqrt(m.process_cov.max() * m.measurement_cov.max())  # it matters
    reset_noise = []
    for seed in range(500):  # reset(): C x_0 + D21 w' with its own w'
        obs, _ = env.reset(seed=seed)
        reset_noise.append(obs - m.C @ env.state)
    np.testing.assert_allclose(np.var(reset_noise, axis=0), np.diag(m.measurement_cov), rtol=0.2, atol=1e-12)
    del n


# ---- finite-horizon LQG ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["he1", "ac4", "cm3", "cdr"])
def test_riccati_cost_formula_matches_closed_loop_moment_propagation(name):
    m = model_of(name)
    ctrl = FiniteHorizonLQG(m)
    exact = expected_return(m)
    assert ctrl.expected_return == exact
    assert closed_loop_expected_return(m, ctrl) == pytest.approx(exact, rel=1e-9, abs=1e-14)


def test_lqg_matches_monte_carlo_on_he1_within_sampling_error():
    env = make_linear("he1")
    ctrl = FiniteHorizonLQG(LinearModel.from_controlgym(env))
    mean, se = mc(env, ctrl, range(300))
    assert abs(mean - ctrl.expected_return) < 4 * se
    assert -2.9 < ctrl.expected_return < -2.2


def test_episode_has_n_steps_rewards_and_actions():
    env = make_linear("ac4")
    ctrl = FiniteHorizonLQG(env)
    calls = []
    orig = ctrl.act

    def counting(obs, reward=None):
        calls.append(reward)
        return orig(obs, reward)

    ctrl.act = counting
    episode_returns(env, ctrl, [3])
    assert len(calls) == 50 and calls[0] is None


@pytest.mark.parametrize("name", ["he1", "ac4", "cm3"])
def test_lqg_beats_static_output_feedback_and_zero(name):
    env = make_linear(name)
    m = LinearModel.from_controlgym(env)
    lqg, sof, zero = FiniteHorizonLQG(m), StaticOutputFeedback.optimal(m), ZeroController(m)
    exact = {"lqg": lqg.expected_return, "sof": closed_loop_expected_return(m, sof), "zero": zero_return(m)}
    assert exact["lqg"] > exact["sof"] > exact["zero"]
    seeds = range(500, 600)
    r_lqg, r_sof, r_zero = (episode_returns(env, c, seeds) for c in (lqg, sof, zero))
    assert r_lqg.mean() > r_sof.mean() > r_zero.mean()
    assert np.mean(r_lqg > r_sof) > 0.5  # paired: same seeds


def test_lqg_is_locally_optimal():
    m = model_of("ac4")
    ctrl = FiniteHorizonLQG(m)
    best = ctrl.expected_return
    rng = np.random.default_rng(0)
    for _ in range(5):
        other = FiniteHorizonLQG(m)
        other.H = other.H * (1 + 0.05 * rng.normal(size=other.H.shape))
        assert closed_loop_expected_return(m, other) < best


def test_batched_act_equals_single():
    m = model_of("ac4")
    ctrl = FiniteHorizonLQG(m)
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(4, 3, m.n_observation))  # steps x envs x obs
    ctrl.reset()
    batch = [ctrl.act(o) for o in obs]
    for e in range(3):
        ctrl.reset()
        single = [ctrl.act(o[e]) for o in obs]
        np.testing.assert_allclose(np.array(batch)[:, e], np.array(single), rtol=1e-12)
    ctrl.reset()
    ctrl.act(obs[0])
    with pytest.raises(ValueError):
        ctrl.act(obs[1, 0])  # single after batch without reset


def test_regularized_design_model():
    m = model_of("he1")
    reg = FiniteHorizonLQG(m.regularized(state_penalty=1e-4))
    assert expected_return(m) > reg.expected_return_on(m) > -3.5
    noisy = m.regularized(measurement_noise=1e-2)
    assert np.allclose(noisy.measurement_cov, 1e-2) and np.allclose(noisy.process_cov, m.process_cov)
    assert np.allclose(noisy.cross_cov, 0.0)
    assert np.abs(FiniteHorizonLQG(noisy).G).max() < 0.1 * np.abs(FiniteHorizonLQG(m).G).max()


def test_zero_controller():
    z = ZeroController(model_of("he1"))
    z.reset(target_return=-3.0)
    assert z.act(np.ones(1), 0.5).shape == (2,)
    assert z.act(np.ones((3, 1))).shape == (3, 2)
    assert ZeroController(make_linear("ac4")).n_action == 1


# ---- CDR: LQ tracking ------------------------------------------------------------------------------------------
def test_cdr_model_initial_moments_match_controlgym_sampling():
    env = make_cdr()
    mean, cov = cdr_initial_moments(env)
    env.rng = np.random.default_rng(0)
    draws = np.array([env.select_init_state() for _ in range(4000)])
    assert np.abs(draws.mean(0) - mean).max() < 5 * draws.std(0).max() / np.sqrt(4000)
    assert np.abs(np.cov(draws.T) - cov).max() < 0.05 * np.abs(cov).max()
    m = model_of("cdr")
    np.testing.assert_array_equal(m.A, env.A)
    np.testing.assert_array_equal(m.target, env.target_state)
    assert np.allclose(np.diag(m.measurement_cov), 0.25) and not np.any(m.process_cov) and not np.any(m.cross_cov)


def test_lq_tracking_matches_monte_carlo_on_nominal_cdr():
    env = make_cdr()
    ctrl = LQTrackingController(env)
    mean, se = mc(env, ctrl, range(1000, 1060))
    assert abs(mean - ctrl.expected_return) < 4 * se


@pytest.mark.parametrize("params", [{}, {"nu": 0.005, "c": 0.2}, {"zeta": 0.1, "phi": 0.14}])
def test_lq_tracking_beats_zero_on_cdr(params):
    env = make_cdr(**params)
    m = LinearModel.from_controlgym(env)
    ctrl = LQTrackingController(m)
    assert ctrl.expected_return > 0.2 * zero_return(m)  # an order of magnitude better
    seeds = range(10)
    assert np.all(episode_returns(env, ctrl, seeds) > episode_returns(env, ZeroController(m), seeds))


# ---- H2/H-infinity --------------------------------------------------------------------------------------------
def test_h2hinf_large_gamma_is_lqg_on_he1():
    env = make_linear("he1")
    m = LinearModel.from_controlgym(env)
    lqg, hinf = FiniteHorizonLQG(m), H2HinfController(m, 1e4)
    assert hinf.expected_return_on(m) == pytest.approx(lqg.expected_return, rel=1e-6)
    np.testing.assert_allclose(hinf.H, lqg.H, rtol=1e-3, atol=1e-6)
    seeds = range(40)
    np.testing.assert_allclose(episode_returns(env, hinf, seeds), episode_returns(env, lqg, seeds), rtol=1e-3)


def test_h2hinf_attains_its_gamma_where_lqg_does_not():
    m = model_of("he1")
    lqg_gain = closed_loop_gain(m, FiniteHorizonLQG(m))
    g_min = min_feasible_gamma(m)
    assert g_min < lqg_gain
    for gamma in (1.01 * g_min, 0.5 * (g_min + lqg_gain), 10.0):
        gain = closed_loop_gain(m, H2HinfController(m, gamma))
        assert gain <= gamma * (1 + 1e-9)
    assert closed_loop_gain(m, H2HinfController(m, 1.01 * g_min)) < lqg_gain


def _random_model(rng, correlated: bool, T: int = 12) -> LinearModel:
    n, m, p, k = 3, 1, 1, 2
    B1 = np.hstack([rng.normal(size=(n, k)), np.zeros((n, p))])
    D21 = np.hstack([rng.normal(size=(p, k)) if correlated else np.zeros((p, k)), np.eye(p)])
    C1, D12 = rng.normal(size=(2, n)), rng.normal(size=(2, m))
    return LinearModel(A=0.6 * rng.normal(size=(n, n)), B1=B1, B2=rng.normal(size=(n, m)), C=rng.normal(size=(p, n)),
                       D21=D21, Q=C1.T @ C1, R=D12.T @ D12, S=C1.T @ D12, disturbance_cov=np.eye(k + p),
                       x0_mean=np.zeros(n), x0_cov=np.eye(n), n_steps=T)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_h2hinf_gain_bound_with_cross_terms_and_correlated_noise(seed):
    m = _random_model(np.random.default_rng(seed), correlated=True)
    g_min = min_feasible_gamma(m, rtol=1e-4)
    gain = closed_loop_gain(m, H2HinfController(m, 1.001 * g_min))
    assert gain <= 1.001 * g_min * (1 + 1e-9)
    assert gain > 0.98 * g_min  # the existence threshold is (nearly) the optimal attenuation
    assert not H2HinfController.is_feasible(m, 0.99 * g_min)


def test_h2hinf_infeasible_gamma_raises():
    m = model_of("he1")
    with pytest.raises(H2HinfInfeasibleError) as info:
        H2HinfController(m, 0.5)
    assert info.value.condition in {"disturbance", "estimation", "prior"}
    assert isinstance(info.value, ValueError)
    assert not H2HinfController.is_feasible(m, 0.5) and H2HinfController.is_feasible(m, 2.0)
    with pytest.raises(ValueError):
        H2HinfController(m, -1.0)


def test_h2hinf_runs_on_perturbed_system():
    env = make_linear("he1")
    nominal = LinearModel.from_controlgym(env)
    finite, stationary = H2HinfController(nominal, 2.0), H2HinfController(nominal, 0.02, stationary=True)
    rng = np.random.default_rng(0)
    dA = rng.normal(size=env.A.shape)
    env.A = env.A + 0.05 * dA / np.linalg.norm(dA)  # reassigning A is how the perturbed tasks are made
    true = LinearModel.from_controlgym(env)
    for ctrl in (finite, stationary):
        mean, se = mc(env, ctrl, range(100))
        assert np.isfinite(mean) and abs(mean - ctrl.expected_return_on(true)) < 4 * se
    # the finite-horizon design leans on he1's exact cancellations and its noise-free sensor; off-nominal it
    # diverges, while the stationary (stabilising) design stays far better than doing nothing
    assert finite.expected_return_on(true) < zero_return(true) < 2 * stationary.expected_return_on(true)


def test_stationary_h2hinf_on_he1():
    m = model_of("he1")
    g_min = min_feasible_gamma(m, stationary=True, rtol=1e-2)
    ctrl = H2HinfController(m, 1.05 * g_min, stationary=True)
    assert ctrl.horizon == 1
    assert closed_loop_gain(m.replace(n_steps=150), ctrl, include_initial=False) <= 1.05 * g_min * (1 + 1e-9)
    assert np.isfinite(ctrl.expected_return_on(m))
