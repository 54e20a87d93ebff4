"""The ``jamshear`` command line.

Each subcommand lives in ``jamshear/commands/<name>.py`` with ``register(subparsers)``
(building its parser, light imports only) and ``run(args)`` (the work). User errors
(:class:`~jamshear.checks.ParameterError`, :class:`~jamshear.io.FileFormatError`) print a
one-line message and exit with status 2; a refused read/write (full disk) exits 1, a run
that blew up exits 3, SIGINT/SIGTERM exit 128 + the signal number, always with one line
and no traceback; ``--debug`` shows the traceback instead (docs/robustness.md).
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
    "reproduce",
    "export",
    "plot",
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
    parser.add_argument(
        "--cpu-devices", type=int, default=None, metavar="N",
        help="split the CPU into N JAX devices of one thread each, e.g. one per core "
        "(batches are sharded over devices, results are identical); sets XLA_FLAGS="
        "'--xla_force_host_platform_device_count=N --xla_cpu_multi_thread_eigen=false "
        "intra_op_parallelism_threads=1' before JAX starts. Default: JAX's own (one "
        "multi-threaded CPU device)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        importlib.import_module(f"jamshear.commands.{name}").register(sub)
    return parser


EXIT_USAGE = 2  # bad parameters or input files (also argparse's own errors)
EXIT_IO = 1  # the operating system refused a read or write (full disk, permissions)
EXIT_FAULT = 3  # the run itself failed (NaN/inf); the last good checkpoint is kept


def _terminate(signum, _frame):
    # SIGTERM outside the run loop behaves like Ctrl-C, so that atomic writes in
    # progress remove their temporary files (the run loop installs its own handler).
    raise KeyboardInterrupt(signum)


def main(argv=None) -> int:
    """Run one subcommand; returns the exit status (0 success, 1 I/O error, 2 bad input,
    3 run fault, 128 + signal number when interrupted)."""
    import signal

    parser = build_parser()
    args = parser.parse_args(argv)
    from jamshear.checks import ParameterError
    from jamshear.io import FileFormatError

    def fail(msg: str, status: int) -> int:
        msg = " ".join(msg.split())  # one line, whatever a library put in its message
        print(f"jamshear {args.command}: {msg}", file=sys.stderr)
        return status

    try:
        old_term = signal.signal(signal.SIGTERM, _terminate)
    except ValueError:  # not the main thread
        old_term = None
    try:
        if args.cpu_devices is not None:
            _cpu_devices(args.cpu_devices)
        import jax

        # The command line is an application: it asks for float64 explicitly here,
        # never as a side effect of importing the library.
        jax.config.update("jax_enable_x64", True)
        return int(args.func(args) or 0)
    except (ParameterError, FileFormatError) as e:
        if args.debug:
            raise
        return fail(f"error: {e}", EXIT_USAGE)
    except KeyboardInterrupt as e:
        if args.debug:
            raise
        signum = e.args[0] if e.args and isinstance(e.args[0], int) else signal.SIGINT
        return fail(f"interrupted by signal {int(signum)}", 128 + int(signum))
    except OSError as e:
        if args.debug:
            raise
        return fail(f"error: {e}", EXIT_IO)
    except Exception as e:
        from jamshear.oscillatory import Interrupted, RunFault

        if args.debug or not isinstance(e, (Interrupted, RunFault)):
            raise
        if isinstance(e, RunFault):
            return fail(f"error: {e}", EXIT_FAULT)
        signum = getattr(e, "signum", None) or _signal_in(str(e)) or signal.SIGINT
        return fail(str(e), 128 + int(signum))
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)


def _cpu_devices(n: int) -> None:
    """Ask XLA for ``n`` host (CPU) devices; refuse when JAX already runs with another
    count in this process or ``XLA_FLAGS`` asks for a different one."""
    import os
    import re

    from jamshear.checks import ParameterError, check_range

    check_range("cpu_devices", n, 1, 1024, integer=True)
    flag = "--xla_force_host_platform_device_count"
    flags = os.environ.get("XLA_FLAGS", "")
    m = re.search(flag + r"=(\d+)", flags)
    if m and int(m.group(1)) != n:
        raise ParameterError(f"cpu_devices={n} conflicts with XLA_FLAGS ({m.group(0)})")
    if not m:  # the device count must come before other flags (XLA drops it otherwise);
        # one thread per device: the pair pass is scatter-bound and XLA's intra-op thread
        # pool only adds contention (benchmarks/README.md)
        one = ("--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
               if "intra_op_parallelism_threads" not in flags else "")
        os.environ["XLA_FLAGS"] = " ".join(x for x in (f"{flag}={n}", flags, one) if x)
    import jax

    got = len(jax.devices("cpu"))
    if got != n:
        if not m:  # leave the environment of this process as it was
            if flags:
                os.environ["XLA_FLAGS"] = flags
            else:
                del os.environ["XLA_FLAGS"]
        raise ParameterError(
            f"cpu_devices={n}: JAX already started with {got} CPU device(s) in this "
            "process; give the option to a fresh jamshear process")


def _signal_in(message: str):
    """The signal number in run.Interrupted's message ("stopped by signal 15 ...")."""
    import re

    m = re.search(r"signal (\d+)", message)
    return int(m.group(1)) if m else None


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
