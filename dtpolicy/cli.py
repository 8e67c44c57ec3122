"""The ``dtpolicy`` command line.

Each subcommand lives in the module that does its work and registers itself
here through a ``register(subparsers)`` function.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Sequence

#: modules that add subcommands (each defines ``register(subparsers)``)
COMMAND_MODULES: list[str] = ["dtpolicy.data.collect", "dtpolicy.evaluation", "dtpolicy.recipes"]


def _list(args: argparse.Namespace) -> int:
    from .hub import zoo_entries

    entries = zoo_entries()
    if not entries:
        print("no zoo entries installed")
    for name, folder in entries.items():
        print(f"{name:12} {folder}")
    return 0


def _info(args: argparse.Namespace) -> int:
    from .policy import DTPolicy

    policy = DTPolicy.from_pretrained(args.name, revision=args.revision)
    print(policy)
    print(json.dumps(policy.config.to_dict(), indent=2))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    parser = argparse.ArgumentParser(prog="dtpolicy", description="Decision Transformer controllers")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("list", help="list the zoo's pretrained policies")
    p.set_defaults(func=_list)
    p = sub.add_parser("info", help="show a policy's configuration")
    p.add_argument("name", help="zoo name, folder or Hub repo id")
    p.add_argument("--revision", default=None, help="Hub revision")
    p.set_defaults(func=_info)
    for module in COMMAND_MODULES:
        importlib.import_module(module).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``dtpolicy`` script."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, LookupError, OSError) as exc:
        print(f"dtpolicy {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
