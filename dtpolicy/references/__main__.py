"""Reference returns on the paper's nominal tasks: ``python -m dtpolicy.references [--seeds N]``.

Prints, per task and controller, the Monte Carlo mean return +- standard error over seeds ``0..N-1``
(``env.reset(seed=s)``) next to the exact expected return.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ._tasks import CDR_NOMINAL, LINEAR_TASKS, episode_returns, make_cdr, make_linear
from .h2hinf import PAPER_GAMMAS, H2HinfController, min_feasible_gamma
from .linear_controller import StaticOutputFeedback, closed_loop_expected_return
from .linear_model import LinearModel
from .lq_tracking import LQTrackingController
from .lqg import FiniteHorizonLQG, expected_return
from .zero import ZeroController


def _row(task: str, name: str, env: object, ctrl: object, exact: float | None, seeds: range) -> None:
    start = time.perf_counter()
    rets = episode_returns(env, ctrl, seeds)
    se = rets.std(ddof=1) / np.sqrt(len(rets))
    exact_s = "" if exact is None else f"{exact:.6g}"
    print(f"{task:5s} {name:32s} {rets.mean():14.6g} +- {se:<10.3g} {exact_s:>14s}   "
          f"({time.perf_counter() - start:.1f}s)")


def main(argv: list[str] | None = None) -> None:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, default=300)
    parser.add_argument("--tasks", nargs="*", default=[*LINEAR_TASKS, "cdr"])
    args = parser.parse_args(argv)
    seeds = range(args.seeds)
    print(f"{'task':5s} {'controller':32s} {'MC mean':>14s}    {'std err':10s} {'exact':>14s}   (N={args.seeds})")
    for task in args.tasks:
        if task == "cdr":
            env = make_cdr(**CDR_NOMINAL)
            model = LinearModel.from_controlgym(env)
            zero = StaticOutputFeedback(np.zeros((model.n_action, model.n_observation)))
            _row("CDR", "zero", env, ZeroController(model), closed_loop_expected_return(model, zero), seeds)
            lqt = LQTrackingController(model)
            _row("CDR", "LQ tracking", env, lqt, lqt.expected_return, seeds)
            continue
        env = make_linear(task)
        model = LinearModel.from_controlgym(env)
        zero = StaticOutputFeedback(np.zeros((model.n_action, model.n_observation)))
        _row(task, "zero", env, ZeroController(model), closed_loop_expected_return(model, zero), seeds)
        sof = StaticOutputFeedback.optimal(model)
        _row(task, "static output feedback (opt.)", env, sof, closed_loop_expected_return(model, sof), seeds)
        lqg = FiniteHorizonLQG(model)
        _row(task, "finite-horizon LQG", env, lqg, expected_return(model), seeds)
        if task == "he1":
            reg = FiniteHorizonLQG(model.regularized(state_penalty=1e-4))
            _row(task, "LQG on Q + 1e-4 I", env, reg, reg.expected_return_on(model), seeds)
        g_min = min_feasible_gamma(model)
        grid = [g for g in PAPER_GAMMAS if g > g_min]
        for gamma in sorted({round(1.05 * g_min, 4), grid[0], 100.0}):
            ctrl = H2HinfController(model, gamma)
            _row(task, f"H2Hinf gamma={gamma:g} (min {g_min:.3g})", env, ctrl, ctrl.expected_return_on(model), seeds)
        g_stat = min_feasible_gamma(model, stationary=True, rtol=1e-2)
        for gamma in sorted({round(1.05 * g_stat, 4), 100.0}):
            ctrl = H2HinfController(model, gamma, stationary=True)
            _row(task, f"H2Hinf stationary gamma={gamma:g}", env, ctrl, ctrl.expected_return_on(model), seeds)


if __name__ == "__main__":
    main()
