"""The ``solostep`` console script: one subcommand per tool.

Each subcommand module exposes ``add_arguments(parser)`` and ``run(args) -> int``; bad
input ends with a one-line ``error: ...`` and exit code 2, never a traceback. Option
values may be negative numbers or lists (``solostep walk --command -0.2,0,0``), here and
in ``python -m train.<name>``.

A command's results (tables, summaries, the paths it wrote) go to stdout; its notes and
warnings are ``logging`` records of the project's loggers (``train.*``, ``agents.*``, …),
written to stderr as plain lines, from INFO on (``--quiet``: from WARNING on).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import re
import sys

from .distributed import WorkerDied

#: subcommand -> (module, one-line help)
SUBCOMMANDS = {
    "walk": ("train.walk", "simulate the walking controller and report tracking metrics"),
    "collect": ("train.collect", "collect MPC-expert rollouts into a Minari dataset"),
    "evaluate": ("train.evaluate", "evaluate footstep policies on the seeded suites"),
    "train": ("train.train", "train policies (bc, dagger, ppo, residual-ppo)"),
    "baseline": ("train.baselines", "export, verify and evaluate shipped baselines (data-only policy folders)"),
    "leaderboard": ("train.leaderboard", "regenerate the leaderboard in docs/results.md from the committed results"),
}


#: the loggers of the project's packages, whose records a command writes to stderr
LOGGERS = ("train", "agents", "envs", "mpc")


class StderrHandler(logging.Handler):
    """Records as plain ``message`` lines on the *current* ``sys.stderr`` (tests and callers
    may swap it); above an open tqdm progress bar, the line is written through ``tqdm.write``
    so that the bar is redrawn below it instead of torn."""

    def __init__(self) -> None:
        super().__init__()
        self.setFormatter(logging.Formatter("%(message)s"))

    def emit(self, record: logging.LogRecord) -> None:
        try:
            line = self.format(record)
            tqdm = sys.modules.get("tqdm")   # only if a bar may be open: never imported for this
            if tqdm is not None:
                tqdm.tqdm.write(line, file=sys.stderr)
            else:
                sys.stderr.write(line + "\n")
            sys.stderr.flush()
        except Exception:  # noqa: BLE001 - logging's contract: report, never raise
            self.handleError(record)


def configure_logging(quiet: bool = False) -> None:
    """One :class:`StderrHandler` on each of :data:`LOGGERS`, from INFO on (``quiet``: from
    WARNING on); calling it again only sets the level."""
    for name in LOGGERS:
        log = logging.getLogger(name)
        log.setLevel(logging.WARNING if quiet else logging.INFO)
        if not any(isinstance(h, StderrHandler) for h in log.handlers):
            log.addHandler(StderrHandler())


#: a value argparse would take for an option: ``-0.3,0,0``, ``-1e-3``, ``-.5``, ``-inf``
_NEGATIVE_VALUE = re.compile(r"^-(\d|\.\d|inf|nan)", re.IGNORECASE)


def join_negative_values(parser: argparse.ArgumentParser, argv: list[str]) -> list[str]:
    """``--opt -0.3,0,0`` → ``--opt=-0.3,0,0`` for the options of ``parser`` taking one value.

    argparse reads a token starting with ``-`` as an option unless it is a plain negative
    number (``-1``, ``-0.5``), so ``--command -0.3,0,0`` fails with "expected one argument";
    the ``=`` form is unambiguous. Unique prefixes of long options (argparse's abbreviations)
    count too; nothing after ``--`` is touched.
    """
    one_value = {}
    for action in parser._actions:  # read only: argparse has no public list of its options
        for opt in action.option_strings:
            one_value[opt] = action.nargs in (None, 1, "?")
    out, i = [], 0
    while i < len(argv):
        tok = argv[i]
        if tok == "--":
            out.extend(argv[i:])
            break
        opt = tok
        if opt not in one_value and opt.startswith("--") and "=" not in opt and parser.allow_abbrev:
            matches = [o for o in one_value if o.startswith(opt)]
            opt = matches[0] if len(matches) == 1 else tok
        if one_value.get(opt) and i + 1 < len(argv) and _NEGATIVE_VALUE.match(argv[i + 1]):
            out.append(f"{tok}={argv[i + 1]}")
            i += 2
            continue
        out.append(tok)
        i += 1
    return out


class ArgumentParser(argparse.ArgumentParser):
    """argparse's parser that also accepts negative numbers and lists as option values
    (``--command -0.3,0,0``), see :func:`join_negative_values`; its subparsers are of this class too."""

    def parse_known_args(self, args=None, namespace=None):
        args = sys.argv[1:] if args is None else list(args)
        return super().parse_known_args(join_negative_values(self, args), namespace)

    def error(self, message: str):
        """One line and exit code 2 (argparse's own prints the whole usage block first)."""
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="solostep", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="_subcommand", required=True, metavar="{" + ",".join(SUBCOMMANDS) + "}")
    for name, (module, help_text) in SUBCOMMANDS.items():
        sub_parser = sub.add_parser(name, help=help_text, description=help_text)
        importlib.import_module(module).add_arguments(sub_parser)
        sub_parser.set_defaults(_module=module)
    return parser


def module_parser(module: str) -> ArgumentParser:
    """The parser of ``python -m train.<name>``."""
    mod = importlib.import_module(module)
    parser = ArgumentParser(prog=f"python -m {module}", description=mod.__doc__.splitlines()[0])
    mod.add_arguments(parser)
    return parser


def run_module(module: str, argv: list[str] | None = None) -> int:
    """Entry point of ``python -m train.<name>``."""
    parser = module_parser(module)
    return _run(parser.prog, importlib.import_module(module), parser.parse_args(argv))


def _run(prog: str, mod, args: argparse.Namespace) -> int:
    """Run a subcommand; bad input → one line on stderr and exit code 2; a worker lost for
    good (a Ray node gone, :class:`train.distributed.WorkerDied`) → one line and exit code 1."""
    configure_logging(quiet=bool(getattr(args, "quiet", False)))
    try:
        return int(mod.run(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except WorkerDied as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    return _run(f"solostep {args._subcommand}", importlib.import_module(args._module), args)


if __name__ == "__main__":
    sys.exit(main())
