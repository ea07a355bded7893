"""Value checks shared by PDiTConfig fields, recipe keys and command-line counts.

A check takes a value and returns None when it is acceptable, else a phrase saying what was
expected ("an integer >= 1"), so every caller words its error the same way: `<where> must be
<expected>, got <value>`. Booleans are never numbers here: `steps: true` is a mistake, not 1.
"""
from __future__ import annotations

import argparse
import difflib
import math
from collections.abc import Callable, Mapping
from numbers import Integral, Real
from typing import Any

import numpy as np

from .errors import InvalidTypeError, InvalidValueError, UserError

Check = Callable[[Any], "str | None"]

#: Expectations about the type alone (InvalidTypeError); every other one is about the value.
TYPE_ONLY = ("an integer", "a number", "true or false", "text", "a list", "a mapping")


def _is_int(value: Any) -> bool:
    return isinstance(value, Integral) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, Real) and not isinstance(value, bool)


def integer(minimum: int | None = None) -> Check:
    """An integer, at least `minimum` when given."""
    def check(value: Any) -> str | None:
        if not _is_int(value):
            return "an integer"
        return None if minimum is None or value >= minimum else f"an integer >= {minimum}"
    return check


def number(low: float | None = None, high: float | None = None, low_open: bool = False,
           high_open: bool = False) -> Check:
    """A finite number in the interval given by `low` / `high` (closed unless `*_open`)."""
    def check(value: Any) -> str | None:
        if not _is_number(value):
            return "a number"
        ok = math.isfinite(value) and (low is None or (value > low if low_open else value >= low)) and (
            high is None or (value < high if high_open else value <= high))
        if ok:
            return None
        bounds = (f"{'(' if low_open else '['}{'-inf' if low is None else low}, "
                  f"{'inf' if high is None else high}{')' if high_open or high is None else ']'}")
        return f"a finite number in {bounds}"
    return check


def boolean(value: Any) -> str | None:
    return None if isinstance(value, bool) else "true or false"


def text(value: Any) -> str | None:
    return None if isinstance(value, str) else "text"


def one_of(allowed: tuple[str, ...]) -> Check:
    return lambda value: None if isinstance(value, str) and value in allowed else f"one of {list(allowed)}"


def optional(check: Check) -> Check:
    """None (the default: "not given"), or what `check` accepts."""
    return lambda value: None if value is None else check(value)


def mapping_of(values: Check) -> Check:
    """A mapping from text keys to values `values` accepts."""
    def check(value: Any) -> str | None:
        if not isinstance(value, Mapping) or not all(isinstance(k, str) for k in value):
            return "a mapping"
        bad = [values(v) for v in value.values() if values(v) is not None]
        return None if not bad else f"a mapping whose values are each {bad[0]}"
    return check


def did_you_mean(name: str, known: Any) -> str:
    """`; did you mean 'n_layers'?` for the known name closest to a misspelt one (else "")."""
    close = difflib.get_close_matches(name, list(known), n=1)
    return f"; did you mean {close[0]!r}?" if close else ""


def require(value: Any, check: Check, where: str) -> None:
    """Raise InvalidTypeError / InvalidValueError `<where> must be <expected>, got <value>`."""
    expected = check(value)
    if expected is not None:
        error = InvalidTypeError if expected in TYPE_ONLY else InvalidValueError
        raise error(f"{where} must be {expected}, got {value!r}")


def argument(parse: Callable[[str], Any]) -> Callable[[str], Any]:
    """An argparse `type=` from a parser that raises UserError: argparse then reports the message
    itself (`prog: error: argument --flag: <message>`, status 2) at parsing, before any work."""
    def convert(raw: str) -> Any:
        try:
            return parse(raw)
        except UserError as error:
            raise argparse.ArgumentTypeError(str(error)) from None
    convert.__name__ = parse.__name__
    return convert


def count(minimum: int) -> Callable[[str], int]:
    """An argparse `type=` for an integer flag of at least `minimum` (episodes, steps, envs)."""
    def parse(raw: str) -> int:
        try:
            value = int(raw)
        except ValueError:
            raise InvalidTypeError(f"must be an integer, got {raw!r}") from None
        if value < minimum:
            raise InvalidValueError(f"must be an integer >= {minimum}, got {value}")
        return value
    return argument(parse)


def finite_rewards(rewards: Any) -> np.ndarray:
    """`rewards` as float32, refused (InvalidValueError) when one is NaN or infinite: subtracted
    from a return-to-go, one such value would poison every later action of the episode."""
    values = np.asarray(rewards, dtype=np.float32)
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        raise InvalidValueError(f"rewards must be finite, got {values.flat[bad[0]]} for environment {int(bad[0])} "
                                "(it would be subtracted from the return-to-go)")
    return values
