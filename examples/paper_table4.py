"""Table IV of the paper on our data: output-feedback H2/H-infinity designed on the nominal model vs the DT.

As in the paper: the controller is designed on the unperturbed model for every gamma of the paper's grid;
the gamma with the best mean score on the in-distribution tests is kept and applied to the OOD tests; scores
are capped to [-1, 2] before averaging. Scores use the exact closed-loop expected return of each design on
each test task's true model (no sampling noise) and the dataset's expert/medium reference returns. Both the
finite-horizon and the stationary design are reported. DT columns come from ``results/table2-<task>.json``.

    python examples/paper_table4.py he1 ac4 cm3
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from dtpolicy.data.offline import OfflineDataset
from dtpolicy.envs import make, task_family
from dtpolicy.references import (
    PAPER_GAMMAS,
    H2HinfController,
    InfeasibleDesignError,
    LinearModel,
    closed_loop_expected_return,
)

PAPER = {  # H2/Hinf (0-shot), DT (0-shot), DT (10-shot)
    ("he1", "test_in"): ("1.472 ± 0.358", "0.860 ± 0.107", "0.979 ± 0.134"),
    ("he1", "test_out"): ("0.665 ± 1.219", "0.728 ± 0.137", "1.017 ± 0.159"),
    ("ac4", "test_in"): ("-0.552 ± 0.738", "0.679 ± 0.228", "0.651 ± 0.140"),
    ("ac4", "test_out"): ("-0.297 ± 1.232", "0.626 ± 0.146", "1.129 ± 0.162"),
    ("cm3", "test_in"): ("1.310 ± 0.279", "1.120 ± 0.067", "1.255 ± 0.082"),
    ("cm3", "test_out"): ("0.522 ± 1.359", "1.270 ± 0.338", "1.455 ± 0.347"),
}


def scores(task: str, dataset: OfflineDataset, split: str, controller: H2HinfController) -> np.ndarray:
    refs = dataset.reference_returns(split)
    out = []
    for spec, ref in zip(dataset.specs(split), refs, strict=True):
        ret = closed_loop_expected_return(LinearModel.from_controlgym(make(task, params=spec)), controller)
        score = (ret - ref["medium"]) / (ref["expert"] - ref["medium"]) if np.isfinite(ret) else -np.inf
        out.append(float(np.clip(score, -1.0, 2.0)))
    return np.array(out)


def run(task: str, dataset_root: str, results: str) -> dict:
    dataset = OfflineDataset(dataset_root, task)
    nominal = LinearModel.from_controlgym(make(task, params=task_family(task, "nominal")[0]))
    out: dict = {"task": task, "gammas": list(PAPER_GAMMAS)}
    for stationary in (False, True):
        best = None
        for gamma in PAPER_GAMMAS:
            try:
                controller = H2HinfController(nominal, gamma, stationary=stationary)
            except InfeasibleDesignError:
                continue
            s_in = scores(task, dataset, "test_in", controller)
            if best is None or s_in.mean() > best[1].mean():
                best = (gamma, s_in, controller)
        gamma, s_in, controller = best
        s_out = scores(task, dataset, "test_out", controller)
        out["stationary" if stationary else "finite_horizon"] = {
            "gamma": gamma, "test_in": s_in.tolist(), "test_out": s_out.tolist()}
    table2 = Path(results) / f"table2-{task}.json"
    if table2.is_file():
        out["dt"] = json.loads(table2.read_text())
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("tasks", nargs="+", choices=["he1", "ac4", "cm3"])
    parser.add_argument("--dataset", default="datasets")
    parser.add_argument("--results", default="results")
    args = parser.parse_args()
    for task in args.tasks:
        result = run(task, args.dataset, args.results)
        Path(args.results).mkdir(parents=True, exist_ok=True)
        (Path(args.results) / f"table4-{task}.json").write_text(json.dumps(result, indent=2))
        for split in ("test_in", "test_out"):
            cells = []
            for kind in ("finite_horizon", "stationary"):
                s = np.array(result[kind][split])
                cells.append(f"{s.mean():.3f} ± {s.std():.3f} (γ={result[kind]['gamma']:g})")
            dt = result.get("dt", {}).get(split)
            dt_cells = [f"{dt[k]['normalized_mean']:.3f} ± {dt[k]['normalized_std']:.3f}" if dt else "-"
                        for k in ("zero_shot", "k_shot")]
            print(f"| {'In.' if split == 'test_in' else 'Out.'} | {task} | {' | '.join(cells)} | "
                  f"{' | '.join(dt_cells)} | {' | '.join(PAPER[(task, split)])} |", flush=True)


if __name__ == "__main__":
    main()
