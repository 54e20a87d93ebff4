"""The in-process command line, as the CLI tests call it (one helper, not one per file)."""

from __future__ import annotations

from jamshear import cli


def call(argv, capsys):
    """Run ``jamshear ARGV`` in this process: ``(exit status, stdout, stderr)``.

    argparse errors leave through ``SystemExit``; its code is the exit status.
    """
    try:
        rc = cli.main(list(argv))
    except SystemExit as e:
        rc = e.code
    captured = capsys.readouterr()
    return rc, captured.out, captured.err
