"""The one YAML reader and writer of formtrack: YAML 1.2 numbers, bounded, one-line errors.

PyYAML follows YAML 1.1, where ``5e-3`` and ``1e9`` are strings and ``017`` is octal. Every
YAML formtrack reads (scenarios, presets, calibration files) goes through :func:`load_yaml`,
which resolves plain scalars by the YAML 1.2 core schema:

* null: ``null``, ``Null``, ``NULL``, ``~`` and the empty value;
* booleans: ``true``, ``True``, ``TRUE``, ``false``, ``False``, ``FALSE`` (``yes``, ``on``
  and the like are strings, as in YAML 1.2);
* integers: ``[-+]?[0-9]+`` (decimal, also ``017``), ``0o17`` (octal), ``0x1F`` (hex);
  at most :data:`MAX_INT_DIGITS` digits;
* floats: ``1e9``, ``5e-3``, ``.5``, ``-1E+3``, ``2.``, ``.inf``, ``-.inf``, ``.nan`` (the
  non-finite ones are read, and refused by scenario validation wherever a number must be
  finite); a literal beyond the range of a double (``1e999``) is refused here;
* everything else is a string, in particular ``1_000`` (YAML 1.2 has no digit separators)
  and dates.

The reader also refuses keys that are not plain values (``? [a, b]``), duplicate keys,
nesting deeper than :data:`MAX_DEPTH`, more than :data:`MAX_NODES` values once aliases are
expanded (a "billion laughs" file) and recursive aliases. :func:`dump_yaml` quotes every
string that either YAML version would read as something else, so ``load_yaml(dump_yaml(x))
== x`` for the plain data formtrack writes.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Any

import yaml
from yaml.composer import ComposerError
from yaml.constructor import ConstructorError
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from formtrack.errors import FormtrackError, ScenarioError

#: Deepest nesting of lists and mappings a YAML file may have (a scenario needs 4).
MAX_DEPTH = 64
#: Most values (scalars, lists, mappings) a YAML file may hold with aliases expanded.
MAX_NODES = 4_000_000
#: Most digits of an integer literal: more than any double holds (1.8e308 has 309).
MAX_INT_DIGITS = 309

_INT = "tag:yaml.org,2002:int"
_FLOAT = "tag:yaml.org,2002:float"
_NULL = "tag:yaml.org,2002:null"
_BOOL = "tag:yaml.org,2002:bool"

# The YAML 1.2 core schema (https://yaml.org/spec/1.2.2/#1032-tag-resolution), with the
# first characters each pattern can start with (PyYAML looks resolvers up by it).
_CORE_RESOLVERS: tuple[tuple[str, re.Pattern[str], str], ...] = (
    (_NULL, re.compile(r"^(?:~|null|Null|NULL|)$"), "~nN"),
    (_BOOL, re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), "tTfF"),
    (_INT, re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$"), "-+0123456789"),
    (
        _FLOAT,
        re.compile(
            r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
            r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"
        ),
        "-+.0123456789",
    ),
)


def _one_line(text: str) -> str:
    return text.replace("\r", "\\r").replace("\n", "\\n")


class Yaml12Loader(yaml.SafeLoader):
    """``yaml.SafeLoader`` with YAML 1.2 core-schema scalars and bounded input (see the module)."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Node | None, index: Any) -> Node | None:
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                mark = self.peek_event().start_mark  # type: ignore[no-untyped-call]
                raise ComposerError(None, None, f"nesting deeper than {MAX_DEPTH} levels", mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def get_single_node(self) -> Node | None:
        node = super().get_single_node()
        if node is not None:
            _expanded_size(node, {}, set())
        return node


class Yaml12Dumper(yaml.SafeDumper):
    """``yaml.SafeDumper`` that also quotes strings YAML 1.2 would read as numbers (``1e9``)."""


# Replace the YAML 1.1 resolvers of the loader by the core schema's; keep the merge key `<<`.
Yaml12Loader.yaml_implicit_resolvers = {
    first: [(tag, rx) for tag, rx in resolvers if tag == "tag:yaml.org,2002:merge"]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
for _tag, _rx, _first in _CORE_RESOLVERS:
    Yaml12Loader.add_implicit_resolver(_tag, _rx, list(_first))
    Yaml12Dumper.add_implicit_resolver(_tag, _rx, list(_first))
# The empty plain scalar has no first character; PyYAML looks it up under "".
Yaml12Loader.yaml_implicit_resolvers.setdefault("", []).insert(0, (_NULL, _CORE_RESOLVERS[0][1]))


def _expanded_size(node: Node, memo: dict[int, int], active: set[int]) -> int:
    """Values under ``node`` with aliases expanded; refuse recursion and more than MAX_NODES."""
    key = id(node)
    if key in memo:
        return memo[key]
    if key in active:
        raise ComposerError(None, None, "an alias refers to its own anchor", node.start_mark)
    active.add(key)
    size = 1
    if isinstance(node, SequenceNode):
        size += sum(_expanded_size(child, memo, active) for child in node.value)
    elif isinstance(node, MappingNode):
        for k, v in node.value:
            size += _expanded_size(k, memo, active) + _expanded_size(v, memo, active)
    active.discard(key)
    if size > MAX_NODES:
        raise ComposerError(
            None, None, f"more than {MAX_NODES} values once aliases are expanded", node.start_mark
        )
    memo[key] = size
    return size


def _construct_int(loader: yaml.SafeLoader, node: ScalarNode) -> int:
    text = str(loader.construct_scalar(node))
    digits = text.lstrip("+-")
    if len(digits) > MAX_INT_DIGITS:
        raise ConstructorError(
            None,
            None,
            f"an integer of {len(digits)} digits is too long (most {MAX_INT_DIGITS})",
            node.start_mark,
        )
    if digits.startswith("0o"):
        return int(digits[2:], 8)
    if digits.startswith("0x"):
        return int(digits[2:], 16)
    return int(text, 10)


def _construct_float(loader: yaml.SafeLoader, node: ScalarNode) -> float:
    text = str(loader.construct_scalar(node))
    lower = text.lower()
    if lower.endswith(".inf"):
        return -math.inf if lower.startswith("-") else math.inf
    if lower == ".nan":
        return math.nan
    value = float(text)
    if math.isinf(value):
        raise ConstructorError(
            None, None, f"{text[:40]} is beyond the range of a double (1.8e308)", node.start_mark
        )
    return value


def _construct_mapping(loader: yaml.SafeLoader, node: MappingNode, deep: bool = False) -> Any:
    seen: set[Any] = set()
    for key_node, _ in node.value:
        if not isinstance(key_node, ScalarNode):
            kind = "a list" if isinstance(key_node, SequenceNode) else "a mapping"
            raise ConstructorError(
                None, None, f"a key must be a plain value, got {kind}", key_node.start_mark
            )
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise ConstructorError(None, None, f"duplicate key {key!r}", key_node.start_mark)
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


Yaml12Loader.add_constructor(_INT, _construct_int)
Yaml12Loader.add_constructor(_FLOAT, _construct_float)
Yaml12Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def load_yaml(text: str, label: str, error: type[FormtrackError] = ScenarioError) -> Any:
    """Parse ``text`` (YAML 1.2 numbers, bounded; see the module) into plain data.

    Parameters
    ----------
    text : the file's contents
    label : what to call the file in a message (its path or preset name)
    error : the exception to raise

    Raises
    ------
    error
        One line: ``label: invalid YAML at line L, column C: <problem>``.
    """
    try:
        return yaml.load(text, Loader=Yaml12Loader)  # a SafeLoader subclass
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = _one_line(str(exc.problem))
        raise error(f"{_one_line(label)}: invalid YAML{where}: {problem}") from None
    except yaml.YAMLError as exc:
        raise error(f"{_one_line(label)}: invalid YAML: {_one_line(str(exc))}") from None
    except RecursionError:  # a last resort; MAX_DEPTH keeps the composer far from the limit
        raise error(f"{_one_line(label)}: invalid YAML: nested too deeply") from None


def dump_yaml(data: Mapping[str, Any] | list[Any], **options: Any) -> str:
    """``yaml.safe_dump`` that :func:`load_yaml` reads back as ``data`` (same options)."""
    return str(yaml.dump(data, Dumper=Yaml12Dumper, **options))
