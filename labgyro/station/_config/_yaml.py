"""Station files on disk: the safe YAML loader, and the plain dump of a configuration.

YAML is read with :class:`yaml.SafeLoader` only (through a subclass that also rejects
duplicate keys and any tag other than the plain YAML types), so a station file can never
construct Python objects or run code. The loader records the line of every key, so that
each problem names its line.
"""

from __future__ import annotations

import os
from collections.abc import Hashable
from typing import Any

import yaml

from labgyro.core import StationConfigError
from labgyro.station._config._messages import parse
from labgyro.station._config._problems import FILE_KEY, Loc, format_loc
from labgyro.station._config._schema import StationConfig

__all__ = ["dump_station_config", "load_station_config"]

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
        """Walk the composed node tree: check tags and duplicate keys, record lines."""
        self._ancestors.clear()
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
    try:
        with open(source, encoding="utf-8-sig") as stream:
            text = stream.read()
    except FileNotFoundError:
        raise StationConfigError(source, FILE_KEY, "no such file") from None
    except UnicodeDecodeError as exc:
        raise StationConfigError(source, FILE_KEY, f"not UTF-8 text ({exc.reason})") from None
    except OSError as exc:
        raise StationConfigError(source, FILE_KEY, f"cannot read: {exc.strerror}") from None
    if not text.strip():
        raise StationConfigError(source, FILE_KEY, "file is empty")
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
