"""Exceptions shared by the pure cores."""

from __future__ import annotations

__all__ = ["ParameterError"]


class ParameterError(ValueError):
    """A physical or configuration parameter is outside its allowed range.

    Parameters
    ----------
    name : str
        The parameter's name, as the user wrote it (``mass_kg``, ``thrust.a``...).
    value : object
        The offending value.
    allowed : str
        A human-readable statement of the allowed range.
    """

    def __init__(self, name: str, value: object, allowed: str) -> None:
        self.name = name
        self.value = value
        self.allowed = allowed
        super().__init__(f"{name} = {value!r} is invalid: allowed {allowed}")

    def __reduce__(self):
        # Rebuilt from its three parts, so that it survives pickling (the design process's answer).
        return type(self), (self.name, self.value, self.allowed)
