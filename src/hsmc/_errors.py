"""The error a component raises for a bad parameter: it names the parameter, so the config
layer can name the whole field (``controller.phi``) without checking the value again; and
:func:`whole_count`, the one check of a count argument (a segment's samples, plot rows)."""

from __future__ import annotations

import numpy as np

__all__ = ["ParameterError", "whole_count"]


class ParameterError(ValueError):
    """A parameter ``name`` of a component is invalid; ``problem`` says how."""

    def __init__(self, name: str, problem: str):
        self.name, self.problem = name, problem
        super().__init__(f"{name} {problem}")


def whole_count(name: str, value, minimum: int = 1) -> int:
    """``value`` as an int if it is a whole number >= ``minimum`` (not a bool), else a
    ValueError naming ``name``."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    if not ok or not np.isfinite(value) or value != int(value) or value < minimum:
        raise ValueError(f"{name} must be a whole number >= {minimum} (got {value!r})")
    return int(value)
