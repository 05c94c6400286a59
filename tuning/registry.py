"""A tiny registry of named plugins (objectives, tuners) that refuses duplicate names.

A name resolves, in order, to a registered plugin (built-in, or registered by a decorator in
the user's own script), to an entry point of the registry's group in an installed package,
or, when it contains a colon, to ``"module:attribute"`` imported on the spot (the current
directory is importable, so a script next to the config works).
"""

from __future__ import annotations

import difflib
import importlib
import os
import sys
import warnings
from collections.abc import Callable, Iterator
from importlib.metadata import entry_points
from typing import Any, Generic, TypeVar

from tuning.errors import ConfigError

T = TypeVar("T")


class Registry(Generic[T]):
    """Named plugins of one kind.

    Parameters
    ----------
    kind : str
        ``"objective"`` or ``"tuner"``, for messages.
    group : str
        Entry-point group scanned for installed plugins, e.g. ``"tuning.objectives"``.
    wrap : callable
        Turns what a ``"module:attribute"`` string or an entry point names into a ``T``.
    """

    def __init__(self, kind: str, group: str, wrap: Callable[[str, Any], T]) -> None:
        self.kind = kind
        self.group = group
        self.wrap = wrap
        self._items: dict[str, T] = {}
        self._entry_points_loaded = False

    def add(self, name: str, item: T) -> T:
        """Register ``item`` as ``name``; a second registration of a name is an error."""
        if name in self._items:
            raise ConfigError(f"{self.kind} {name!r} is registered twice; pick another name")
        self._items[name] = item
        return item

    def _load_entry_points(self) -> None:
        if self._entry_points_loaded:
            return
        self._entry_points_loaded = True
        for ep in entry_points(group=self.group):
            if ep.name in self._items:
                continue
            try:
                self._items[ep.name] = self.wrap(ep.name, ep.load())
            except Exception as exc:  # a broken plugin must not take the tool down
                warnings.warn(
                    f"{self.kind} plugin {ep.name!r} ({ep.value}) failed to load: "
                    f"{type(exc).__name__}: {exc}",
                    stacklevel=2,
                )

    def names(self) -> list[str]:
        """All registered names (built-ins first, then entry points)."""
        self._load_entry_points()
        return list(self._items)

    def __iter__(self) -> Iterator[tuple[str, T]]:
        self._load_entry_points()
        return iter(list(self._items.items()))

    def get(self, name: str) -> T:
        """The plugin called ``name``, or imported from ``"module:attribute"``."""
        if name in self._items:
            return self._items[name]
        if ":" in name:
            return self.wrap(name, import_string(name, self.kind))
        self._load_entry_points()
        if name in self._items:
            return self._items[name]
        names = list(self._items)
        near = difflib.get_close_matches(name, names, n=1, cutoff=0.5)
        hint = f"did you mean {near[0]!r}? " if near else ""
        raise ConfigError(
            f"unknown {self.kind} {name!r}; {hint}available: {', '.join(names)} "
            f"(or 'module:function')"
        )


def import_string(path: str, kind: str) -> Any:
    """Import ``"module:attribute"``; a ConfigError naming the plugin when that fails."""
    module_name, _, attr = path.partition(":")
    if not module_name or not attr:
        raise ConfigError(f"{kind} plugin {path!r} must be 'module:function'")
    if os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:
        raise ConfigError(
            f"{kind} plugin {path!r} failed to import: {type(exc).__name__}: {exc}"
        ) from exc
    try:
        obj = module
        for part in attr.split("."):
            obj = getattr(obj, part)
    except AttributeError as exc:
        raise ConfigError(
            f"{kind} plugin {path!r}: module {module_name!r} has no {attr!r}"
        ) from exc
    return obj
