"""Subcommands of the ``rodforesight`` CLI, one module each (see :mod:`rodforesight.core.cli`)."""
