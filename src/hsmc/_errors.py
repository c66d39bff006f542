"""The error a component raises for a bad parameter: it names the parameter, so the config
layer can name the whole field (``controller.phi``) without checking the value again."""

from __future__ import annotations

__all__ = ["ParameterError"]


class ParameterError(ValueError):
    """A parameter ``name`` of a component is invalid; ``problem`` says how."""

    def __init__(self, name: str, problem: str):
        self.name, self.problem = name, problem
        super().__init__(f"{name} {problem}")
