"""What every subcommand shares: the parser class, list arguments, exit codes."""

from __future__ import annotations

import argparse
import json
from typing import Any

from ..errors import InputError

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


def option_pair(text: str) -> tuple[str, Any]:
    """``NAME=VALUE``, the value read as JSON (a bare word stays a string)."""
    name, sep, raw = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return name.strip(), value


#: The three groups of options, with one flag each, in every command that takes them.
OPTION_FLAGS = (
    ("--hypotheses-option", "any HypothesesOptions field (repeatable), e.g. keep=32"),
    ("--tiqf-option", "any TIQFOptions field (repeatable), e.g. max_iterations=50"),
    (
        "--planner-option",
        "any PlannerOptions field, or a SamplerOptions one (repeatable; values in JSON), e.g. "
        "belief=tiqf, max_incidence_deg=60 or 'forbidden_directions=[[[0, 0, 1], 1.57]]'",
    ),
)


def add_option_flags(parser: argparse.ArgumentParser) -> None:
    """``--hypotheses-option``, ``--tiqf-option`` and ``--planner-option``, each ``NAME=VALUE``."""
    for flag, text in OPTION_FLAGS:
        parser.add_argument(
            flag, type=option_pair, action="append", default=[], metavar="NAME=VALUE", help=text
        )


def given_options(pairs: list[tuple[str, Any]], flag: str, **shorthands: Any) -> dict[str, Any]:
    """The ``NAME=VALUE`` pairs of ``flag`` as a dict, with the shorthand flags given (not ``None``).

    A name given twice, in two pairs or in a pair and its shorthand, is an error.
    """
    out: dict[str, Any] = {}
    for name, value in pairs:
        if name in out:
            raise InputError(f"{flag} {name} is given twice")
        out[name] = value
    for name, value in shorthands.items():
        if value is None:
            continue
        if name in out:
            raise InputError(f"{name} is given twice: by --{name.replace('_', '-')} and {flag} {name}=...")
        out[name] = value
    return out
