"""What every subcommand shares: the parser class, list arguments, exit codes."""

from __future__ import annotations

import argparse
from typing import Any

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_FAILED_EPISODES",
    "EXIT_INTERRUPTED",
    "EXIT_NO_FIT",
    "EXIT_OK",
    "Parser",
    "comma_names",
    "load_model",
    "positive_counts",
]

#: The command did what it was asked.
EXIT_OK = 0
#: A sweep ran, but some episodes failed (recorded with their reasons).
EXIT_FAILED_EPISODES = 1
#: Bad input: a one-line message says what.
EXIT_BAD_INPUT = 2
#: ``estimate`` / ``next-touch``: the answer is printed, but the touches fail the test of fit.
EXIT_NO_FIT = 3
#: Interrupted (Ctrl-C).
EXIT_INTERRUPTED = 130


class Parser(argparse.ArgumentParser):
    """argparse with the package's exit code 2 and a one-line message."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def positive_counts(text: str) -> list[int]:
    """``"100,1000"``: comma-separated positive integers."""
    try:
        values = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"expected positive integers, got {text!r}")
    return values


def comma_names(text: str) -> tuple[str, ...]:
    """``"kl,dopt"``: a non-empty comma-separated list of names."""
    names = tuple(part.strip() for part in text.split(",") if part.strip())
    if not names:
        raise argparse.ArgumentTypeError("expected a comma-separated list")
    return names


def load_model(name_or_path: str, scale_to: float | None) -> Any:
    """The object model of a name or mesh path (imported on use: ``--help`` stays fast)."""
    from ..objects.model import ObjectModel

    return ObjectModel.load(name_or_path, scale_to=scale_to)
