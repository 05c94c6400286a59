"""The tuner protocol and registry."""

from __future__ import annotations

import dataclasses
import difflib
import inspect
from collections.abc import Callable
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from tuning.controllers import Gains
from tuning.errors import ConfigError
from tuning.registry import Registry


@runtime_checkable
class Tuner(Protocol):
    """A tuning strategy: ``tune(problem, rng)`` returns the gains it recommends.

    A tuner scores candidates only through ``problem.evaluate`` (never simulates by itself,
    never starts processes), stops when ``problem.exhausted``, and draws all its randomness
    from ``rng``.
    """

    name: ClassVar[str]

    def tune(self, problem: Any, rng: np.random.Generator) -> Gains:
        """Search, and return the recommended gains."""
        ...


@dataclasses.dataclass(frozen=True)
class _FunctionTuner:
    """Adapter for a plugin given as a plain function ``tune(problem, rng) -> Gains``."""

    fn: Callable[..., Gains]
    name: str = "plugin"

    def tune(self, problem: Any, rng: np.random.Generator) -> Gains:
        """Call the function."""
        return self.fn(problem, rng)


def _wrap(name: str, obj: Any) -> Any:
    if inspect.isclass(obj) and callable(getattr(obj, "tune", None)):
        if not hasattr(obj, "name"):
            obj.name = name
        return obj
    if callable(obj) and not inspect.isclass(obj):
        return lambda **options: _FunctionTuner(obj, name, **options)
    raise ConfigError(
        f"tuner plugin {name!r} must be a class with a tune(problem, rng) method or a function"
    )


TUNERS: Registry[Any] = Registry("tuner", "tuning.tuners", _wrap)


def register_tuner(name: str) -> Callable[[type], type]:
    """Class decorator: register a tuner class under ``name`` (duplicate names are refused)."""

    def deco(cls: type) -> type:
        cls.name = name  # type: ignore[attr-defined]
        TUNERS.add(name, cls)
        return cls

    return deco


def make_tuner(name: str, options: dict[str, Any] | None = None) -> Any:
    """Instantiate the tuner ``name`` with ``options``; unknown options are a ConfigError."""
    factory = TUNERS.get(name)
    options = dict(options or {})
    if dataclasses.is_dataclass(factory):
        valid = [f.name for f in dataclasses.fields(factory) if f.init]
        for key in options:
            if key not in valid:
                near = difflib.get_close_matches(key, valid, n=1)
                hint = f"; did you mean {near[0]!r}?" if near else ""
                listing = ", ".join(valid) or "none"
                raise ConfigError(
                    f"tuner {name!r} has no option {key!r}{hint} (options: {listing})"
                )
    try:
        return factory(**options)
    except TypeError as exc:
        raise ConfigError(f"tuner {name!r}: bad options {options}: {exc}") from exc


def summary(factory: Any) -> str:
    """First line of a tuner's docstring."""
    doc = (getattr(factory, "__doc__", "") or "").strip().splitlines()
    return doc[0] if doc else ""
