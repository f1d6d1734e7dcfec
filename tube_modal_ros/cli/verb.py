"""The base of a ``tube-modal`` verb, as ros2cli's ``VerbExtension``."""

from __future__ import annotations

import argparse

__all__ = ["VerbExtension"]


class VerbExtension:
    """One verb: its ``name`` and ``help``, its arguments, and what it does.

    A verb module holds one subclass; :data:`..VERBS` registers it.
    """

    name = ""
    help = ""
    epilog: str | None = None

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        """Add the verb's arguments to its subparser."""

    def main(self, *, args: argparse.Namespace) -> int:
        """Do the verb's job; returns the exit status."""
        raise NotImplementedError
