"""Exceptions autorig raises on purpose.

The CLI turns any :class:`AutorigError` into one line on stderr and exit code 1;
anything else escaping is a bug.
"""
from __future__ import annotations


class AutorigError(Exception):
    """Base class for errors autorig reports to the user rather than crashing on."""


class InputError(AutorigError):
    """The user's input (file, option, configuration) cannot be used as given."""


class UsageError(Exception):
    """Options that cannot be used together or out of range: the command prints
    ``autorig CMD: error: ...`` and exits 2, as argparse does for its own checks."""

    exit_code = 2


def one_line(e: BaseException) -> str:
    """The message of ``e`` on one line (its type name when empty), as the CLI, the batch summary and
    the demo print it: a message spanning lines would break stderr's one-line-per-error rule."""
    return " ".join((str(e).strip() or type(e).__name__).split())
