"""The error a component raises for a bad parameter: it names the parameter, so the config
layer can name the whole field (``controller.phi``) without checking the value again; the
config layer's own error (:class:`ConfigError`, naming the dotted field), here so that the
builders below the config (``study.build``) raise it without importing the schema; and
:func:`whole_count`, the one check of a count argument (a segment's samples, plot rows)."""

from __future__ import annotations

import numpy as np

__all__ = ["ConfigError", "ParameterError", "whole_count"]


class ParameterError(ValueError):
    """A parameter ``name`` of a component is invalid; ``problem`` says how."""

    def __init__(self, name: str, problem: str):
        self.name, self.problem = name, problem
        super().__init__(f"{name} {problem}")


class ConfigError(ValueError):
    """A bad scenario: ``field`` is the dotted path of the offending key."""

    def __init__(self, field: str, problem: str, source: str | None = None):
        self.field, self.problem, self.source = field, problem, source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{field}: {problem}")


def whole_count(name: str, value, minimum: int = 1) -> int:
    """``value`` as an int if it is a whole number >= ``minimum`` (not a bool), else a
    ValueError naming ``name``."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    if not ok or not np.isfinite(value) or value != int(value) or value < minimum:
        raise ValueError(f"{name} must be a whole number >= {minimum} (got {value!r})")
    return int(value)
