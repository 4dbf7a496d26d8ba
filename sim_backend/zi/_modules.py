"""LabOne modules of the simulated HF2 data server: the shared node API and Device Settings.

A module (``daq.deviceSettings()``, ``daq.dataAcquisitionModule()`` ...) lives in the data
server; its nodes are set and read like the real one's (``set("device", dev)``,
``get("*", True)`` -> ``{"/path": [value]}``, ``get("path")`` -> ``{"path": [value]}``), and it
runs on the bench clock lazily: each call first processes what has come due. Every module a
:class:`~sim_backend.zi.SimHF2Connection` makes is *linked* (:func:`link_module`): its calls
pass the connection's fault injector and, for a client connection, its wall-clock time.

Device Settings (:class:`SimDeviceSettings`) saves every setting node of the device as a
LabOne-style XML file (``<path>/<filename>.xml``) and loads one back (``command`` ``save``,
``load`` or ``read``); the default ``path`` is a directory in the system temporary folder
(the real one is in the user's documents).
"""

from __future__ import annotations

import functools
import os
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, TypeVar

import numpy as np

if TYPE_CHECKING:
    from sim_backend.zi._server import SimHF2Connection

__all__ = ["SimDeviceSettings", "SimModule", "link_module", "module_settings_dir"]

_M = TypeVar("_M")

#: Module methods a link records and gates.
_MODULE_CALLS = [
    "set",
    "get",
    "getInt",
    "getDouble",
    "getString",
    "listNodes",
    "listNodesJSON",
    "subscribe",
    "unsubscribe",
    "execute",
    "finished",
    "finish",
    "progress",
    "read",
    "clear",
    "trigger",
]


def module_settings_dir() -> Path:
    """Where the simulated modules save by default (``<tmp>/labgyro-sim-labone``)."""
    return Path(tempfile.gettempdir()) / "labgyro-sim-labone"


class SimModule:
    """Base of the simulated modules: typed nodes, lazy execution on the bench clock.

    Subclasses define :attr:`NAME` and :attr:`NODES` (``path: (type, default, unit)``, type
    ``Integer``, ``Double``, ``String`` or ``Vector``) and override :meth:`_update`.
    """

    NAME = "module"
    NODES: ClassVar[dict[str, tuple[str, Any, str]]] = {}
    #: String values some integer nodes take (``save/fileformat``: ``"hdf5"`` -> 4).
    ENUMS: ClassVar[dict[str, dict[str, int]]] = {}

    def __init__(self, server: SimHF2Connection) -> None:
        self._server = server
        self._values: dict[str, Any] = {k: v[1] for k, v in self.NODES.items()}
        self._subs: list[str] = []
        self._running = False

    # ---------------------------------------------------------------- nodes
    def _key(self, path: str) -> str:
        key = "/" + str(path).strip().strip("/").lower()
        key = key.removeprefix("/" + self.NAME.lower())
        if key not in self.NODES:
            raise RuntimeError(f"ZIAPINotFoundException: {self.NAME} has no node {path}")
        return key

    def _match(self, path: str) -> list[str]:
        p = "/" + str(path).strip().strip("/").lower()
        p = p.removeprefix("/" + self.NAME.lower())
        if p in ("", "/", "/*"):
            return list(self.NODES)
        if "*" in p:
            head = p.split("*")[0]
            return [k for k in self.NODES if k.startswith(head)]
        found = [k for k in self.NODES if k == p or k.startswith(p + "/")]
        if not found:
            raise RuntimeError(f"ZIAPINotFoundException: {self.NAME} has no node {path}")
        return found

    def listNodesJSON(self, path: str = "*", *args: Any, **kwargs: Any) -> str:
        """Module nodes in the JSON shape zhinst-toolkit parses."""
        import json

        out = {
            p: {
                "Node": p.upper(),
                "Description": f"{self.NAME} node {p}",
                "Properties": "Read, Write",
                "Type": t,
                "Unit": u,
            }
            for p, (t, _, u) in self.NODES.items()
        }
        return json.dumps(out)

    def listNodes(self, path: str = "*", *args: Any, **kwargs: Any) -> list[str]:
        """Module node paths."""
        return list(self._match(path))

    def set(self, path: Any, value: Any = None) -> None:
        """Set one node, or a list of (path, value) pairs."""
        if isinstance(path, list | tuple) and value is None:
            for p, v in path:
                self.set(p, v)
            return
        key = self._key(str(path))
        typ = self.NODES[key][0]
        if typ == "Integer":
            if isinstance(value, str):
                enum = self.ENUMS.get(key, {})
                if value.lower() not in enum:
                    raise RuntimeError(f"ZIAPIException: {self.NAME}{key}: no value {value!r}")
                value = enum[value.lower()]
            self._values[key] = int(value)
        elif typ == "Double":
            self._values[key] = float(value)
        elif typ == "String":
            self._values[key] = str(value)
        else:
            self._values[key] = value
        self._on_set(key)

    def _on_set(self, key: str) -> None:
        """React to a node write (subclasses)."""

    def _value(self, key: str) -> Any:
        return self._values[key]

    def get(self, path: str, flat: bool = False, **kwargs: Any) -> dict[str, Any]:
        """Values of the matching nodes: ``{"/a/b": [v]}`` flat, else nested by segment."""
        self._update()
        out = {k: [self._value(k)] for k in self._match(path)}
        if flat:
            return out
        nested: dict[str, Any] = {}
        for k, v in out.items():
            cur = nested
            parts = k.strip("/").split("/")
            for seg in parts[:-1]:
                cur = cur.setdefault(seg, {})
            cur[parts[-1]] = v
        return nested

    def getInt(self, path: str) -> int:
        """Integer value."""
        self._update()
        return int(self._value(self._key(path)))

    def getDouble(self, path: str) -> float:
        """Float value."""
        self._update()
        return float(self._value(self._key(path)))

    def getString(self, path: str) -> str:
        """String value."""
        self._update()
        return str(self._value(self._key(path)))

    # ---------------------------------------------------------------- running
    def subscribe(self, path: str | list[str] | tuple[str, ...]) -> None:
        """Record this node while running (a list: each of its nodes, as zhinst.core)."""
        if isinstance(path, list | tuple):
            for one in path:
                self.subscribe(one)
            return
        p = str(path).lower()
        if p not in self._subs:
            self._subs.append(p)

    def unsubscribe(self, path: str) -> None:
        """Stop recording a node (``*``: every node)."""
        p = str(path).lower()
        self._subs = [] if p == "*" else [s for s in self._subs if s != p]

    def execute(self) -> None:
        """Start."""
        self._running = True

    def _update(self) -> None:
        """Process what has come due on the bench clock (subclasses)."""

    def finished(self) -> bool:
        """True when not running."""
        self._update()
        return not self._running

    def progress(self) -> np.ndarray:
        """Fraction done as a one-element array."""
        self._update()
        return np.array([0.0 if self._running else 1.0])

    def finish(self) -> None:
        """Stop."""
        self._update()
        self._running = False

    def clear(self) -> None:
        """End the module (its thread on a real server)."""
        self._running = False

    def read(self, flat: bool = False) -> dict[str, Any]:
        """Results so far (subclasses)."""
        self._update()
        return {}

    def trigger(self) -> None:
        """Force a trigger (subclasses that have one)."""

    def help(self, path: str = "*") -> None:
        """Print the module's nodes."""
        for p in self._match(path):
            print(f"/{self.NAME}{p}: {self.NODES[p][0]}")


