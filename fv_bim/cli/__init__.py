"""The ``fv`` command line: one entry point, one module per subcommand.

Each subcommand module in this package has ``HELP`` (its line in ``fv --help``) and
``add_parser(subparsers)``, which registers its arguments and sets ``func`` to the function
that runs it and returns the exit status. Only the subcommand being run gets its full parser;
the others are listed with their ``HELP`` alone. The modules import the libraries (numpy,
scipy, IfcOpenShell, OpenCV) inside ``run()``, and a subcommand's ``add_parser`` may import
the library constants its options show, so ``fv --help`` and ``fv extract --help`` start
in about the time of a bare interpreter (``tests/benchmarks/bench_cli.py``).

Domain errors (:class:`fv_vision.errors.FvError`) become one sentence on stderr and exit
status 2; ``--verbose`` shows the traceback instead. Warnings are printed as
``warning: ...`` lines.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback
import warnings

from fv_vision.errors import FvError

__all__ = ["main", "build_parser", "SUBCOMMANDS"]

#: Subcommands as typed, in the order ``fv --help`` lists them; each one's module is its name
#: with ``_`` for ``-`` (``export-cloud`` is ``export_cloud.py``).
SUBCOMMANDS = (
    "demo",
    "check",
    "simulate",
    "capture",
    "extract",
    "observe",
    "register",
    "points",
    "targets",
    "export-cloud",
    "batch",
)

EXIT_BAD_INPUT = 2


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The ``fv`` parser, complete for the subcommand ``argv`` runs (all when ``argv`` is None)."""
    chosen = _command_in(argv) if argv is not None else None
    parser = argparse.ArgumentParser(
        prog="fv",
        description="FrameVision: measure timber framing with a depth camera and check it "
        "against the IFC plan.",
        formatter_class=_HelpFormatter,
    )
    parser.add_argument("--verbose", action="store_true", help="show tracebacks and details")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in SUBCOMMANDS:
        module = importlib.import_module(f"{__name__}.{name.replace('-', '_')}")
        if argv is None or name == chosen:
            module.add_parser(subparsers)
        else:
            subparsers.add_parser(name, help=module.HELP)
    for command in subparsers.choices.values():
        # Also after the subcommand (``fv check ... --verbose``), without undoing it before.
        command.add_argument(
            "--verbose",
            action="store_true",
            default=argparse.SUPPRESS,
            help="show tracebacks and details",
        )
    return parser


class _HelpFormatter(argparse.HelpFormatter):
    """Aligns the subcommands' help counting their indent, which argparse leaves out: a name
    of more than 10 characters (``export-cloud``) would push its help onto the next line."""

    def add_argument(self, action: argparse.Action) -> None:
        super().add_argument(action)
        if action.help is not argparse.SUPPRESS:
            for sub in self._iter_indented_subactions(action):
                width = len(self._format_action_invocation(sub)) + self._current_indent
                self._action_max_length = max(self._action_max_length, width)


def _command_in(argv: list[str]) -> str | None:
    """The subcommand ``argv`` names: its first word that is no option (``fv`` takes only
    ``--verbose`` and ``--help`` before the subcommand, neither with a value)."""
    return next((arg for arg in argv if not arg.startswith("-")), None)


def _print_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"warning: {message}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    """Run ``fv`` with ``argv`` (default: the process arguments); return the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(argv).parse_args(argv)
    previous = warnings.showwarning
    warnings.showwarning = _print_warning
    try:
        return int(args.func(args) or 0)
    except FvError as error:
        if args.verbose:
            traceback.print_exc()
        print(f"error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:
        # The reader went away (``fv points ... | head``): stop quietly, as Unix tools do.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except KeyboardInterrupt:
        print("error: interrupted.", file=sys.stderr)
        return 130
    except Exception as error:  # a bug, or an input no check foresaw: still one sentence
        if args.verbose:
            traceback.print_exc()
        print(
            f"error: unexpected {type(error).__name__}: {error} (run with --verbose for the "
            "traceback and report it).",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    finally:
        warnings.showwarning = previous


if __name__ == "__main__":
    sys.exit(main())
