"""Station files on disk: the safe YAML loader, and the plain dump of a configuration.

YAML is read with :class:`yaml.SafeLoader` only (through a subclass that also rejects
duplicate keys and any tag other than the plain YAML types), so a station file can never
construct Python objects or run code. The loader records the line of every key, so that
each problem names its line.
"""

from __future__ import annotations

import os
import re
from collections.abc import Hashable
from typing import Any

import yaml

from labgyro.core import StationConfigError
from labgyro.station._config._messages import parse
from labgyro.station._config._problems import FILE_KEY, Loc, format_loc
from labgyro.station._config._schema import StationConfig

__all__ = ["dump_station_config", "load_station_config"]

#: Largest station file read (a real one is a few kB).
MAX_STATION_BYTES = 1024 * 1024
#: Largest number of values a station file may expand to, aliases counted at every use.
MAX_EXPANDED_NODES = 50_000
#: Deepest nesting of mappings and lists.
MAX_DEPTH = 64

_CONTROL = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x9f\ufffe\uffff]")

_MERGE_TAG = "tag:yaml.org,2002:merge"
_NULL_TAG = "tag:yaml.org,2002:null"


class _YamlProblemError(Exception):
    """A problem found while walking the YAML node tree, at ``loc``."""

    def __init__(self, loc: Loc, reason: str) -> None:
        super().__init__(reason)
        self.loc = loc
        self.reason = reason


class _StationLoader(yaml.SafeLoader):
    """SafeLoader that rejects duplicate keys and non-standard tags, and records lines.

    Only the tags :class:`yaml.SafeLoader` can construct are accepted (plain scalars,
    lists, mappings, timestamps...); anything else, such as ``!!python/object``, is an
    error naming the key where it appears, before any construction.
    """

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self.lines: dict[Loc, int] = {}
        self._seen: set[int] = set()
        self._ancestors: list[int] = []

    def check_document(self, node: yaml.Node) -> None:
        """Walk the composed node tree: check its expanded size, tags and duplicate keys,
        record lines."""
        self._ancestors.clear()
        _check_expansion(node)
        self._check(node, ())

    def _check(self, node: yaml.Node, loc: Loc) -> None:
        if id(node) in self._ancestors:
            raise _YamlProblemError(
                loc,
                f"recursive alias (line {node.start_mark.line + 1}): an anchored value "
                "may not contain itself",
            )
        if id(node) in self._seen:  # alias to a node already checked
            return
        self._seen.add(id(node))
        self._ancestors.append(id(node))
        try:
            self._check_children(node, loc)
        finally:
            self._ancestors.pop()

    def _check_children(self, node: yaml.Node, loc: Loc) -> None:
        if node.tag not in self.yaml_constructors or node.tag is None:
            raise _YamlProblemError(
                loc,
                f"YAML tag {node.tag!r} is not allowed (line {node.start_mark.line + 1}); "
                "station files hold plain values, lists and mappings only",
            )
        if isinstance(node, yaml.MappingNode):
            self._check_mapping(node, loc)
        elif isinstance(node, yaml.SequenceNode):
            for index, item in enumerate(node.value):
                child = (*loc, index)
                self.lines.setdefault(child, item.start_mark.line + 1)
                self._check(item, child)

    def _check_mapping(self, node: yaml.MappingNode, loc: Loc) -> None:
        first_line: dict[object, int] = {}
        for key_node, value_node in node.value:
            if key_node.tag == _MERGE_TAG:
                self._check(value_node, loc)
                continue
            self._check(key_node, loc)
            line = key_node.start_mark.line + 1
            if isinstance(key_node, yaml.ScalarNode):
                key = self.construct_object(key_node)
                if isinstance(key, Hashable):
                    if key in first_line:
                        raise _YamlProblemError(
                            (*loc, str(key)),
                            f"duplicate key {key!r} at line {line} "
                            f"(first defined at line {first_line[key]})",
                        )
                    first_line[key] = line
                    child: Loc = (*loc, key if isinstance(key, str) else str(key))
                    self.lines.setdefault(child, line)
                    self._check(value_node, child)
                    continue
            self._check(value_node, loc)


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    return []


