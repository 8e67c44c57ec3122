"""Print the markdown tables of docs/results.md from the JSON files in results/ (no training, no evaluation).

    python examples/results_tables.py              # every table whose results exist

Columns come from ``examples/paper_table2.py`` outputs (``table2-<task>.json`` under ``results/`` and its
variants' sub-folders) and ``examples/paper_table2_prompt_dt.py`` (``table2-prompt-dt-<task>.json``).
A missing file prints as ``-``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

TASKS = ("he1", "ac4", "cm3", "cdr", "burgers")
SPLITS = (("test_in", "In."), ("test_out", "Out."))


def _load(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.is_file() else None


def _first(root: Path, patterns: str, task: str) -> dict | None:
    """The first existing file of ``a.json|b.json`` alternatives."""
    for pattern in patterns.split("|"):
        result = _load(root / pattern.format(task=task))
        if result is not None:
            return result
    return None


def cell(result: dict | None, split: str, key: str, ceiling: bool = False) -> str:
    """``mean ± std`` of one protocol (``zero_shot``, ``k_shot`` or ``prompt_dt``), or its ceiling fraction."""
    if result is None or split not in result or key not in result[split]:
        return "-"
    if key == "k_shot" and not result.get("k"):
        return "-"  # a zero-shot-only run (--kshot 0) stores its 0-shot scores under k_shot too
    s = result[split][key]
    if ceiling:
        return f"{s['ceiling_fraction_mean']:.1%}" if "ceiling_fraction_mean" in s else "-"
    return f"{s['normalized_mean']:.3f} ± {s['normalized_std']:.3f}"


def table(root: Path, columns: list[tuple[str, str, str, bool]]) -> str:
    """Rows per (split, task); ``columns`` are (header, file pattern, protocol key, ceiling?)."""
    lines = ["| split | task | " + " | ".join(c[0] for c in columns) + " |",
             "|---|---|" + "---|" * len(columns)]
    for split, label in SPLITS:
        for task in TASKS:
            cells = [cell(_first(root, pattern, task), split, key, ceil) for _, pattern, key, ceil in columns]
            if all(c == "-" for c in cells):
                continue
            lines.append(f"| {label} | {task} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--results", default="results")
    args = parser.parse_args()
    root = Path(args.results)
    print("Table II (zoo entries, Prompt-DT):\n")
    print(table(root, [("DT 0-shot", "table2-{task}.json", "zero_shot", False),
                       ("DT 10-shot", "table2-{task}.json", "k_shot", False),
                       ("ceiling 0-shot", "table2-{task}.json", "zero_shot", True),
                       ("Prompt-DT", "table2-prompt-dt-{task}.json", "prompt_dt", False)]))
    print("\nShared backbone vs per-task models:\n")
    per_task = "action-inputs/table2-{task}.json|table2-{task}.json"  # the same recipe for every task
    print(table(root, [("per-task 0-shot", per_task, "zero_shot", False),
                       ("shared, task heads only 0-shot", "shared-joint/table2-{task}.json", "zero_shot", False),
                       ("shared + adapter 0-shot", "shared/table2-{task}.json", "zero_shot", False),
                       ("per-task 10-shot", per_task, "k_shot", False),
                       ("shared + adapter 10-shot", "shared-kshot/table2-{task}.json", "k_shot", False)]))
    print("\nBeyond the expert (variants):\n")
    print(table(root, [("expert data 0-shot", "table2-{task}.json", "zero_shot", False),
                       ("no action inputs 0-shot", "noact/table2-{task}.json", "zero_shot", False),
                       ("no action inputs 10-shot", "noact/table2-{task}.json", "k_shot", False),
                       ("LQG data 0-shot", "lqg/table2-{task}.json", "zero_shot", False),
                       ("LQG data 10-shot", "lqg/table2-{task}.json", "k_shot", False),
                       ("LQG data ceiling 0-shot", "lqg/table2-{task}.json", "zero_shot", True),
                       ("LQG, no action inputs 0-shot", "lqg-noact/table2-{task}.json", "zero_shot", False)]))


if __name__ == "__main__":
    main()
