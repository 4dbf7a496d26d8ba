"""Node store of the simulated HF2LI, built from the node documentation zhinst-toolkit ships.

The simulator serves exactly the nodes of ``zhinst/toolkit/resources/nodedoc_hf2.json`` with
the index counts of an HF2LI (6 demodulators, 2 oscillators without the MF option, 2 PLLs,
4 PIDs, 2 ZCtrl ports with an HF2TA on ZCtrl 0). Paths are stored lower-case; the server
returns them upper-case the way the HF2 data server does.
"""

from __future__ import annotations

import functools
import json
import re
from dataclasses import dataclass
from importlib import resources
from typing import Any

__all__ = ["NodeSpec", "NodeStore", "hf2_node_specs", "hf2_node_store"]

# Index counts of an HF2LI. Keys are the documented path with its 'n' placeholders.
_COUNTS: dict[str, tuple[int, ...]] = {
    "demods/n": (6,),
    "oscs/n": (2,),
    "sigouts/n": (2,),
    "sigouts/n/enables/n": (2, 8),
    "sigouts/n/amplitudes/n": (2, 8),
    "sigouts/n/waveforms/n": (2, 8),
    "sigins/n": (2,),
    "plls/n": (2,),
    "pids/n": (4,),
    "scopes/n": (1,),
    "dios/n": (1,),
    "auxins/n": (2,),
    "auxouts/n": (4,),
    "cpus/n": (1,),
    "cpus/n/userregs/n": (1, 16),
    "zctrls/n": (2,),
    "zctrls/n/tamp/n": (2, 2),
    "status/flags/mixerclip/n": (2,),
    "status/flags/adcclip/n": (2,),
    "mods/n": (0,),  # MOD option not installed
}


@dataclass(frozen=True)
class NodeSpec:
    """Documented properties of one concrete node."""

    path: str  # lower-case, without the device prefix, e.g. "demods/0/rate"
    type: str
    readable: bool
    writable: bool
    unit: str
    options: tuple[str, ...]

    @property
    def is_integer(self) -> bool:
        """Integer or enumerated integer."""
        return self.type.startswith("Integer")

    @property
    def is_double(self) -> bool:
        """Double-valued."""
        return self.type == "Double"

    @property
    def is_string(self) -> bool:
        """String-valued."""
        return self.type == "String"

    @property
    def is_sample(self) -> bool:
        """A streamed sample node (demodulator, scope...)."""
        return self.type.startswith("ZI")


def _counts_for(template: str) -> tuple[list[str], tuple[int, ...]] | None:
    """Match a template against the count table by its longest 'n'-prefix."""
    parts = template.split("/")
    n_idx = [i for i, p in enumerate(parts) if p == "n"]
    if not n_idx:
        return [template], ()
    key = "/".join(parts[: n_idx[-1] + 1])
    counts = _COUNTS.get(key)
    if counts is None and len(n_idx) > 1:
        counts = _COUNTS.get("/".join(parts[: n_idx[0] + 1]))
    if counts is None:
        return None
    return parts, counts


def _expand(template: str) -> list[str]:
    res = _counts_for(template)
    if res is None:
        return []
    parts, counts = res
    if not counts:
        return [template]
    if len(counts) < sum(1 for p in parts if p == "n"):
        # nested placeholder whose inner count is unknown: not served
        return []
    paths = [""]
    ci = 0
    for p in parts:
        if p == "n":
            paths = [f"{base}/{i}" if base else str(i) for base in paths for i in range(counts[ci])]
            ci += 1
        else:
            paths = [f"{base}/{p}" if base else p for base in paths]
    return paths


def hf2_node_specs() -> dict[str, NodeSpec]:
    """Concrete node specs of the simulated HF2LI, keyed by lower-case relative path.

    The toolkit's node document is read and expanded once per process (a station's
    set-up paid ~5 ms for it per HF2); each call returns a new dict of the same frozen
    specs."""
    return dict(_hf2_specs())


@functools.cache
def _hf2_specs() -> dict[str, NodeSpec]:
    """:func:`hf2_node_specs`, parsed (never handed out: callers get a copy)."""
    text = (
        resources.files("zhinst.toolkit")
        .joinpath("resources/nodedoc_hf2.json")
        .read_text(encoding="utf-8")
    )
    doc: dict[str, dict[str, Any]] = json.loads(text)
    out: dict[str, NodeSpec] = {}
    for raw_path, info in doc.items():
        rel = re.sub(r"^/devxxxx/", "", raw_path.lower())
        props = str(info.get("Properties", ""))
        opts = info.get("Options") or {}
        for path in _expand(rel):
            out[path] = NodeSpec(
                path=path,
                type=str(info.get("Type", "")),
                readable="Read" in props,
                writable="Write" in props,
                unit=str(info.get("Unit", "")),
                options=tuple(str(k) for k in opts),
            )
    return out


def _initial_values(specs: dict[str, NodeSpec]) -> dict[str, Any]:
    """Every non-sample node's power-up value ("" for a string, 0 or 0.0), in the specs'
    order."""
    values: dict[str, Any] = {}
    for path, spec in specs.items():
        if spec.is_sample:
            continue
        if spec.is_string:
            values[path] = ""
        elif spec.is_integer:
            values[path] = 0
        else:
            values[path] = 0.0
    return values


@functools.cache
def _hf2_initial_values() -> dict[str, Any]:
    """:func:`_initial_values` of the HF2's specs (never handed out: stores get a copy)."""
    return _initial_values(_hf2_specs())


def hf2_node_store() -> NodeStore:
    """A fresh :class:`NodeStore` of the simulated HF2LI at power-up: its specs and values
    are copies of ones made once per process (the document's parse and expansion)."""
    return NodeStore(dict(_hf2_specs()), dict(_hf2_initial_values()))


class NodeStore:
    """Values of every node, with type coercion as the HF2 data server does it."""

    def __init__(self, specs: dict[str, NodeSpec], values: dict[str, Any] | None = None) -> None:
        """``values``: the power-up values when already made (:func:`hf2_node_store`);
        None: made from ``specs``."""
        self.specs = specs
        self.values: dict[str, Any] = _initial_values(specs) if values is None else values

    def spec(self, path: str) -> NodeSpec:
        """Spec of ``path``; RuntimeError (as zhinst.core raises) when unknown."""
        try:
            return self.specs[path]
        except KeyError:
            raise RuntimeError(f"ZIAPINotFoundException: node not found: {path}") from None

    def match(self, pattern: str) -> list[str]:
        """Paths under ``pattern`` (a node, a branch, or with ``*`` wildcards)."""
        pat = pattern.strip("/").lower()
        if pat in ("", "*"):
            return list(self.specs)
        if "*" in pat:
            rx = re.compile("^" + re.escape(pat).replace(r"\*", ".*") + "(/.*)?$")
            return [p for p in self.specs if rx.match(p)]
        if pat in self.specs:
            return [pat]
        prefix = pat + "/"
        return [p for p in self.specs if p.startswith(prefix)]
