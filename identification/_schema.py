"""The one schema layer of every JSON input: strict JSON, numbers, declarative keys and their checker.

Four inputs are JSON documents a person writes: the log sidecar (docs/log_format.md), the
experiment description (docs/experiments.md), the study file (docs/design.md) and the design
request (docs/experiment_design.md).  Each declares its keys as a table of :class:`Key` and has
them checked by one walker, :func:`check_keys`, which returns the document normalised (defaults
filled in, numbers as float, integers as int).  What differs between the inputs is only how they
word an error (each keeps the voice its users know, e.g. ``FILE: key 'drive.phase_rad': problem``
then ``Fix: ...``): a :class:`Style` turns the walker's findings into the input's own exception.

What a number is, is decided once here (:func:`number_problem`): a JSON int or float, not a bool,
finite as a float64 (a 400-digit integer overflows and is refused), within the key's range.

Only the standard library is used; nothing here imports another module of the package.
"""

from __future__ import annotations

import abc
import dataclasses
import difflib
import json
import math
import re
from collections.abc import Callable, Iterable, Mapping
from typing import Any

__all__ = [
    "is_number",
    "is_finite_number",
    "number_problem",
    "number_text",
    "nearest",
    "shown",
    "DuplicateKey",
    "no_duplicates",
    "strict_loads",
    "Key",
    "Style",
    "check_keys",
    "ABSENT",
    "Context",
    "NUMBER",
]


# --------------------------------------------------------------------------------------------------
# Numbers: the one definition
# --------------------------------------------------------------------------------------------------


