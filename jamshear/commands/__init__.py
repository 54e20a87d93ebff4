"""Subcommands of the ``jamshear`` command line (one module each)."""
