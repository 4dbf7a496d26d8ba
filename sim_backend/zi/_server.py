"""A stand-in for ``zhinst.core.ziDAQServer`` talking to the simulated HF2LI.

It implements the calls zhinst-toolkit makes on an HF2 data server (API level 1), so that the
real toolkit runs unchanged on top of it::

    session = Session("localhost", connection=bench.hf2_connection())
    dev = session.connect_device(bench.hf2_serial)

Unknown nodes raise ``RuntimeError`` like zhinst.core. Reads of enumerated-integer nodes go
through ``int()`` as the real server's ``getInt`` does — which is why ``sigouts/n/range``
(documented as an integer enum, stored as 0.01/0.1/1/10) reads back 0 for 0.1 through a plain
toolkit read; ``getDouble`` returns the true value.

Faults (:mod:`sim_backend.zi._faults`): :meth:`SimHF2Connection.inject_fault` schedules a
dropped link, timeouts, delays, or a device fault (PLL unlock, input overload, die pull-in);
every call, the sweeper module's included, passes the injector first.
:meth:`~SimHF2Connection.reconnect` ends a drop, :meth:`~SimHF2Connection.clear_faults`
every fault.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from sim_backend.zi._client import ClientTime
from sim_backend.zi._daq import SimDAQModule, SimDataStreamingModule
from sim_backend.zi._demod import SampleBuffer
from sim_backend.zi._faults import Fault, FaultInjector
from sim_backend.zi._hf2 import CLOCKBASE_HZ, SimHF2LI
from sim_backend.zi._listing import list_nodes
from sim_backend.zi._modules import SimDeviceSettings, link_module
from sim_backend.zi._pidadvisor import SimPIDAdvisor
from sim_backend.zi._scope import SimScopeModule, shots_due
from sim_backend.zi._sweeper import SimSweeperModule

__all__ = ["SimHF2Connection"]

#: The calls of a client connection that hand wall time back to the client when they return.
_SERVED = [
    "connectDevice",
    "disconnectDevice",
    "listNodes",
    "get",
    "getInt",
    "getDouble",
    "getString",
    "getSample",
    "getAsEvent",
    "set",
    "setInt",
    "setDouble",
    "setString",
    "syncSetInt",
    "syncSetDouble",
    "syncSetString",
    "sync",
    "echoDevice",
    "subscribe",
    "unsubscribe",
    "poll",
    "setDebugLevel",
    "version",
    "revision",
]


class SimHF2Connection:
    """Duck-typed ``ziDAQServer`` (HF2 flavour) over one :class:`SimHF2LI`."""

    def __init__(
        self,
        hf2: SimHF2LI,
        host: str = "localhost",
        port: int = 8005,
        *,
        speed: float | None = None,
    ) -> None:
        self.hf2 = hf2
        self._host = host
        self._port = port
        self._connected: set[str] = set()
        #: ``disconnect`` was called: every further call is refused, as zhinst.core's
        self._closed = False
        #: This connection's listener key on the demodulators (one buffer per connection).
        self._sub = f"user{id(self)}"
        #: Samples buffered before an ``unsubscribe``, kept for the next poll.
        self._kept: dict[int, SampleBuffer] = {}
        #: Node values queued by ``getAsEvent`` for the next poll.
        self._events: dict[str, list[Any]] = {}
        self.debug_level = 0
        #: Bench time from which a scope-wave subscription takes shots (None: none).
        self._scope_from_s: float | None = None
        #: Wall-clock coupling of a client (``speed``); None: the bench clock alone.
        self.client: ClientTime | None = None if speed is None else ClientTime(hf2.clock, speed)
        if self.client is not None:
            for name in _SERVED:
                setattr(self, name, self._served(getattr(self, name)))
        #: Every call received, in order, as (method, arguments); faulted calls included.
        self.calls: list[tuple[str, tuple[Any, ...]]] = []
        #: The faults of this link and device (:meth:`inject_fault`).
        self.faults = FaultInjector(hf2)
        self._zi: dict[str, Any] = {
            "about/version": "26.07",
            "about/revision": 0,
            "about/commit": "simulated",
            "about/fwrevision": 0,
            "about/copyright": "labgyro simulated bench",
            "about/dataserver": "HF2 Data Server (labgyro simulated bench)",
            "config/port": port,
            "config/open": 0,
            "clockbase": 210e6,
            "debug/level": 0,
        }

    # ------------------------------------------------------------- properties
    @property
    def host(self) -> str:
        """Data server host."""
        return self._host

    @property
    def port(self) -> int:
        """Data server port."""
        return self._port

    @property
    def api_level(self) -> int:
        """HF2 data servers speak API level 1."""
        return 1

    # ------------------------------------------------------------- path helpers
    def relative(self, path: str) -> str:
        """Device-relative lower-case path (``/dev1234/demods/0/rate`` → ``demods/0/rate``)."""
        p = path.strip().lower().strip("/")
        serial = self.hf2.serial
        if p.startswith(serial + "/"):
            p = p[len(serial) + 1 :]
        elif p == serial:
            p = ""
        elif p.startswith("dev"):
            raise RuntimeError(f"ZIAPINotFoundException: device {p.split('/')[0]} not found")
        return p

    def _full(self, rel: str) -> str:
        return f"/{self.hf2.serial}/{rel}"

    def _check_connected(self) -> None:
        if self.hf2.serial not in self._connected:
            raise RuntimeError(f"ZIAPIException: device {self.hf2.serial} is not connected")

    def _log(self, name: str, *args: Any) -> None:
        """Record the call, bring a client's time up to its wall clock, then let the fault
        injector raise, delay or pass it."""
        self.calls.append((name, args))
        if self._closed:
            raise RuntimeError("ZIAPIException: the session is disconnected from the data server")
        if self.client is not None:
            self.client.sync(self.speed_now)
        self.faults.before_call(name)

    @property
    def speed_now(self) -> float:
        """Simulated seconds per wall second for this client now: 1 while it holds a raw
        subscription (it reads samples against its own wall clock), else its speed factor."""
        if self.client is None:
            return 1.0
        held = any(self._sub in d.listeners for d in self.hf2.demods)
        return 1.0 if held else self.client.speed

    def _served(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(fn)
        def call(*args: Any, **kwargs: Any) -> Any:
            try:
                return fn(*args, **kwargs)
            finally:
                if self.client is not None:
                    self.client.done()

        return call

    # ------------------------------------------------------------- faults
    def inject_fault(
        self,
        kind: str,
        *,
        after_calls: int = 0,
        count: int = 1,
        delay_s: float = 1.0,
        device: str | None = None,
        input: int | None = None,
    ) -> Fault:
        """Schedule a fault on this link or the device behind it.

        ``kind`` is ``drop``, ``timeout``, ``delay``, ``pll_unlock``, ``input_overload`` or
        ``pull_in`` (semantics in :mod:`sim_backend.zi._faults`); it starts after
        ``after_calls`` more calls; ``timeout`` and ``delay`` hit ``count`` calls, the others
        last until :meth:`clear_faults` (a drop: until :meth:`reconnect`; a pull-in: until
        the die is reset).
        """
        return self.faults.inject(
            kind,
            after_calls=after_calls,
            count=count,
            delay_s=delay_s,
            device=device,
            input=input,
        )

    def reconnect(self) -> None:
        """Re-establish a dropped link (the device stays connected on the server side)."""
        self.calls.append(("reconnect", ()))
        self.faults.reconnect()

    def clear_faults(self) -> None:
        """Remove every injected fault and undo its effect (a stuck die stays stuck)."""
        self.faults.clear()

    def _zi_get(self, path: str) -> Any:
        key = path.strip("/").lower().removeprefix("zi/")
        if key == "devices/connected":
            return ",".join(s.upper() for s in sorted(self._connected))
        if key == "devices/visible":
            return self.hf2.serial.upper()
        if key in self._zi:
            return self._zi[key]
        raise RuntimeError(f"ZIAPINotFoundException: node not found: {path}")

    @staticmethod
    def _is_zi(path: str) -> bool:
        return path.strip().lower().startswith("/zi/") or path.strip().lower().startswith("zi/")

    # ------------------------------------------------------------- devices
    def connectDevice(self, serial: str, interface: str = "USB", params: str = "") -> None:
        """Connect the (only) simulated device."""
        self._log("connectDevice", serial, interface)
        if serial.lower() != self.hf2.serial:
            raise RuntimeError(
                f"ZIAPIException: device {serial} not visible (simulated bench has "
                f"{self.hf2.serial})"
            )
        if interface.upper() != "USB":
            raise RuntimeError(f"ZIAPIException: HF2 devices connect over USB, not {interface}")
        self._connected.add(self.hf2.serial)

    def disconnect(self) -> None:
        """End this session with the data server (the device stays connected to it, for
        other sessions); every further call on this connection is refused."""
        self._log("disconnect")
        for d in self.hf2.demods:
            d.listeners.pop(self._sub, None)
        self._closed = True

    def disconnectDevice(self, serial: str) -> None:
        """Disconnect."""
        self._log("disconnectDevice", serial)
        self._connected.discard(serial.lower())

    def listNodes(self, path: str, *args: Any, **kwargs: Any) -> list[str]:
        """Nodes under ``path`` as ``zhinst.core`` lists them, honouring the flags.

        The flags come as the second positional argument or ``flags=`` (``ziListEnum``
        bits) or as keywords (``recursive``, ``absolute``, ``leavesonly``, ``settingsonly``,
        ``streamingonly``, ``excludestreaming`` ...); see :func:`list_nodes`. A path with no
        node under it lists nothing (``[]``), as the server does.
        """
        self._log("listNodes", path)
        if self._is_zi(path):
            return [f"/zi/{k}" for k in self._zi]
        flags = int(args[0]) if args else int(kwargs.pop("flags", 0) or 0)
        try:
            rel = self.relative(path)
        except RuntimeError:
            return []
        return list_nodes(self.hf2.nodes, self.hf2.serial, rel, flags, kwargs)

    def listNodesJSON(self, path: str, *args: Any, **kwargs: Any) -> str:
        """HF2 servers do not support it (the toolkit ships the HF2 node doc instead)."""
        raise RuntimeError("ZIAPIException: listNodesJSON is not supported by HF2 data servers")

    # ------------------------------------------------------------- get
    def _typed(self, name: str, path: str) -> Any:
        self._log(name, path)
        if self._is_zi(path):
            return self._zi_get(path)
        self._check_connected_for(path)
        return self.hf2.get(self.relative(path))

    def getString(self, path: str) -> str:
        """String value of a node."""
        return str(self._typed("getString", path))

    def getInt(self, path: str) -> int:
        """Integer value (truncating, as the server does)."""
        return int(self._typed("getInt", path))

    def getDouble(self, path: str) -> float:
        """Floating-point value."""
        return float(self._typed("getDouble", path))

    def _check_connected_for(self, path: str) -> None:
        rel = self.relative(path)
        if rel not in ("features/devtype", "features/options", "features/serial"):
            self._check_connected()

    def get(self, paths: str, *args: Any, flat: bool = False, **kwargs: Any) -> dict[str, Any]:
        """Values of every node matching ``paths`` (comma-separated, wildcards allowed).

        HF2 servers send no timestamps: each node maps to a one-element array ``[v]``.
        """
        self._log("get", paths)
        self._check_connected()
        settings_only = bool(kwargs.get("settingsonly", False))
        out: dict[str, Any] = {}
        for part in str(paths).split(","):
            rel = self.relative(part)
            matches = self.hf2.nodes.match(rel or "*")
            for p in matches:
                spec = self.hf2.nodes.specs[p]
                if spec.is_sample or not spec.readable:
                    continue
                if settings_only and not spec.writable:
                    continue
                out[self._full(p)] = np.array([self.hf2.get(p)])
        if not out:
            raise RuntimeError(f"ZIAPINotFoundException: no readable node matches {paths}")
        return out if flat else _nest(out)

    def getSample(self, path: str) -> dict[str, np.ndarray]:
        """The latest demodulator sample of ``/devN/demods/d/sample``."""
        self._log("getSample", path)
        self._check_connected()
        rel = self.relative(path)
        parts = rel.split("/")
        if len(parts) != 3 or parts[0] != "demods" or parts[2] != "sample":
            raise RuntimeError(f"ZIAPIException: getSample needs a demodulator sample node: {path}")
        self.hf2.nodes.spec(rel)
        d = int(parts[1])
        if int(self.hf2.nodes.values[f"demods/{d}/enable"]) != 1:
            raise RuntimeError(f"ZIAPITimeoutException: demodulator {d} is not streaming")
        return self.faults.saturate_sample(d, self.hf2.sample_now(d))

    # ------------------------------------------------------------- set
    def _targets(self, path: str) -> list[str]:
        """Writable leaves a set of ``path`` writes: the node itself, or every writable leaf a
        wildcard matches (none is no error: the server skips what the device has not got)."""
        rel = self.relative(path)
        if "*" not in rel:
            if not self.hf2.nodes.spec(rel).writable:
                raise RuntimeError(f"ZIAPIReadOnlyException: {rel} is read-only")
            return [rel]
        return [p for p in self.hf2.nodes.match(rel) if self.hf2.nodes.specs[p].writable]

    def set(self, path: Any, value: Any = None, *args: Any, **kwargs: Any) -> None:
        """Set one node (wildcards allowed), or every ``(path, value)`` of a list (a
        transaction: every path is checked before any node is written)."""
        if isinstance(path, list | tuple) and value is None:
            self._log("set", list(path))
            self._check_connected()
            plan = [(self._targets(str(p)), v) for p, v in path]
            for rels, v in plan:
                for rel in rels:
                    self.hf2.set(rel, v)
            return
        self._log("set", path, value)
        self._check_connected()
        for rel in self._targets(str(path)):
            self.hf2.set(rel, value)

    def setDebugLevel(self, level: int) -> None:
        """Log level of the API (0 trace ... 6 fatal); kept, nothing else changes."""
        self._log("setDebugLevel", level)
        lvl = int(level)
        if not 0 <= lvl <= 6:
            raise RuntimeError(f"ZIAPIException: debug level must be 0..6, got {level}")
        self.debug_level = lvl

    def getAsEvent(self, path: str) -> None:
        """Queue the present value of every node ``path`` matches for the next :meth:`poll`."""
        self._log("getAsEvent", path)
        self._check_connected()
        rel = self.relative(path)
        matches = [p for p in self.hf2.nodes.match(rel) if not self.hf2.nodes.specs[p].is_sample]
        if not matches:
            raise RuntimeError(f"ZIAPINotFoundException: node not found: {path}")
        tick = np.uint64(round(self.hf2.clock.now() * CLOCKBASE_HZ))
        for p in matches:
            self._events.setdefault(self._full(p), []).append((tick, self.hf2.get(p)))

    def setInt(self, path: str, value: int) -> None:
        """Set an integer node."""
        self.set(path, int(value))

    def setDouble(self, path: str, value: float) -> None:
        """Set a floating-point node."""
        self.set(path, float(value))

    def setString(self, path: str, value: str) -> None:
        """Set a string node."""
        self.set(path, str(value))

    def _sync_set(self, path: str, value: Any) -> Any:
        self._log("syncSet", path, value)
        self._check_connected()
        return self.hf2.set(self.relative(path), value)

    def syncSetInt(self, path: str, value: int) -> int:
        """Set and return the value the device took."""
        return int(self._sync_set(path, int(value)))

    def syncSetDouble(self, path: str, value: float) -> float:
        """Set and return the value the device took."""
        return float(self._sync_set(path, float(value)))

    def syncSetString(self, path: str, value: str) -> str:
        """Set and return the value the device took."""
        return str(self._sync_set(path, str(value)))

    def sync(self) -> None:
        """Flush settings and clear the poll buffers (as the server's sync does)."""
        self._log("sync")
        self.hf2.advance()
        for d in self.hf2.demods:
            buf = d.listeners.get(self._sub)
            if buf is not None:
                buf.take()
        self._kept.clear()
        self._events.clear()

    def echoDevice(self, serial: str) -> None:
        """Round trip to the device: here, bring the physics up to date."""
        self._log("echoDevice", serial)
        self.hf2.advance()

    # ------------------------------------------------------------- streaming
    def _demod_paths(self, path: str) -> list[int]:
        rel = self.relative(path)
        matches = self.hf2.nodes.match(rel)
        demods = sorted(
            {
                int(p.split("/")[1])
                for p in matches
                if p.startswith("demods/") and p.endswith("/sample")
            }
        )
        if not demods:
            raise RuntimeError(f"ZIAPIException: nothing to subscribe at {path} (demod samples)")
        return demods

    def subscribe(self, path: str | Iterable[str]) -> None:
        """Start buffering demodulator samples of ``path`` for :meth:`poll`."""
        self._log("subscribe", path)
        self._check_connected()
        paths = [path] if isinstance(path, str) else list(path)
        self.hf2.advance()
        for p in paths:
            if self.relative(p) == "scopes/0/wave":  # scope shots, taken at poll
                self._scope_from_s = self.hf2.clock.now()
                continue
            for d in self._demod_paths(p):
                self.hf2.demods[d].listeners.setdefault(self._sub, SampleBuffer())
                if self.hf2.demods[d].next_sample_t < self.hf2.t_s:
                    self.hf2.demods[d].next_sample_t = self.hf2.t_s

    def unsubscribe(self, path: str | Iterable[str]) -> None:
        """Stop buffering; samples already buffered stay for the next :meth:`poll`."""
        self._log("unsubscribe", path)
        paths = [path] if isinstance(path, str) else list(path)
        self.hf2.advance()
        for p in paths:
            rel = self.relative(p)
            if rel in ("scopes/0/wave", "*", "") or rel.startswith("scopes"):
                self._scope_from_s = None
            demods = {
                int(q.split("/")[1])
                for q in self.hf2.nodes.match(rel or "*")
                if q.startswith("demods/") and q.endswith("/sample")
            }
            for d in sorted(demods):
                buf = self.hf2.demods[d].listeners.pop(self._sub, None)
                if buf is not None and buf.chunks:
                    self._kept.setdefault(d, SampleBuffer()).chunks.extend(buf.chunks)

    def poll(
        self,
        recording_time_s: float,
        timeout_ms: int = 100,
        flags: int = 0,
        flat: bool = False,
    ) -> dict[str, Any]:
        """Wait ``recording_time_s`` (on the bench clock; a client: on its wall clock at its
        speed) and return every sample since the last poll, events included."""
        self._log("poll", recording_time_s, timeout_ms)
        if recording_time_s < 0:
            raise RuntimeError("ZIAPIException: recording time must be >= 0")
        if self.client is not None:
            self.client.wait(float(recording_time_s), self.speed_now)
        else:
            self.hf2.clock.sleep(float(recording_time_s))
        self.hf2.advance()
        out: dict[str, Any] = {}
        for d in self.hf2.demods:
            kept = self._kept.pop(d.index, None)
            buf = d.listeners.get(self._sub)
            chunks = (kept.chunks if kept else []) + (buf.chunks if buf else [])
            if not chunks:
                continue  # (a demodulator not subscribed, or with nothing new)
            if buf is not None:
                buf.chunks = []
            data = SampleBuffer(chunks).take()
            if data is not None:
                out[self._full(f"demods/{d.index}/sample")] = data
        if self._scope_from_s is not None:
            now = self.hf2.clock.now()
            shots = shots_due(self.hf2, self._scope_from_s, now)
            if shots or int(self.hf2.nodes.values["scopes/0/enable"]) != 1:
                self._scope_from_s = now
            if shots:
                out[self._full("scopes/0/wave")] = shots
        for p, evs in self._events.items():
            out[p] = {
                "timestamp": np.array([e[0] for e in evs], dtype=np.uint64),
                "value": np.array([e[1] for e in evs]),
            }
        self._events = {}
        return out if flat else _nest(out)

    # ------------------------------------------------------------- modules
    def sweep(self, *args: Any, **kwargs: Any) -> SimSweeperModule:
        """A new sweeper module (its calls pass this link's fault injector)."""
        self._log("sweep")
        return link_module(self, SimSweeperModule(self), "sweep")

    def deviceSettings(self, *args: Any, **kwargs: Any) -> SimDeviceSettings:
        """A new Device Settings module."""
        self._log("deviceSettings")
        return link_module(self, SimDeviceSettings(self), "deviceSettings")

    def dataAcquisitionModule(self, *args: Any, **kwargs: Any) -> SimDAQModule:
        """A new Data Acquisition module."""
        self._log("dataAcquisitionModule")
        return link_module(self, SimDAQModule(self), "dataAcquisitionModule")

    def record(self, *args: Any, **kwargs: Any) -> SimDAQModule:
        """The old name of the Data Acquisition module."""
        return self.dataAcquisitionModule()

    def dataStreamingModule(self, *args: Any, **kwargs: Any) -> SimDataStreamingModule:
        """A new Data Streaming module."""
        self._log("dataStreamingModule")
        return link_module(self, SimDataStreamingModule(self), "dataStreamingModule")

    def pidAdvisor(self, *args: Any, **kwargs: Any) -> SimPIDAdvisor:
        """A new PID Advisor module (with the HF2 PLL model)."""
        self._log("pidAdvisor")
        return link_module(self, SimPIDAdvisor(self), "pidAdvisor")

    def scopeModule(self, *args: Any, **kwargs: Any) -> SimScopeModule:
        """A new Scope module."""
        self._log("scopeModule")
        return link_module(self, SimScopeModule(self), "scopeModule")

    def version(self) -> str:
        """LabOne version string."""
        self._log("version")
        return str(self._zi["about/version"])

    def revision(self) -> int:
        """LabOne revision."""
        self._log("revision")
        return int(self._zi["about/revision"])


def _nest(flat: dict[str, Any]) -> dict[str, Any]:
    """``{"/dev1234/demods/0/sample": v}`` as ``{"dev1234": {"demods": {"0": {...}}}}``."""
    nested: dict[str, Any] = {}
    for p, val in flat.items():
        cur = nested
        parts = p.strip("/").split("/")
        for seg in parts[:-1]:
            cur = cur.setdefault(seg, {})
        cur[parts[-1]] = val
    return nested
