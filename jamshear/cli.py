"""The ``jamshear`` command line.

Each subcommand lives in ``jamshear/commands/<name>.py`` with ``register(subparsers)``
(building its parser, light imports only) and ``run(args)`` (the work). User errors
(:class:`~jamshear.checks.ParameterError`, :class:`~jamshear.io.FileFormatError`) print a
one-line message and exit with status 2; a refused read/write (full disk) exits 1, a run
that blew up exits 3, SIGINT/SIGTERM exit 128 + the signal number, always with one line
and no traceback; ``--debug`` shows the traceback instead (docs/robustness.md).

Process settings (:func:`apply_process_settings`; README "Command line"): when ``jamshear``
is the program (``main()`` without ``argv``: the console script), ``run``, ``sweep``,
``reproduce`` and ``demo`` split the CPU into one single-threaded JAX device per core
(``--cpu-devices N`` or ``JAMSHEAR_CPU_DEVICES=N`` to choose), and every command uses
JAX's persistent compilation cache in ``$JAMSHEAR_CACHE_DIR`` (default
``$XDG_CACHE_HOME/jamshear/jax``, i.e. ``~/.cache/jamshear/jax``; ``--no-cache`` or
``JAMSHEAR_NO_CACHE=1`` switch it off). ``main(argv)`` called from Python (tests, scripts)
leaves the calling process's JAX alone unless these are asked for explicitly: it may
already run JAX with its own devices.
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
    _add_process_options(parser, None)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        p = importlib.import_module(f"jamshear.commands.{name}").register(sub)
        # the same options after the command (`jamshear run ... --cpu-devices 2`); a value
        # given there wins over one given before it
        _add_process_options(p, argparse.SUPPRESS)
    return parser


# commands that shard a batch of samples over devices: all cores by default on a CPU
MULTI_DEVICE = ("run", "sweep", "reproduce", "demo")


def _add_process_options(p, default) -> None:
    g = p.add_argument_group("process settings (before or after the command)")
    g.add_argument(
        "--cpu-devices", type=int, default=default, metavar="N",
        help="split the CPU into N JAX devices of one thread each (batches are sharded "
        "over devices; results agree to round-off). Default for run, sweep, reproduce "
        "and demo: one per core available to this process (or $JAMSHEAR_CPU_DEVICES); "
        "sets XLA_FLAGS='--xla_force_host_platform_device_count=N "
        "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1' before JAX "
        "starts. A GPU, when present, is used as before")
    g.add_argument(
        "--no-cache", action="store_true", default=default,
        help="do not use the persistent compilation cache ($JAMSHEAR_CACHE_DIR, default "
        "~/.cache/jamshear/jax; also JAMSHEAR_NO_CACHE=1)")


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
    program = argv is None  # the console script: jamshear is this process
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
        apply_process_settings(args, program)
        import jax

        # The command line is an application: it asks for float64 explicitly here,
        # never as a side effect of importing the library.
        jax.config.update("jax_enable_x64", True)
        from jamshear import io

        io.set_provenance(command=_command_line(argv))  # for this command's files only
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
        if "jamshear.io" in sys.modules:
            sys.modules["jamshear.io"].set_provenance(command=None)


def _command_line(argv) -> str:
    """The command as typed (``jamshear run ...``), recorded in every file written."""
    import shlex

    return shlex.join(["jamshear", *(sys.argv[1:] if argv is None else map(str, argv))])


def _jax_started() -> bool:
    """Whether JAX's backends (and so its device count) are fixed in this process."""
    from jamshear.checks import jax_backends_started

    return jax_backends_started()


def cache_dir():
    """Where the command line keeps JAX's persistent compilation cache
    (:func:`jamshear.cache_location`: ``$JAMSHEAR_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/jamshear/jax``, i.e. ``~/.cache/...``)."""
    import jamshear

    return jamshear.cache_location()


def _truthy(name: str) -> bool:
    import os

    return os.environ.get(name, "").strip().lower() not in ("", "0", "false", "no", "off")


def apply_process_settings(args, program: bool) -> dict:
    """Devices and compilation cache for this command, before JAX starts (module
    docstring). Returns what was set, for the files' provenance attributes."""
    import os

    from jamshear.checks import ParameterError

    out = {}
    n, explicit = args.cpu_devices, args.cpu_devices is not None
    if n is None and os.environ.get("JAMSHEAR_CPU_DEVICES", "").strip():
        text = os.environ["JAMSHEAR_CPU_DEVICES"].strip()
        try:
            n, explicit = int(text), True
        except ValueError:
            raise ParameterError(f"JAMSHEAR_CPU_DEVICES={text!r} is not an integer "
                                 "number of devices ≥ 1") from None
    if n is None and program and args.command in MULTI_DEVICE:
        if "--xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
            n = _cores()
    if n is not None:
        _cpu_devices(n, explicit)
    if program or os.environ.get("JAMSHEAR_CACHE_DIR"):
        if not (args.no_cache or _truthy("JAMSHEAR_NO_CACHE")):
            out["compilation_cache"] = _compilation_cache()
    return out


def _cores() -> int:
    import os

    try:
        return len(os.sched_getaffinity(0))  # what this process may use (taskset, cgroups)
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _compilation_cache():
    """Switch on JAX's persistent compilation cache (:func:`jamshear.enable_compilation_cache`).
    Returns the directory, or None when it cannot be created (then no cache)."""
    import jamshear

    try:
        return jamshear.enable_compilation_cache(cache_dir())
    except OSError as e:  # a read-only home must not stop a run
        print(f"jamshear: no compilation cache ({cache_dir()}: {e.strerror or e})",
              file=sys.stderr)
        return None


def _cpu_devices(n: int, explicit: bool = True) -> None:
    """Ask XLA for ``n`` host (CPU) devices of one thread each. Explicit requests are
    refused when JAX already runs with another count in this process or ``XLA_FLAGS``
    asks for a different one; the default (one per core) then leaves JAX as it is."""
    import os
    import re

    from jamshear.checks import ParameterError, check_range

    check_range("cpu_devices", n, 1, 1024, integer=True)
    flag = "--xla_force_host_platform_device_count"
    flags = os.environ.get("XLA_FLAGS", "")
    m = re.search(flag + r"=(\d+)", flags)
    if m and int(m.group(1)) != n:
        if not explicit:
            return
        raise ParameterError(f"cpu_devices={n} conflicts with XLA_FLAGS ({m.group(0)})")
    if _jax_started():
        import jax

        got = len(jax.devices("cpu"))
        if got != n and explicit:
            raise ParameterError(
                f"cpu_devices={n}: JAX already started with {got} CPU device(s) in this "
                "process; give the option to a fresh jamshear process")
        if got != n:
            print(f"jamshear: JAX already runs with {got} CPU device(s) in this process; "
                  f"using them (not one per core)", file=sys.stderr)
        return
    if not m:  # the device count must come before other flags (XLA drops it otherwise);
        # one thread per device: the pair pass is scatter-bound and XLA's intra-op thread
        # pool only adds contention (benchmarks/README.md)
        one = ("--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
               if "intra_op_parallelism_threads" not in flags else "")
        os.environ["XLA_FLAGS"] = " ".join(x for x in (f"{flag}={n}", flags, one) if x)
    # JAX reads XLA_FLAGS when it starts its backends (later, and not before
    # jax.distributed.initialize in `sweep --distributed`)


def _signal_in(message: str):
    """The signal number in run.Interrupted's message ("stopped by signal 15 ...")."""
    import re

    m = re.search(r"signal (\d+)", message)
    return int(m.group(1)) if m else None


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
