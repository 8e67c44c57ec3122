"""Return scales of the linear task families under both perturbation modes (evidence for docs/tasks.md).

For he1, ac4 and cm3, each split (nominal, train, test_in, test_out) and each mode (continuous, discrete), runs
every member of ``task_family(task, split, seed=0, mode=mode)`` for ``--seeds`` episodes (10x that for the single
nominal system) under three controllers:

* ``zero``: u = 0;
* ``lqg_nominal``: finite-horizon LQG (:class:`LQG`: Kalman one-step predictor + time-varying LQR gains with the
  cross term S, no terminal cost) designed on the *nominal* system: what one fixed model-based controller achieves
  across the family;
* ``lqg_oracle``: the same, designed on the member's own (perturbed) system: the optimal causal controller, the
  physical limit of the task.

(Full-state LQR is no reference: he1 and ac4 have a square, invertible D12, so u = -D12^-1 C1 x cancels the
output and the full-state return is exactly 0. Infinite-horizon gains are no good either: on the unstable,
weakly controllable modes of the perturbed systems they spend far more on control within 50 steps than zero
control loses.)

Prints, per (task, mode, split): the open-loop spectral radius range of the discrete A, and the median and
5/95 % quantiles of the episode returns (median / mean [5 %, 95 %]); compare with the paper's return-to-go prompts.

Usage::

    python benchmarks/perturbation_scales.py            # 5 episodes per member, about a minute
    python benchmarks/perturbation_scales.py --seeds 20 --tasks cm3
    python benchmarks/perturbation_scales.py --pde      # the CDR and Burgers families instead
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from dtpolicy.envs import make, task_family

PAPER_RTG = {"he1": (-50, -10), "ac4": (-0.3, -0.1), "cm3": (-10, -5)}
SPLITS = ("nominal", "train", "test_in", "test_out")


def lqr_gains(inner, n_steps: int) -> np.ndarray:
    """Finite-horizon LQR gains K_t (u_t = -K_t x_t), t = 0..n_steps-1, for the stage reward
    -(x'Qx + u'Ru + 2x'Su) and no terminal cost: the optimal full-state controller of the episode
    (certainty equivalence: the additive noise does not change the gains)."""
    a, b, q, r, s = inner.A, inner.B2, inner.Q, inner.R, inner.S
    p = np.zeros_like(a)
    gains = []
    for _ in range(n_steps):
        k = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a + s.T)
        p = q + a.T @ p @ a - (a.T @ p @ b + s) @ k
        p = 0.5 * (p + p.T)
        gains.append(k)
    return np.array(gains[::-1])


class LQG:
    """Finite-horizon LQG for controlgym's information structure (the optimal causal controller).

    At reset the controller sees y' = C x_0 + D21 v (v independent), then step(u_t) returns y_t = C x_t + D21 w_t,
    where the same w_t drives x_{t+1} = A x_t + B1 w_t + B2 u_t. So u_t may use y', y_0, ..., y_{t-1}: the Kalman
    one-step predictor x_{t|t-1} (with the process/measurement noise cross-covariance) and u_t = -K_t x_{t|t-1}.
    """

    def __init__(self, inner, n_steps: int) -> None:
        self.a, self.b1, self.b2, self.c, self.d21 = inner.A, inner.B1, inner.B2, inner.C, inner.D21
        self.noise, self.p0 = inner.noise_cov, inner.random_init_state_cov
        self.gains = lqr_gains(inner, n_steps)

    def reset(self, y: np.ndarray) -> None:
        n = self.a.shape[0]
        p = self.p0 * np.eye(n)
        r = self.c @ p @ self.c.T + self.noise * self.d21 @ self.d21.T
        k = p @ self.c.T @ np.linalg.pinv(r)
        self.x, self.p, self.t = k @ y, p - k @ self.c @ p, 0

    def act(self) -> np.ndarray:
        return -self.gains[self.t] @ self.x

    def update(self, u: np.ndarray, y: np.ndarray) -> None:
        a, c = self.a, self.c
        r = c @ self.p @ c.T + self.noise * self.d21 @ self.d21.T
        g = (a @ self.p @ c.T + self.noise * self.b1 @ self.d21.T) @ np.linalg.pinv(r)
        self.x = a @ self.x + self.b2 @ u + g @ (y - c @ self.x)
        self.p = a @ self.p @ a.T + self.noise * self.b1 @ self.b1.T - g @ r @ g.T
        self.p = 0.5 * (self.p + self.p.T)
        self.t += 1


def episode_return(env, seed: int, controller: LQG | None) -> float:
    """Return of one episode under ``controller`` (u = 0 when it is None)."""
    y, _ = env.reset(seed=seed)
    if controller is not None:
        controller.reset(y)
    total = 0.0
    while True:
        u = np.zeros(env.n_action) if controller is None else controller.act()
        y, reward, terminated, truncated, _ = env.step(u)
        if controller is not None:
            controller.update(u, y)
        total += reward
        if terminated or truncated:
            return total


def pde_scales() -> None:
    """Zero-control and N(0, 1)-action returns of each PDE split (one episode per member, seed = member index)."""
    print("| task | split | members | zero: median / mean [min, max] | random N(0,1): median / mean [min, max] | "
          "diverged |")
    print("|---|---|---|---|---|---|")
    for task in ("cdr", "burgers"):
        for split in SPLITS:
            zero, rand, diverged = [], [], 0
            for spec in task_family(task, split, seed=0):
                env = make(task, spec)
                for store, scale in ((zero, 0.0), (rand, 1.0)):
                    rng = np.random.default_rng(spec.index)
                    env.reset(seed=spec.index)
                    total = 0.0
                    while True:
                        _, reward, terminated, truncated, info = env.step(scale * rng.standard_normal(env.n_action))
                        total += reward
                        if terminated or truncated:
                            diverged += info["diverged"]
                            break
                    store.append(total)

            def fmt(v: list[float]) -> str:
                return f"{np.median(v):.4g} / {np.mean(v):.4g} [{min(v):.4g}, {max(v):.4g}]"

            print(f"| {task} | {split} | {len(zero)} | {fmt(zero)} | {fmt(rand)} | {diverged} |")
    print("| cdr | paper return-to-go prompts | | (-1500, -300) | | |")
    print("| burgers | paper return-to-go prompts | | (-150, -110) | | |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=5, help="episodes per family member")
    parser.add_argument("--tasks", nargs="+", default=["he1", "ac4", "cm3"])
    parser.add_argument("--modes", nargs="+", default=["continuous", "discrete"])
    parser.add_argument("--pde", action="store_true", help="instead: zero-control and random-action returns of the "
                        "CDR and Burgers families (one episode per member; Burgers takes about a minute)")
    args = parser.parse_args()
    t0 = time.time()
    if args.pde:
        pde_scales()
        print(f"\n({time.time() - t0:.0f} s)")
        return
    print("| task | mode | split | members | spectral radius (min-max) | zero: median / mean [5%, 95%] | "
          "lqg_nominal: median / mean [5%, 95%] | lqg_oracle: median / mean [5%, 95%] |")
    print("|---|---|---|---|---|---|---|---|")
    for task in args.tasks:
        nominal_env = make(task)
        nominal_ctrl = LQG(nominal_env.inner, nominal_env.n_steps)
        for mode in args.modes:
            for split in SPLITS:
                specs = task_family(task, split, seed=0, mode=mode)
                radii, returns = [], {"zero": [], "lqg_nominal": [], "lqg_oracle": []}
                n_seeds = args.seeds * (10 if split == "nominal" else 1)
                for spec in specs:
                    env = make(task, spec)
                    radii.append(max(abs(np.linalg.eigvals(env.inner.A))))
                    oracle = LQG(env.inner, env.n_steps)
                    for k in range(n_seeds):
                        seed = 1000 * spec.index + k  # distinct noise per member and episode
                        returns["zero"].append(episode_return(env, seed, None))
                        returns["lqg_nominal"].append(episode_return(env, seed, nominal_ctrl))
                        returns["lqg_oracle"].append(episode_return(env, seed, oracle))

                def fmt(v: list[float]) -> str:
                    if not v:
                        return "n/a"
                    q = np.quantile(v, [0.5, 0.05, 0.95])
                    return f"{q[0]:.3g} / {np.mean(v):.3g} [{q[1]:.3g}, {q[2]:.3g}]"

                print(f"| {task} | {mode} | {split} | {len(specs)} | {min(radii):.4f}-{max(radii):.4f} | "
                      f"{fmt(returns['zero'])} | {fmt(returns['lqg_nominal'])} | {fmt(returns['lqg_oracle'])} |")
        print(f"| {task} | paper return-to-go prompts | | | | {PAPER_RTG[task]} | | |")
    print(f"\n({args.seeds} episodes per member, {time.time() - t0:.0f} s)")


if __name__ == "__main__":
    main()
