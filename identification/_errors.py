"""The fitter's error type (the log readers have theirs in the log I/O core)."""


class FitSpecError(ValueError):
    """A fit specification (free/fixed names, bounds, options, start values, a checkpoint) cannot be
    used; the message says how to fix it."""
