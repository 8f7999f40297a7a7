"""The ``fv`` command line: one entry point, one module per subcommand.

Each subcommand module in this package has ``add_parser(subparsers)``, which registers its
arguments and sets ``func`` to the function that runs it and returns the exit status. Domain
errors (:class:`fv_vision.errors.FvError`) become one sentence on stderr and exit status 2;
``--verbose`` shows the traceback instead. Warnings are printed as ``warning: ...`` lines.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import traceback
import warnings

from fv_vision.errors import FvError

__all__ = ["main", "SUBCOMMANDS"]

#: Subcommand modules, in the order ``fv --help`` lists them.
SUBCOMMANDS = ("demo", "check", "simulate", "capture", "extract", "register", "points", "targets")

EXIT_BAD_INPUT = 2


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fv",
        description="FrameVision: measure timber framing with a depth camera and check it "
        "against the IFC plan.",
    )
    parser.add_argument("--verbose", action="store_true", help="show tracebacks and details")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in SUBCOMMANDS:
        module = importlib.import_module(f"{__name__}.{name}")
        module.add_parser(subparsers)
    for command in subparsers.choices.values():
        # Also after the subcommand (``fv check ... --verbose``), without undoing it before.
        command.add_argument(
            "--verbose",
            action="store_true",
            default=argparse.SUPPRESS,
            help="show tracebacks and details",
        )
    return parser


def _print_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"warning: {message}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    """Run ``fv`` with ``argv`` (default: the process arguments); return the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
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
