"""Exceptions raised by ac2mpc.

Every error a user can cause with bad input is a :class:`ParameterError`, whose message
names the field, the value and the allowed range; the command line prints it on one line
and exits with status 2.
"""

from __future__ import annotations

import math


class ParameterError(ValueError):
    """A parameter, file or command is outside what the model accepts."""


class DivergenceError(RuntimeError):
    """The plant's integration produced a non-finite state.

    Raised instead of returning garbage; ``time_s`` is the simulated time at which the
    state was first found non-finite.
    """

    def __init__(self, message: str, time_s: float) -> None:
        super().__init__(message)
        self.time_s = time_s

    def __reduce__(self):
        # pickled with both arguments (an exception pickles its ``args`` only), so that one
        # raised in a pool's worker reaches the parent as itself and not as a TypeError
        return type(self), (str(self), self.time_s)


def check_range(
    name: str,
    value: object,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
    unit: str = "",
) -> float:
    """Return ``value`` as a float if it is finite and inside the interval, else raise.

    The interval is closed unless ``low_open``/``high_open``; ``None`` means unbounded.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{name} = {value!r} is not a number")
    x = float(value)
    lo = "-inf" if low is None else f"{low:g}"
    hi = "inf" if high is None else f"{high:g}"
    left = "(" if low_open or low is None else "["
    right = ")" if high_open or high is None else "]"
    interval = f"{left}{lo}, {hi}{right}"
    suffix = f" {unit}" if unit else ""
    bad = not math.isfinite(x)
    if low is not None and (x < low or (low_open and x == low)):
        bad = True
    if high is not None and (x > high or (high_open and x == high)):
        bad = True
    if bad:
        shown = f"{x:g}"
        if shown in (lo, hi) and float(shown) != x:  # outside by less than %g shows
            shown = repr(x)
        raise ParameterError(
            f"{name} = {shown}{suffix} is outside the allowed range {interval}{suffix}")
    return x


def check_seed(name: str, value: object) -> int:
    """Return ``value`` if it is an integer in [0, 2^31) (a random generator's seed), else
    raise naming ``name``: numpy refuses a negative seed with its own error and took 1.5 as
    1."""
    import numbers

    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not (
            0 <= int(value) < 2**31):
        raise ParameterError(f"{name} = {value!r} must be an integer in [0, 2^31)")
    return int(value)


def settings_differences(stored: dict, asked: dict,
                         labels: tuple[str, str] = ("in the folder", "asked"),
                         ) -> tuple[list[str], str]:
    """The settings whose value in a run folder (``stored``) is not the one asked for, by
    name, and a phrase that shows both values of each (long values shortened), each labelled
    by ``labels``: for the error that refuses to resume a folder with other settings (or to
    run a policy recorded with other settings than this version's)."""

    def shown(value: object) -> str:
        text = repr(value)
        return text if len(text) <= 40 else text[:37] + "..."

    names = sorted(k for k in set(stored) | set(asked) if stored.get(k) != asked.get(k))
    phrase = "; ".join(f"{k} = {shown(stored.get(k))} {labels[0]}, {shown(asked.get(k))} "
                       f"{labels[1]}" for k in names)
    return names, phrase
