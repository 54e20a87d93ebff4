"""The ``jamshear`` command line.

Each subcommand lives in ``jamshear/commands/<name>.py`` with ``register(subparsers)``
(building its parser, light imports only) and ``run(args)`` (the work). User errors
(:class:`~jamshear.checks.ParameterError`, :class:`~jamshear.io.FileFormatError`) print a
one-line message and exit with status 2; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS = (
    "prepare",
    "run",
    "demo",
    "sweep",
    "merge",
    "linear",
    "analyze",
)


class _Parser(argparse.ArgumentParser):
    """argparse that exits with status 2 and a one-line message (its default)."""


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="jamshear",
        description="Jammed athermal disks under oscillatory shear (JAX, float64).",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    from jamshear import __version__

    parser.add_argument("--version", action="version", version=f"jamshear {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        importlib.import_module(f"jamshear.commands.{name}").register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from jamshear.checks import ParameterError
    from jamshear.io import FileFormatError

    try:
        import jax

        # The command line is an application: it asks for float64 explicitly here,
        # never as a side effect of importing the library.
        jax.config.update("jax_enable_x64", True)
        return int(args.func(args) or 0)
    except (ParameterError, FileFormatError) as e:
        if args.debug:
            raise
        print(f"jamshear {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"jamshear {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
