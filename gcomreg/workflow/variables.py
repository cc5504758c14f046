"""Variables: defaults, profiles, ``--set KEY=VALUE`` overrides and ``${...}`` interpolation.

Precedence (lowest first): the ``vars:`` defaults, the selected profile, then overrides
(``--set`` or a batch row). An override VALUE is parsed as YAML (``64`` → int, ``0.5`` →
float, ``true`` → bool, ``[a, b]`` → list) and then made to agree with the type of the
declared default: a string default keeps the text as written (``007`` stays ``"007"``), a
float default accepts an integer, a mismatch is an error.

Interpolation: ``${name}`` in any string. A string that is exactly one placeholder takes
the value with its type (``size: ${size}`` stays an int, ``matrix: {n: ${levels}}`` gets
the list); inside longer strings values are formatted (``true``/``false`` for booleans,
shortest round-trip text for numbers). ``$${`` writes a literal ``${``. Variables may use
other variables; cycles are errors.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import yaml

__all__ = [
    "Override",
    "ResolvedVariables",
    "Unresolved",
    "coerce_like",
    "format_scalar",
    "interpolate",
    "parse_override",
    "parse_yaml_value",
    "placeholders",
    "resolve_variables",
]

#: The longest text one interpolated string may become, and the most values one variable may
#: hold once the variables it uses are filled in (variables that each use the previous one
#: twice would otherwise double in size at every step: an expansion bomb).
MAX_TEXT = 1 << 20
MAX_VALUE_ITEMS = 100_000

_PLACEHOLDER = re.compile(r"\$\$\{|\$\{([^{}$]*)\}")


class Unresolved(ValueError):
    """A placeholder that cannot be filled in; the message says which and why."""


@dataclass(frozen=True)
class Override:
    """One ``KEY=VALUE`` override.

    ``value`` is VALUE parsed as YAML, ``text`` the VALUE as written, and ``origin`` where it
    came from for messages (``--set size``, ``subjects.csv:3: size``).
    """

    key: str
    value: Any
    text: str
    origin: str


def parse_yaml_value(text: str) -> Any:
    """VALUE parsed as YAML (``64`` → 64, ``[a, b]`` → list); unparsable text stays text."""
    try:
        return yaml.safe_load(text) if text.strip() else ""
    except yaml.YAMLError:
        return text


def parse_override(item: str) -> Override:
    """``"size=64"`` → ``Override("size", 64, "64", "--set size")``; ValueError without ``=``."""
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ValueError(f"{item!r}: expected KEY=VALUE")
    return Override(key=key, value=parse_yaml_value(text), text=text, origin=f"--set {key}")


def coerce_like(value: Any, default: Any, *, text: str | None = None) -> Any:
    """Make an override ``value`` agree with the type of the declared ``default``.

    ``text`` is the override as written, kept as is when the default is a string.
    Raises ``ValueError`` saying what was expected.
    """
    if default is None:
        return value
    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
        raise ValueError(f"expected true or false (the default is {format_scalar(default)})")
    if isinstance(default, int):
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ValueError(f"expected an integer (the default is {default})")
    if isinstance(default, float):
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        raise ValueError(f"expected a number (the default is {format_scalar(default)})")
    if isinstance(default, str):
        if text is not None:
            return text
        if isinstance(value, list | dict):
            raise ValueError(f"expected a single value (the default is {default!r})")
        return value if isinstance(value, str) else format_scalar(value)
    if isinstance(default, list):
        if isinstance(value, list):
            return value
        raise ValueError("expected a list such as [a, b] (the default is a list)")
    if isinstance(default, dict):
        if isinstance(value, dict):
            return value
        raise ValueError("expected a mapping such as {a: 1} (the default is a mapping)")
    return value


def format_scalar(value: Any) -> str:
    """Text of a scalar inside a longer string: ``true``, ``3``, ``0.5``, ``1e-06``, ``nf``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return value
    if value is None:
        raise Unresolved("is null and cannot be written into a string")
    raise Unresolved(
        f"is {'a list' if isinstance(value, list) else 'a mapping'}; only a string "
        "that is exactly one placeholder can take a list or mapping"
    )