def is_number(x) -> bool:
    """A JSON number: int or float, not bool (``True`` is an int in Python)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def is_finite_number(x) -> bool:
    """A JSON number that is a finite float64 (a 400-digit integer is not: it overflows float)."""
    if not is_number(x):
        return False
    try:
        return math.isfinite(x)
    except OverflowError:
        return False


def number_problem(
    x, *, least: float | None = None, least_open: bool = False, most: float | None = None, integer: bool = False
) -> str | None:
    """Why ``x`` is not an acceptable number, or None when it is.

    Returns ``"type"`` (not a JSON number, not finite, or, with ``integer``, not an int),
    ``"least"`` (below ``least``, or equal to it with ``least_open``) or ``"most"`` (above ``most``).
    Python compares an int with a float exactly, so a huge integer never overflows here.
    """
    if integer:
        if not (isinstance(x, int) and not isinstance(x, bool)):
            return "type"
    elif not is_finite_number(x):
        return "type"
    if least is not None and (x <= least if least_open else x < least):
        return "least"
    if most is not None and x > most:
        return "most"
    return None


# One plain decimal number, optionally signed, optionally with an exponent; spaces around allowed.
NUMBER = re.compile(r"\s*[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\s*")


def number_text(text: str) -> float | None:
    """A plain decimal number written as text (``0.0125``, ``-1.25e-2``) as a finite float, else None.

    No ``nan``, ``inf``, thousands separators or underscores (``float()`` takes some of them).
    """
    if NUMBER.fullmatch(text) is None:
        return None
    v = float(text)
    return v if math.isfinite(v) else None


# --------------------------------------------------------------------------------------------------
# Names and values in messages
# --------------------------------------------------------------------------------------------------


def nearest(name: str, choices: Iterable[str], *, cutoff: float = 0.5) -> str | None:
    """The allowed name closest to a misspelt one (difflib), trying case-insensitively second."""
    choices = list(choices)
    m = difflib.get_close_matches(name, choices, n=1, cutoff=cutoff)
    if not m:
        m = difflib.get_close_matches(name.lower(), [c.lower() for c in choices], n=1, cutoff=cutoff)
        if m:
            m = [c for c in choices if c.lower() == m[0]]
    return m[0] if m else None


def shown(v) -> str:
    """A JSON value for a message: scalars as written, containers by their JSON type."""
    if isinstance(v, dict):
        return "an object"
    if isinstance(v, list):
        return "an array"
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v)


# --------------------------------------------------------------------------------------------------
# Strict JSON
# --------------------------------------------------------------------------------------------------


class DuplicateKey(Exception):
    """A JSON object gives a key twice (``args[0]``: the key); json.loads would keep the last silently."""


def no_duplicates(pairs):
    """``object_pairs_hook`` for json.loads that raises :class:`DuplicateKey`."""
    seen = {}
    for k, v in pairs:
        if k in seen:
            raise DuplicateKey(k)
        seen[k] = v
    return seen


def _reject_constant(name):
    raise ValueError(f"{name} is not valid JSON (non-finite numbers are not allowed)")


def strict_loads(text: str, *, constants: bool = False):
    """``json.loads`` refusing a repeated key (:class:`DuplicateKey`) and, unless ``constants``, NaN/Infinity.

    Raises:
        DuplicateKey: a key given twice in one object.
        json.JSONDecodeError: a syntax error (with ``lineno`` and ``colno``).
        ValueError: a ``NaN``/``Infinity`` constant (not a ``JSONDecodeError``).
        RecursionError: nesting too deep to read.
    """
    if constants:
        return json.loads(text, object_pairs_hook=no_duplicates)
    return json.loads(text, object_pairs_hook=no_duplicates, parse_constant=_reject_constant)


# --------------------------------------------------------------------------------------------------
# Keys and their checker
# --------------------------------------------------------------------------------------------------


class _Absent:
    def __repr__(self):
        return "ABSENT"


ABSENT: Any = _Absent()
"""The default of a key that stays out of the normalised document when the input leaves it out."""

# JSON type -> (test, what the message says the value must be)
_TYPES: dict[str, tuple[Callable[[Any], bool], str]] = {
    "string": (lambda v: isinstance(v, str), "a string"),
    "bool": (lambda v: isinstance(v, bool), "true or false"),
    "integer": (lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer"),
    "number": (is_finite_number, "a finite number"),
    "object": (lambda v: isinstance(v, Mapping), "a JSON object"),
    "choice": (lambda v: True, ""),  # checked against Key.choices
    "any": (lambda v: True, "anything"),
}


@dataclasses.dataclass(frozen=True)
class Key:
    """One key of an input's schema: its JSON type, whether it is required, its range, unit and default.

    ``type``: "string", "bool", "integer", "number" (finite), "object", "choice" (one of
    ``choices``) or "any".  ``fix``: what to write instead (every error on the key quotes it);
    ``missing``: the fix when a required key is absent (default ``fix``).  ``positive``: a number
    or integer must be > 0, a string must not be empty; ``least`` (``least_open``: strictly) and
    ``most``: the range.  ``unit``: shown with the requirement ("a number > 0 (s)").  ``problem``:
    a template replacing the input's sentence for a wrong value ({name}, {value}, {want},
    {shown}).  An object may list its own ``keys`` (a nested schema; others are errors,
    ``unknown(key)`` may return a (problem suffix, fix) hint for one), or give one ``values`` Key
    for every entry, and with ``required_first`` have every required key's presence checked before
    any value, and with ``check_first`` have those keys checked before the others (the
    normalised object keeps the schema's order).  ``null``: what a JSON null means: "absent"
    (the default applies), "keep" (null is a value: it stays None) or "error" (the style's
    default: see :class:`Style`).
    ``default``: filled in when the key is absent (:data:`ABSENT`: left out).  ``parse(value,
    dotted, ctx)``: a parser replacing the type check (for shapes a type cannot say, such as
    "a number or steps"); ``after(value, dotted, ctx)``: a check of the parsed value against
    keys parsed before it (``ctx.out``).
    """

    type: str
    fix: str = ""
    required: bool = False
    positive: bool = False
    least: float | None = None
    least_open: bool = False
    most: float | None = None
    unit: str = ""
    choices: tuple = ()
    problem: str | None = None
    missing: str | None = None
    keys: Mapping[str, Key] | None = None
    values: Key | None = None
    unknown: Callable[[str], tuple[str, str] | None] | None = None
    null: str | None = None
    required_first: bool = False
    check_first: tuple[str, ...] = ()
    default: Any = ABSENT
    parse: Callable[[Any, str, Context], Any] | None = None
    after: Callable[[Any, str, Context], None] | None = None

    def __post_init__(self):
        if self.type not in _TYPES:
            raise ValueError(f"unknown schema key type {self.type!r}")
        if self.null not in (None, "absent", "keep", "error"):
            raise ValueError(f"unknown null rule {self.null!r}")

    def want(self) -> str:
        """What the value must be, as the sidecar's error message says it."""
        if self.type == "choice":
            opts = [repr(c) for c in self.choices]
            return " or ".join(opts) if len(opts) <= 2 else "one of " + ", ".join(opts)
        text = _TYPES[self.type][1]
        if self.positive:
            text = text.replace("a finite number", "a number") + " > 0"
        if self.least is not None:
            text = text.replace("a finite number", "a number") + f" {'>' if self.least_open else '>='} {self.least:g}"
        if self.most is not None:
            text += f" and <= {self.most:g}"
        return text + (f" ({self.unit})" if self.unit else "")

    def problem_of(self, v) -> str | None:
        """Why ``v`` is not a value of this key ("type", "least", "most", "choice"), or None."""
        if self.type == "choice":
            return None if any(v == c and type(v) is type(c) for c in self.choices) else "choice"
        if self.type in ("number", "integer"):
            integer = self.type == "integer"
            why = number_problem(v, integer=integer)
            if why is None and self.positive and v <= 0:
                why = "least"
            return why or number_problem(
                v, least=self.least, least_open=self.least_open, most=self.most, integer=integer
            )
        if not _TYPES[self.type][0](v):
            return "type"
        if self.type == "string" and self.positive and not v:
            return "least"
        return None

    def accepts(self, v) -> bool:
        """``v`` is a value of this key (type, range and choices; nested keys are not looked at)."""
        return self.problem_of(v) is None


class Style(abc.ABC):
    """How one input words the walker's findings; subclass and override ``error`` (and any sentence).

    ``extensions``: the prefix of the user's own top-level keys, always allowed (None: none).
    ``null``: what a JSON null means for a key that does not say (``Key.null``).
    ``all_unknown``: one error listing every unknown key of an object (else the first one).
    """

    extensions: str | None = "x_"
    null: str = "absent"

    @abc.abstractmethod
    def error(self, key: str | None, problem: str, fix: str) -> Exception:
        """The input's exception for a problem with ``key`` (a dotted name, or None: the document)."""

    def unknown(self, where: str, names: list[str], allowed: tuple[str, ...], key: Key | None) -> Exception:
        """Unknown ``names`` in the object at ``where`` ("" at the top; ``key``: its Key, None at the top)."""
        name = names[0]
        dotted = f"{where}.{name}" if where else name
        return self.error(dotted, f"unknown key; allowed: {', '.join(allowed)}", "rename or remove it")

    def missing(self, dotted: str, key: Key) -> Exception:
        """A required key is absent."""
        return self.error(dotted, "is missing", key.missing or key.fix)

    def wrong(self, dotted: str, key: Key, value, why: str) -> Exception:
        """A value of the wrong type or out of range (``why``: from ``Key.problem_of``)."""
        template = key.problem or "must be {want}, not {shown}"
        problem = template.format(name=dotted, value=value, want=key.want(), shown=shown(value))
        return self.error(dotted, problem, key.fix)


@dataclasses.dataclass
class Context:
    """What a ``Key.parse``/``Key.after`` hook sees: the input's style and the document parsed so far."""

    style: Style
    out: dict[str, Any]
    source: Any = None


def check_keys(doc: Mapping[str, Any], schema: Mapping[str, Key], style: Style, *, source=None) -> dict[str, Any]:
    """Check a document against a schema and return it normalised; the first problem raises ``style``'s error.

    Order: unknown top-level keys (``style.extensions``-prefixed keys are the user's own and always
    allowed), then each schema key in order: present if required, of its type and range, for an
    object its own keys, then its ``after`` check.  The result holds the schema's keys in schema
    order (defaults filled in, numbers as float, integers as int, objects normalised), then the
    extension keys as given.
    """
    ext = style.extensions
    unknown = [k for k in doc if k not in schema and not (ext and isinstance(k, str) and k.startswith(ext))]
    if unknown:
        raise style.unknown("", unknown, tuple(schema), None)
    ctx = Context(style, {}, source)
    _walk(doc, schema, "", ctx, ctx.out)
    for k, v in doc.items():
        if k not in schema:
            ctx.out[k] = v
    return ctx.out


def _walk(doc: Mapping, schema: Mapping[str, Key], where: str, ctx: Context, out: dict) -> None:
    for name, key in schema.items():
        dotted = f"{where}.{name}" if where else name
        v = _value(doc.get(name, ABSENT), dotted, key, ctx)
        if v is not ABSENT:
            out[name] = v


def _value(v: Any, dotted: str, key: Key, ctx: Context) -> Any:
    style = ctx.style
    if v is None:
        rule = key.null or style.null
        if rule == "keep":
            return None
        if rule == "absent":
            v = ABSENT
    if v is ABSENT:
        if key.required:
            raise style.missing(dotted, key)
        if key.default is ABSENT or key.default is None:
            return key.default
        v = key.default
    if key.parse is not None:
        v = key.parse(v, dotted, ctx)
    else:
        why = key.problem_of(v)
        if why is not None:
            raise style.wrong(dotted, key, v, why)
        checked: Any = v  # of the key's type now
        if key.type == "object":
            v = _object(checked, dotted, key, ctx)
        elif key.type == "number":
            v = float(checked)
    if key.after is not None:
        key.after(v, dotted, ctx)
    return v


def _object(v: Mapping, dotted: str, key: Key, ctx: Context) -> dict:
    if key.keys is not None:
        unknown = [k for k in v if k not in key.keys]
        if unknown:
            raise ctx.style.unknown(dotted, unknown, tuple(key.keys), key)
        if key.required_first:
            for sub, subkey in key.keys.items():
                if subkey.required and sub not in v:
                    raise ctx.style.missing(f"{dotted}.{sub}", subkey)
        out: dict[str, Any] = {}
        if key.check_first:
            _walk(v, {k: key.keys[k] for k in key.check_first}, dotted, ctx, out)
        _walk(v, {k: s for k, s in key.keys.items() if k not in key.check_first}, dotted, ctx, out)
        return {k: out[k] for k in key.keys if k in out}
    if key.values is not None:
        return {sub: _value(x, f"{dotted}.{sub}", key.values, ctx) for sub, x in v.items()}
    return dict(v)