def link_module(server: SimHF2Connection, module: _M, name: str) -> _M:
    """Route every call of ``module`` through ``server``: logged as ``<name>/<method>``,
    passed through its fault injector, its client's wall time handed back on return."""
    for meth in _MODULE_CALLS:
        fn = getattr(module, meth, None)
        if fn is None:
            continue

        def gated(*args: Any, _fn: Callable[..., Any] = fn, _n: str = meth, **kw: Any) -> Any:
            server._log(f"{name}/{_n}", *args)
            try:
                return _fn(*args, **kw)
            finally:
                if server.client is not None:
                    server.client.done()

        setattr(module, meth, functools.wraps(fn)(gated))
    return module


# ------------------------------------------------------------------------ device settings
class SimDeviceSettings(SimModule):
    """``deviceSettings``: save the device's settings to XML, load them back."""

    NAME = "deviceSettings"
    NODES: ClassVar[dict[str, tuple[str, Any, str]]] = {
        "/device": ("String", "", "None"),
        "/path": ("String", "", "None"),
        "/filename": ("String", "", "None"),
        "/command": ("String", "", "None"),
        "/finished": ("Integer", 1, "None"),
        "/throwonerror": ("Integer", 0, "None"),
        "/errortext": ("String", "", "None"),
    }

    def __init__(self, server: SimHF2Connection) -> None:
        super().__init__(server)
        self._values["/path"] = str(module_settings_dir() / "setting")

    def _file(self) -> Path:
        name = str(self._values["/filename"]).strip()
        if not name:
            raise RuntimeError("ZIAPIException: deviceSettings: filename is empty")
        return Path(str(self._values["/path"])) / (name.removesuffix(".xml") + ".xml")

    def execute(self) -> None:
        """Run ``command`` at once (the simulated server needs no time for it)."""
        hf2 = self._server.hf2
        dev = str(self._values["/device"]).lower().strip("/")
        if dev != hf2.serial:
            raise RuntimeError(f"ZIAPIException: deviceSettings: device {dev!r} is not connected")
        cmd = str(self._values["/command"]).lower()
        self._values["/errortext"] = ""
        try:
            if cmd == "save":
                self._save()
            elif cmd in ("load", "read"):
                self._load(apply=cmd == "load")
            else:
                raise RuntimeError(f"deviceSettings: unknown command {cmd!r} (save, load, read)")
        except (OSError, RuntimeError, ET.ParseError) as exc:
            self._values["/errortext"] = str(exc)
            if int(self._values["/throwonerror"]):
                raise RuntimeError(f"ZIAPIException: {exc}") from exc
        self._values["/finished"] = 1

    def _save(self) -> None:
        hf2 = self._server.hf2
        root = ET.Element("Settings", {"device": hf2.serial, "type": "HF2LI"})
        for path, spec in sorted(hf2.nodes.specs.items()):
            if spec.writable and spec.readable and not spec.is_sample:
                node = ET.SubElement(root, "node", {"path": path, "type": spec.type})
                node.text = repr(hf2.get(path)) if not spec.is_string else str(hf2.get(path))
        f = self._file()
        os.makedirs(f.parent, exist_ok=True)
        ET.ElementTree(root).write(f, encoding="utf-8", xml_declaration=True)

    def _load(self, *, apply: bool) -> None:
        hf2 = self._server.hf2
        tree = ET.parse(self._file())
        pairs: list[tuple[str, Any]] = []
        for node in tree.getroot().iter("node"):
            path = str(node.get("path"))
            spec = hf2.nodes.spec(path)
            text = node.text or ""
            pairs.append((path, text if spec.is_string else float(text)))
        if apply:
            for path, value in pairs:
                hf2.set(path, value)

    def finished(self) -> bool:
        """Saving and loading finish within :meth:`execute`."""
        return bool(self._values["/finished"])
