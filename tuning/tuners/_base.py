"""The tuner protocol and registry."""

from __future__ import annotations

import dataclasses
import difflib
import inspect
import math
import re
import types
import typing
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

        def factory(**options: Any) -> _FunctionTuner:
            return _FunctionTuner(obj, name, **options)

        factory.__wrapped__ = obj  # type: ignore[attr-defined]  (tuning list reads its doc)
        return factory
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
    """Instantiate the tuner ``name`` with ``options``.

    For a dataclass tuner, an unknown option or a value of the wrong type (against the
    field's annotation) is a one-line ConfigError before the tuner sees it; the tuner's own
    ``__post_init__`` then checks ranges.
    """
    factory = TUNERS.get(name)
    options = dict(options or {})
    if dataclasses.is_dataclass(factory):
        valid = [f.name for f in dataclasses.fields(factory) if f.init]
        try:
            hints = typing.get_type_hints(factory)
        except Exception:  # noqa: BLE001  (a plugin's unresolvable annotation: no type check)
            hints = {}
        for key, value in options.items():
            if key not in valid:
                near = difflib.get_close_matches(key, valid, n=1)
                hint = f"; did you mean {near[0]!r}?" if near else ""
                listing = ", ".join(valid) or "none"
                raise ConfigError(
                    f"tuner {name!r} has no option {key!r}{hint} (options: {listing})"
                )
            if key in hints and not _fits(value, hints[key]):
                raise ConfigError(
                    f"{name}: option {key} must be {_describe(hints[key])} (got {value!r})"
                )
    try:
        return factory(**options)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ConfigError(f"tuner {name!r}: bad options {options}: {first}") from exc


def _fits(value: Any, ann: Any) -> bool:
    """Whether an option's value (as TOML gives it) fits a field annotation."""
    origin = typing.get_origin(ann)
    if origin in (typing.Union, types.UnionType):
        return any(_fits(value, a) for a in typing.get_args(ann))
    if origin is typing.Literal:
        return value in typing.get_args(ann)
    if origin is tuple:
        args = typing.get_args(ann)
        return (
            isinstance(value, list | tuple)
            and len(value) == len(args)
            and all(_fits(v, a) for v, a in zip(value, args, strict=True))
        )
    if ann is type(None):
        return value is None
    if ann is bool:
        return isinstance(value, bool)
    if ann is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if ann is float:
        return (
            isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
        )
    if ann is str:
        return isinstance(value, str)
    return True  # an annotation this check does not know: the tuner decides


def _describe(ann: Any) -> str:
    """An annotation in words, for messages: ``float | tuple[float, float]`` → a number or ..."""
    origin = typing.get_origin(ann)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(a) for a in typing.get_args(ann))
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(ann))
    if origin is tuple:
        return "[" + ", ".join(_describe(a) for a in typing.get_args(ann)) + "]"
    words = {
        type(None): "left out",
        bool: "true or false",
        int: "an integer",
        float: "a finite number",
        str: "a string",
    }
    return words.get(ann, getattr(ann, "__name__", str(ann)))


@dataclasses.dataclass(frozen=True)
class ParamDoc:
    """One entry of the numpydoc "Parameters" section of a docstring.

    Parameters
    ----------
    name : str
        The parameter's name.
    type : str
        Its type as the docstring spells it ("" when not given).
    description : str
        The first sentence of its description, markup stripped ("" when not given).
    """

    name: str
    type: str
    description: str


@dataclasses.dataclass(frozen=True)
class DocInfo:
    """What `parse_doc` reads from a docstring.

    Parameters
    ----------
    summary : str
        The summary paragraph on one line, markup stripped ("" without a docstring).
    params : dict of str to ParamDoc
        The "Parameters" section by name, in order (empty without one).
    """

    summary: str
    params: dict[str, ParamDoc]


# reST inline markup: a role (:func:`x`, :class:`text <target>`), a literal (``x``), an
# interpreted text (`x`), strong (**x**) or emphasis (*x*); one pass, so that a literal's
# content is never read as markup
_MARKUP = re.compile(
    r":[\w.:-]+:`(?P<role>[^`]*)`"
    r"|``(?P<literal>.+?)``"
    r"|`(?P<interpreted>[^`]+)`"
    r"|\*\*(?P<strong>\S(?:.*?\S)?)\*\*"
    r"|(?<![\w*])\*(?P<emphasis>[^\s*](?:[^*]*?[^\s*])?)\*(?![\w*])"
)
# what unbalanced markup leaves behind: a Sphinx role's prefix, a lone backtick
_LEFTOVER = re.compile(r"(?<!\S):(?:py:)?(?:func|meth|class|mod|attr|obj|data|exc|ref|doc|term):|`")
# a sentence ends at a full stop followed by a capital, a quote or a parenthesis, except after
# "e.g." and "i.e."
_SENTENCE_END = re.compile(r"""(?<!e\.g)(?<!i\.e)\.\s+(?=[A-Z"'(])""")
_SECTION_RULE = re.compile(r"^\s*-{3,}\s*$")


