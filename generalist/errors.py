"""User errors: bad input a person can fix (a typo, a missing file, an out-of-range value).

The command line (generalist.cli) prints a `UserError` as one line, `generalist <cmd>: error: ...`,
and exits with status 2, the way argparse reports a bad flag; any other exception is a bug and keeps
its traceback. Each class also derives from the built-in exception a caller would expect
(`ValueError`, `KeyError`, ...), so `except ValueError` around library calls keeps working.
"""
from __future__ import annotations


class UserError(Exception):
    """Base of every error caused by the user's input rather than by a bug in generalist."""


class InvalidValueError(UserError, ValueError):
    """A value of the right kind but outside what is accepted (a range, a set of choices)."""


class InvalidTypeError(UserError, TypeError):
    """A value of the wrong type (text where a number belongs, 5.5 where an integer does)."""


class UnknownNameError(UserError, KeyError):
    """A name that is not one of the known ones (a task, a recipe key, a config field)."""

    def __str__(self) -> str:  # KeyError would print the message quoted, as if it were a key
        return str(self.args[0]) if self.args else ""


class MissingFileError(UserError, FileNotFoundError):
    """A file or directory the user named (or a command needs) does not exist."""


class ChangedRecipeError(UserError, ValueError):
    """Resuming a run with a recipe that differs from the one it was started with."""


class DiskFullError(UserError, OSError):
    """A write failed for lack of disk space (its staging files are removed first)."""


__all__ = ["ChangedRecipeError", "DiskFullError", "InvalidTypeError", "InvalidValueError", "MissingFileError",
           "UnknownNameError", "UserError"]
