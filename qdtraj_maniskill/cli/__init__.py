"""The ``qdtraj`` command line: one subcommand per job, each a thin layer over the library."""

from qdtraj_maniskill.cli.commands import main

__all__ = ["main"]