def _unmark(m: re.Match[str]) -> str:
    role = m.group("role")
    if role is None:
        return next(g for g in m.groups() if g is not None)
    target = re.fullmatch(r"(.*?)\s*<[^>]*>", role)  # :role:`text <target>` shows text
    if target and target.group(1):
        return target.group(1)
    return role.rsplit(".", 1)[-1] if role.startswith("~") else role


def strip_markup(text: str) -> str:
    """``text`` without reST inline markup: ````x```` → x, :func:`x` → x, `x` → x, *x* → x.

    Unbalanced markup (a broken docstring) loses its backticks and role prefixes.

    Parameters
    ----------
    text : str
        One line or paragraph of a docstring.

    Returns
    -------
    str
        The same words, without the markup characters.
    """
    return _LEFTOVER.sub("", _MARKUP.sub(_unmark, text))


def _raw_doc(obj: Any) -> str:
    """The docstring of ``obj``, or "" (also for the signature a dataclass makes up)."""
    try:
        doc = obj.__doc__
    except Exception:  # a property that raises: no docstring
        return ""
    if not isinstance(doc, str):
        return ""
    if inspect.isclass(obj) and dataclasses.is_dataclass(obj):
        name = getattr(obj, "__name__", "")
        if name and doc.startswith(name + "(") and "\n" not in doc.strip():
            return ""  # generated by @dataclass from the signature, not written by anyone
    return inspect.cleandoc(doc)


def _first_sentence(text: str) -> str:
    parts = _SENTENCE_END.split(text, maxsplit=1)
    return parts[0] + "." if len(parts) > 1 else parts[0]


def _parameters(lines: list[str]) -> dict[str, ParamDoc]:
    """The entries of a "Parameters" section's lines (the section's header excluded)."""
    body = [ln for ln in lines if ln.strip()]
    if not body:
        return {}
    base = min(len(ln) - len(ln.lstrip()) for ln in body)
    entries: list[tuple[str, list[str]]] = []
    for ln in lines:
        if not ln.strip():
            if entries:
                entries[-1][1].append("")
        elif len(ln) - len(ln.lstrip()) == base:
            entries.append((ln.strip(), []))
        elif entries:
            entries[-1][1].append(ln.strip())
    out: dict[str, ParamDoc] = {}
    for head, desc in entries:
        names, sep, type_ = head.partition(" : ")
        if not sep:
            names, type_ = head.rstrip(":"), ""
        paragraph = " ".join(desc[: desc.index("")] if "" in desc else desc)
        description = _first_sentence(strip_markup(paragraph).strip())
        for name in names.split(","):
            name = name.strip().lstrip("*")
            if name:
                out[name] = ParamDoc(name, strip_markup(type_.strip()), description)
    return out


def parse_doc(obj: Any) -> DocInfo:
    """The summary and "Parameters" section of the numpydoc docstring of ``obj``.

    Never raises: an object without a docstring, or with one that is not numpydoc, gives what
    can be read (an empty summary, no parameters). A function wrapped by another (its
    ``__wrapped__``) is read when the wrapper has no docstring of its own.

    Parameters
    ----------
    obj : object
        A class, function or any object with a ``__doc__``.

    Returns
    -------
    DocInfo
        Its summary and parameters, markup stripped.
    """
    doc = _raw_doc(obj)
    if not doc:
        wrapped = getattr(obj, "__wrapped__", None)
        doc = _raw_doc(wrapped) if wrapped is not None and wrapped is not obj else ""
    lines = doc.splitlines()
    headers = [
        i for i in range(len(lines) - 1) if lines[i].strip() and _SECTION_RULE.match(lines[i + 1])
    ]
    first = headers[0] if headers else len(lines)
    paragraph: list[str] = []
    for ln in lines[:first]:
        if not ln.strip():
            if paragraph:
                break
            continue
        paragraph.append(ln.strip())
    params: dict[str, ParamDoc] = {}
    for k, i in enumerate(headers):
        if lines[i].strip() == "Parameters":
            end = headers[k + 1] if k + 1 < len(headers) else len(lines)
            params = _parameters(lines[i + 2 : end])
            break
    return DocInfo(strip_markup(" ".join(paragraph)), params)


def summary(factory: Any) -> str:
    """The summary line of a tuner's (or any object's) docstring, markup stripped; "" if none."""
    return parse_doc(factory).summary
