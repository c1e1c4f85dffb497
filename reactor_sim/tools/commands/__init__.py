"""Subcommands of `reactor-sim` that are not a module of their own."""
