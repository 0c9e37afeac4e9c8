"""The JSON sidecar both log formats share: strict JSON, the schema check in the sidecar's voice, writing.

A sidecar is UTF-8 JSON (no repeated key, no NaN/Infinity), one object; each format declares its
keys as a table of :class:`~identification._schema.Key` and has them checked by
:func:`check_sidecar`, which runs the one schema walker (``_schema.check_keys``) and words every
problem as a :class:`LogError`: ``PATH: problem`` then ``Fix: ...``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .._schema import DuplicateKey, Key, Style, check_keys, nearest, shown, strict_loads
from ._logio import LogError, _decode, resolve

__all__ = ["parse_sidecar", "sidecar_format", "sidecar_text", "format_key", "check_sidecar"]


# --------------------------------------------------------------------------------------------------
# Sidecar: strict JSON
# --------------------------------------------------------------------------------------------------


def parse_sidecar(jpath: Path, data: bytes, template: str) -> dict:
    """The sidecar's JSON object; ``template``: the format's minimal sidecar, quoted in fixes.

    UTF-8 (a byte-order mark is tolerated), not empty, valid JSON without a repeated key or a
    NaN/Infinity, and an object; anything else raises :class:`LogError` (JSON syntax errors with
    the line and character column).
    """
    text = _decode(
        jpath,
        data,
        "the sidecar",
        "save the sidecar as UTF-8 JSON",
        f"write a JSON object into it, at least {template}",
        empty="the sidecar file is empty",
    )
    try:
        doc = strict_loads(text)
    except DuplicateKey as e:
        raise LogError(jpath, f"the sidecar gives the key {e.args[0]!r} twice", "keep one of the two entries") from None
    except json.JSONDecodeError as e:
        raise LogError(
            jpath,
            f"the sidecar is not valid JSON: {e.msg}",
            "correct the JSON syntax there (keys and strings in double quotes, no trailing commas, no comments)",
            line=e.lineno,
            column=e.colno,
        ) from None
    except ValueError as e:  # NaN / Infinity constants
        raise LogError(
            jpath, f"the sidecar is not valid JSON: {e}", "write finite numbers only (or strings for notes)"
        ) from None
    except RecursionError:
        raise LogError(
            jpath,
            "the sidecar nests objects or arrays too deeply to read",
            f"write a flat JSON object, at least {template}",
        ) from None
    if not isinstance(doc, dict):
        raise LogError(
            jpath,
            f"the sidecar must be a JSON object, not a {type(doc).__name__}",
            f"wrap the settings in {{...}}, at least {template}",
        )
    return doc


def sidecar_format(path) -> str | None:
    """The ``format`` a log's sidecar declares; None when it cannot be read or declares none (never raises).

    Used to pick a log's loader; the loader then reports any problem with the sidecar in full.
    """
    try:
        _, jpath = resolve(path)
        with open(jpath, "rb") as fh:
            doc = json.loads(fh.read().decode("utf-8-sig"))
    except (OSError, ValueError, RecursionError):
        return None
    value = doc.get("format") if isinstance(doc, dict) else None
    return value if isinstance(value, str) else None


def sidecar_text(doc: Mapping[str, Any], cpath: Path) -> str:
    """The sidecar as written: 2-space indented JSON and a final newline; NumPy values become numbers."""
    try:
        return json.dumps(doc, indent=2, allow_nan=False, default=_json_default) + "\n"
    except (TypeError, ValueError) as e:
        raise ValueError(f"the sidecar for {cpath} cannot be written as JSON: {e}") from None


def _json_default(o):
    if hasattr(o, "tolist"):
        return o.tolist()
    if hasattr(o, "__array__"):
        return np.asarray(o).tolist()
    if isinstance(o, (set, frozenset)):
        return sorted(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


# --------------------------------------------------------------------------------------------------
# Sidecar: the declarative schema and its one checker
# --------------------------------------------------------------------------------------------------


class _SidecarStyle(Style):
    """The sidecar's voice: ``PATH: problem`` then ``Fix: ...`` (a :class:`LogError`)."""

    def __init__(self, jpath: Path):
        self.jpath = jpath

    def error(self, key, problem, fix):
        return LogError(self.jpath, problem, fix)

    def unknown(self, where, names, allowed, key):
        if not where:  # all of them at once, each with the nearest allowed name
            hints = []
            for k in names:
                near = nearest(k, allowed)
                hints.append(f"{k!r}" + (f" (did you mean {near!r}?)" if near else ""))
            return LogError(
                self.jpath,
                f"unknown sidecar key{'s' if len(names) > 1 else ''} {', '.join(hints)}; "
                f"allowed keys: {', '.join(allowed)}, and any key starting with 'x_'",
                "rename the key to an allowed one, or prefix your own keys with 'x_' (for example 'x_operator')",
            )
        k = names[0]
        text = f"{where} has an unknown key {k!r}; allowed: {', '.join(allowed)}"
        hint = key.unknown(k) if key is not None and key.unknown else None
        if hint:
            return LogError(self.jpath, text + hint[0], hint[1])
        near = nearest(k, allowed)
        if near:
            return LogError(self.jpath, text + f" (did you mean {near!r}?)", f"rename it to {near!r}")
        return LogError(self.jpath, text, "remove it or use one of the allowed names")

    def missing(self, dotted, key):
        return LogError(self.jpath, f"the sidecar has no {dotted!r} key (required)", key.fix)

    def wrong(self, dotted, key, value, why):
        template = key.problem or "{name} must be {want}, not {shown}"
        return LogError(
            self.jpath, template.format(name=dotted, value=value, want=key.want(), shown=shown(value)), key.fix
        )


def format_key(name: str, fix: str) -> Key:
    """The required ``format`` key of a format whose format string is ``name``."""
    return Key(
        "choice",
        fix,
        required=True,
        choices=(name,),
        problem="the sidecar's format is {value!r}; this loader reads {want} only",
    )


def check_sidecar(jpath: Path, doc: Mapping[str, Any], schema: Mapping[str, Key]) -> None:
    """Check a sidecar against its format's schema; the first problem raises :class:`LogError`.

    Order: unknown top-level keys (all of them, with the nearest allowed name; ``x_``-prefixed keys
    are the user's own and always allowed), then each schema key in order: present if required,
    of its type and range, and, for an object, its own keys.  null means the same as an absent key.
    """
    check_keys(doc, schema, _SidecarStyle(jpath))
