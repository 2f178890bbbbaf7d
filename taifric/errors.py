"""Errors raised for bad input. One line, naming the parameter and its allowed range."""


class ParameterError(ValueError):
    """A parameter is outside its allowed range.

    The message always has the form ``<name>: <what is wrong> (allowed: <range>)`` so
    that the CLI can print it as one line and exit with status 2.
    """

    def __init__(self, name: str, problem: str, allowed: str = ""):
        self.name = name
        msg = f"{name}: {problem}"
        if allowed:
            msg += f" (allowed: {allowed})"
        super().__init__(msg)


def check_finite(name, value):
    import numpy as np

    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ParameterError(name, f"must be finite, got {value!r}", "finite real numbers")
    return value


def check_positive(name, value, allow_zero=False):
    import numpy as np

    check_finite(name, value)
    arr = np.asarray(value, dtype=float)
    if allow_zero:
        if np.any(arr < 0):
            raise ParameterError(name, f"must be >= 0, got {value!r}", "[0, inf)")
    elif np.any(arr <= 0):
        raise ParameterError(name, f"must be > 0, got {value!r}", "(0, inf)")
    return value


def check_range(name, value, lo, hi, lo_open=False, hi_open=False):
    import numpy as np

    check_finite(name, value)
    arr = np.asarray(value, dtype=float)
    bad = (arr <= lo if lo_open else arr < lo) | (arr >= hi if hi_open else arr > hi)
    if np.any(bad):
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise ParameterError(name, f"out of range, got {value!r}", f"{lb}{lo}, {hi}{rb}")
    return value