Lookup = Callable[[str], Any]


def placeholders(text: str) -> list[str]:
    """The names of every ``${...}`` in ``text`` (escaped ``$${`` excluded)."""
    return [m.group(1).strip() for m in _PLACEHOLDER.finditer(text) if m.group(0) != "${" and m.group(1) is not None]


def _interpolate_str(text: str, lookup: Lookup) -> Any:
    matches = list(_PLACEHOLDER.finditer(text))
    if not matches:
        return text
    if len(matches) == 1 and matches[0].span() == (0, len(text)) and matches[0].group(1) is not None:
        return lookup(matches[0].group(1).strip())

    total = len(text)

    def repl(m: re.Match[str]) -> str:
        nonlocal total
        if m.group(1) is None:  # "$${" → literal "${"
            return "${"
        name = m.group(1).strip()
        try:
            piece = format_scalar(lookup(name))
        except Unresolved as exc:
            if str(exc).startswith("${"):
                raise
            raise Unresolved(f"${{{name}}} {exc}") from None
        total += len(piece)
        if total > MAX_TEXT:
            raise Unresolved(f"${{{name}}}: the text grows beyond {MAX_TEXT} characters")
        return piece

    return _PLACEHOLDER.sub(repl, text)


def interpolate(value: Any, lookup: Lookup) -> Any:
    """Fill in every placeholder in ``value`` (strings, lists and mappings, recursively).

    ``lookup(name)`` returns the value of ``name`` or raises :class:`Unresolved`.
    """
    if isinstance(value, str):
        return _interpolate_str(value, lookup)
    if isinstance(value, list):
        return [interpolate(v, lookup) for v in value]
    if isinstance(value, dict):
        return {k: interpolate(v, lookup) for k, v in value.items()}
    return value


@dataclass(frozen=True)
class ResolvedVariables:
    """Variable values with placeholders filled in; ``errors`` maps a variable to its problem."""

    values: dict[str, Any]
    errors: dict[str, str]


class _DependsOnFailed(Exception):
    """A variable used another variable that could not be resolved (reported there)."""


def _items(value: Any, memo: dict[int, int]) -> int:
    """How many values ``value`` holds, counting shared sub-lists once per use (memoised)."""
    if not isinstance(value, list | dict):
        return 1
    known = memo.get(id(value))
    if known is not None:
        return known
    children = value.values() if isinstance(value, dict) else value
    n = 1
    for c in children:
        n += _items(c, memo)
        if n > MAX_VALUE_ITEMS:
            break
    memo[id(value)] = n
    return n


def resolve_variables(raw: Mapping[str, Any], *, builtins: Mapping[str, Any]) -> ResolvedVariables:
    """Interpolate variables that use other variables (or built-ins), detecting cycles.

    An error is reported once, on the variable whose own value holds the bad placeholder;
    variables depending on it are left out of ``values`` without a second message.
    """
    done: dict[str, Any] = {}
    errors: dict[str, str] = {}
    active: list[str] = []

    def value_of(name: str) -> Any:
        if name in done:
            return done[name]
        if name in builtins:
            return builtins[name]
        if name in errors:
            raise _DependsOnFailed(name)
        if name not in raw:
            raise Unresolved(f"${{{name}}}: undefined variable")
        if name in active:
            cycle = " → ".join([*active[active.index(name) :], name])
            raise Unresolved(f"variables refer to each other in a cycle: {cycle}")
        active.append(name)
        try:
            v = interpolate(raw[name], value_of)
        except Unresolved as exc:
            errors[name] = str(exc)
            raise _DependsOnFailed(name) from None
        finally:
            active.pop()
        if _items(v, {}) > MAX_VALUE_ITEMS:
            errors[name] = f"expands to more than {MAX_VALUE_ITEMS} values (an expansion bomb?)"
            raise _DependsOnFailed(name)
        done[name] = v
        return v

    for key in raw:
        try:
            value_of(key)
        except _DependsOnFailed:
            pass
        except RecursionError:
            errors[key] = "variables use each other in a chain too long to follow"
            active.clear()
    return ResolvedVariables(values=done, errors=errors)
