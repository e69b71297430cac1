"""Subcommands of ``ceva-bench``."""
