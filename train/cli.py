"""The ``solostep`` console script: one subcommand per tool.

Each subcommand module exposes ``add_arguments(parser)`` and ``run(args) -> int``; bad
input ends with a one-line ``error: ...`` and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: subcommand -> (module, one-line help)
SUBCOMMANDS = {
    "walk": ("train.walk", "simulate the walking controller and report tracking metrics"),
    "collect": ("train.collect", "collect MPC-expert rollouts into a Minari dataset"),
    "evaluate": ("train.evaluate", "evaluate footstep policies on the seeded suites"),
    "train": ("train.train", "train policies (bc, dagger, ppo, residual-ppo)"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="solostep", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="_subcommand", required=True, metavar="{" + ",".join(SUBCOMMANDS) + "}")
    for name, (module, help_text) in SUBCOMMANDS.items():
        sub_parser = sub.add_parser(name, help=help_text, description=help_text)
        importlib.import_module(module).add_arguments(sub_parser)
        sub_parser.set_defaults(_module=module)
    return parser


def run_module(module: str, argv: list[str] | None = None) -> int:
    """Entry point of ``python -m train.<name>``."""
    mod = importlib.import_module(module)
    parser = argparse.ArgumentParser(prog=f"python -m {module}", description=mod.__doc__.splitlines()[0])
    mod.add_arguments(parser)
    return _run(parser.prog, mod, parser.parse_args(argv))


def _run(prog: str, mod, args: argparse.Namespace) -> int:
    """Run a subcommand; bad input → one line on stderr and exit code 2."""
    try:
        return int(mod.run(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    return _run(f"solostep {args._subcommand}", importlib.import_module(args._module), args)


if __name__ == "__main__":
    sys.exit(main())