def _check_expansion(root: yaml.Node) -> None:
    """Refuse an alias bomb (a small file whose aliases expand to millions of values) and
    too deep a nesting, before anything is constructed; iterative, memoised per node."""
    sizes: dict[int, int] = {}
    stack: list[tuple[yaml.Node, int, bool]] = [(root, 1, False)]
    on_path: set[int] = set()
    while stack:
        node, depth, done = stack.pop()
        key = id(node)
        if done:
            on_path.discard(key)
            sizes[key] = 1 + sum(sizes.get(id(c), 1) for c in _children(node))
            if sizes[key] > MAX_EXPANDED_NODES:
                raise _YamlProblemError(
                    (),
                    f"the YAML expands to more than {MAX_EXPANDED_NODES} values (line "
                    f"{node.start_mark.line + 1}): aliases of aliases are not allowed this deep",
                )
            continue
        if key in sizes or key in on_path:
            continue  # memoised, or a recursive alias (refused by the tag walk)
        if depth > MAX_DEPTH:
            raise _YamlProblemError(
                (), f"YAML nested deeper than {MAX_DEPTH} levels (line {node.start_mark.line + 1})"
            )
        on_path.add(key)
        stack.append((node, depth, True))
        stack.extend((c, depth + 1, False) for c in _children(node))


def _check_characters(text: str, source: str) -> None:
    """Refuse control characters (NUL, ESC ...; tab and line breaks allowed), naming the line."""
    found = _CONTROL.search(text)
    if found is None:
        return
    line_no = text.count("\n", 0, found.start()) + 1
    col = found.start() - (text.rfind("\n", 0, found.start()) + 1) + 1
    raise StationConfigError(
        source,
        f"line {line_no}, column {col}",
        f"control character U+{ord(found.group()):04X} is not allowed in a station file",
    )


def _load_yaml(text: str, source: str) -> tuple[object, dict[Loc, int]]:
    """Parse a station file's text: the document and the line of each location."""
    loader = _StationLoader(text)
    try:
        node = loader.get_single_node()
        if node is None or (
            isinstance(node, yaml.ScalarNode) and node.tag == _NULL_TAG and not node.value
        ):
            raise StationConfigError(source, FILE_KEY, "file is empty (no YAML document)")
        loader.check_document(node)
        data = loader.construct_document(node)
        return data, loader.lines
    except _YamlProblemError as exc:
        raise StationConfigError(source, format_loc(exc.loc), exc.reason) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else FILE_KEY
        what = ": ".join(str(part) for part in (exc.context, exc.problem) if part)
        raise StationConfigError(source, where, f"invalid YAML: {what}") from None
    except yaml.YAMLError as exc:
        raise StationConfigError(source, FILE_KEY, f"invalid YAML: {exc}") from None
    except RecursionError:
        raise StationConfigError(source, FILE_KEY, "YAML nested too deeply") from None
    finally:
        loader.dispose()


def _read_text(source: str) -> str:
    """The file's text (UTF-8, BOM allowed); every failure is a StationConfigError."""
    if os.path.isdir(source):
        raise StationConfigError(source, FILE_KEY, "is a directory, not a station file")
    if os.path.exists(source) and not os.path.isfile(source):
        raise StationConfigError(source, FILE_KEY, "is not a regular file")
    try:
        with open(source, encoding="utf-8-sig") as stream:
            text = stream.read(MAX_STATION_BYTES + 1)
            if len(text) > MAX_STATION_BYTES:
                raise StationConfigError(
                    source,
                    FILE_KEY,
                    f"larger than {MAX_STATION_BYTES // 1024} KiB: not a station file",
                )
    except FileNotFoundError:
        raise StationConfigError(source, FILE_KEY, "no such file") from None
    except UnicodeDecodeError as exc:
        raise StationConfigError(source, FILE_KEY, f"not UTF-8 text ({exc.reason})") from None
    except OSError as exc:
        raise StationConfigError(source, FILE_KEY, f"cannot read: {exc.strerror}") from None
    if not text.strip():
        raise StationConfigError(source, FILE_KEY, "file is empty")
    _check_characters(text, source)
    return text


def load_station_config(path: str | os.PathLike[str]) -> StationConfig:
    """Read and validate a station file.

    Parameters
    ----------
    path : str or os.PathLike
        Path of the YAML station file.

    Returns
    -------
    StationConfig
        The validated, frozen configuration.

    Raises
    ------
    StationConfigError
        If the file is missing, unreadable, empty, not valid YAML, has duplicate keys or
        unsafe tags, or fails validation. The message names the file, the dotted key (or
        the line, for YAML syntax errors) and the reason; several problems are listed one
        per line.
    """
    source = os.fspath(path)
    data, lines = _load_yaml(_read_text(source), source)
    return parse(data, source, lines)


def dump_station_config(cfg: StationConfig) -> dict[str, Any]:
    """Plain, JSON-able snapshot of a configuration, defaults included.

    Parameters
    ----------
    cfg : StationConfig
        A validated configuration.

    Returns
    -------
    dict
        Nested dicts, lists, strings, numbers and None; ``parse_station_config`` of it
        gives back an equal configuration.
    """
    return cfg.model_dump(mode="json")
