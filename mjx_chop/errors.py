"""Errors raised for bad user input. The CLI prints them without a traceback and exits 2."""
from __future__ import annotations

from collections.abc import Iterable


class ConfigError(ValueError):
    """A value given by the user is not allowed; the message names it and what is allowed."""


def unknown(kind: str, value: object, allowed: Iterable[object]) -> ConfigError:
    """Error for a name that is not one of ``allowed``."""
    return ConfigError(f"unknown {kind} {value!r}; allowed: {', '.join(map(str, allowed))}")


def out_of_range(name: str, value: float, low: float, high: float, unit: str = "") -> ConfigError:
    """Error for a number outside ``[low, high]``."""
    u = f" {unit}" if unit else ""
    return ConfigError(f"{name}={value!r}{u} is out of range; allowed: [{low}, {high}]{u}")
