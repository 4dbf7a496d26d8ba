"""Fault injection on the simulated HF2 link and device.

:class:`FaultInjector` sits in :class:`~sim_backend.zi.SimHF2Connection`: every call the
connection serves (``get*``, ``set*``, ``poll``, ``subscribe``, the sweeper module's
``execute``/``finished``/``progress``/``read`` ...) passes :meth:`FaultInjector.before_call`
first, which arms pending faults and raises, delays or lets the call through::

    conn = bench.hf2_connection()
    conn.inject_fault("timeout", after_calls=10, count=3)   # calls 11-13 time out
    conn.inject_fault("drop")                               # the link is gone ...
    conn.reconnect()                                        # ... until this

Kinds (:data:`FAULT_KINDS`):

``drop``
    Connection lost: every call raises :class:`SimConnectionLostError` (a ``RuntimeError`` and a
    ``ConnectionError``, as ``zhinst.core.errors.ConnectionError`` is) until
    :meth:`~sim_backend.zi.SimHF2Connection.reconnect`.
``timeout``
    The next ``count`` calls raise :class:`SimTimeoutError` (``RuntimeError`` + ``TimeoutError``,
    as ``zhinst.core.errors.TimeoutError``) without doing anything.
``delay``
    The next ``count`` calls take ``delay_s`` longer: wall time on a real-time bench, bench
    time on a :class:`~labgyro.core.SimClock` (the clock is advanced).
``pll_unlock``
    The die's current no longer reaches its HF2 input (an open wire): the demodulators on
    that input, a PLL's detector among them, see only the input noise, so a running PLL
    drops its lock flag and its frequency walks within its range.
``input_overload``
    The signal input is driven past its range: ``status/flags/adcclip/<input>`` (the HF2's
    input-overload flag) reads 1, and every sample the demodulators of that input deliver
    (streams, sweeper, ``getSample``) is saturated: its magnitude pinned at the input
    range's full scale (rms), its phase kept.
``pull_in``
    The die snaps to its electrode (:meth:`~sim_backend.GyroDie.stick`): no motion until
    ``bench.reset_device(id)``.

``drop``, ``pll_unlock`` and ``input_overload`` last until :meth:`FaultInjector.clear` (a
drop also until ``reconnect``); ``pull_in`` until the die is reset. ``after_calls`` counts
the calls let through before the fault starts; with 0 it starts at once (a device fault acts
on the physics from the moment of injection).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from sim_backend.zi._hf2 import Attachment, SimHF2LI

__all__ = [
    "FAULT_KINDS",
    "Fault",
    "FaultInjector",
    "SimConnectionLostError",
    "SimTimeoutError",
]

#: Every kind :meth:`FaultInjector.inject` accepts.
FAULT_KINDS = ("drop", "timeout", "delay", "pll_unlock", "input_overload", "pull_in")
#: Kinds that hit a number of calls (``count``); the others are states that last.
_COUNTED = ("timeout", "delay")
#: ``Attachment.input`` of a die whose current reaches no HF2 input (``pll_unlock``).
DETACHED_INPUT = -1


class SimConnectionLostError(RuntimeError, ConnectionError):
    """The simulated data-server connection is lost (``zhinst.core.errors.ConnectionError``)."""


class SimTimeoutError(RuntimeError, TimeoutError):
    """A simulated call timed out (``zhinst.core.errors.TimeoutError``)."""


@dataclass
class Fault:
    """One injected fault: ``kind``, calls still let through, calls it still hits."""

    kind: str
    after_calls: int = 0
    count: int = 1
    delay_s: float = 0.0
    device: str | None = None
    input: int | None = None
    active: bool = False


class FaultInjector:
    """The faults of one simulated connection and the device behind it.

    Parameters
    ----------
    hf2 : SimHF2LI
        The simulated instrument whose dies, inputs and clock the device faults act on.
    """

    def __init__(self, hf2: SimHF2LI) -> None:
        self.hf2 = hf2
        self.faults: list[Fault] = []
        self.dropped = False
        #: (kind, call name, clock time) of every fault that hit, in order.
        self.log: list[tuple[str, str, float]] = []
        self._detached: dict[int, int] = {}  # attachment index -> its original input
        self._overloaded: set[int] = set()

    # ------------------------------------------------------------------ control
    def inject(
        self,
        kind: str,
        *,
        after_calls: int = 0,
        count: int = 1,
        delay_s: float = 1.0,
        device: str | None = None,
        input: int | None = None,
    ) -> Fault:
        """Schedule a fault (see the module docs); returns it.

        Parameters
        ----------
        kind : str
            One of :data:`FAULT_KINDS`.
        after_calls : int
            Calls let through before the fault starts.
        count : int
            Calls a ``timeout`` or ``delay`` hits (>= 1); must stay 1 for the lasting kinds.
        delay_s : float
            Extra time per delayed call (``delay``).
        device : str, optional
            Die (catalog id) of ``pll_unlock`` / ``pull_in``; None: every attached die.
        input : int, optional
            Signal input of ``input_overload``; None: every input a die is wired to.
        """
        if kind not in FAULT_KINDS:
            raise ValueError(f"unknown fault kind {kind!r}; one of {', '.join(FAULT_KINDS)}")
        if isinstance(after_calls, bool) or not isinstance(after_calls, int) or after_calls < 0:
            raise ValueError(f"after_calls must be an integer >= 0, got {after_calls!r}")
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise ValueError(f"count must be an integer >= 1, got {count!r}")
        if kind not in _COUNTED and count != 1:
            raise ValueError(f"a {kind!r} fault lasts until cleared; count does not apply")
        if not (math.isfinite(delay_s) and delay_s >= 0):
            raise ValueError(f"delay_s must be a finite number >= 0, got {delay_s!r}")
        if device is not None and not self._attachments(device):
            known = ", ".join(a.die.params.device_id for a in self.hf2.attachments)
            raise ValueError(f"no die {device!r} on the simulated HF2 (attached: {known})")
        if input is not None and input not in (0, 1):
            raise ValueError(f"signal input must be 0 or 1, got {input!r}")
        fault = Fault(kind, after_calls, count, float(delay_s), device, input)
        self.faults.append(fault)
        if after_calls == 0:  # from now on (a device fault acts on the physics from now)
            fault.active = True
            self._start(fault, "inject_fault")
        return fault

    def clear(self) -> None:
        """Remove every fault and undo its effect (a stuck die stays stuck: reset it)."""
        self.faults.clear()
        self.dropped = False
        if self._detached or self._overloaded:
            self.hf2.advance()
        for ai, inp in self._detached.items():
            self.hf2.attachments[ai].input = inp
        self._detached.clear()
        for i in self._overloaded:
            self.hf2.overload_held.discard(i)
            self.hf2.nodes.values[f"status/flags/adcclip/{i}"] = 0
        self._overloaded.clear()
        for eng in self.hf2.demods:
            eng.__dict__.pop("emit", None)  # back to DemodEngine.emit

    def reconnect(self) -> None:
        """The link is back (a ``drop`` ends)."""
        self.dropped = False
        self.faults = [f for f in self.faults if not (f.kind == "drop" and f.active)]

    @property
    def overloaded_inputs(self) -> frozenset[int]:
        """Signal inputs held in overload."""
        return frozenset(self._overloaded)

    # ------------------------------------------------------------------ per call
    def before_call(self, name: str) -> None:
        """Arm due faults, then raise, delay or let the call ``name`` through."""
        for f in self.faults:
            if f.active:
                continue
            if f.after_calls > 0:
                f.after_calls -= 1
                continue
            f.active = True
            self._start(f, name)
        if self.dropped:
            self._hit("drop", name)
            raise SimConnectionLostError(
                f"ZIAPIServerException: connection to the data server lost during {name} "
                "(simulated drop; reconnect)"
            )
        for f in self.faults:
            if f.active and f.kind in _COUNTED and f.count > 0:
                f.count -= 1
                self._hit(f.kind, name)
                if f.kind == "timeout":
                    self._gc()
                    raise SimTimeoutError(
                        f"ZIAPITimeoutException: timeout during {name} (simulated timeout)"
                    )
                self._wait(f.delay_s)
        self._gc()

    def _gc(self) -> None:
        self.faults = [f for f in self.faults if not (f.kind in _COUNTED and f.count == 0)]

    def _hit(self, kind: str, name: str) -> None:
        self.log.append((kind, name, self.hf2.clock.now()))

    def _wait(self, delay_s: float) -> None:
        clock = self.hf2.clock
        if clock.simulated:
            clock.sleep(delay_s)
        else:
            time.sleep(delay_s)

    def _attachments(self, device: str | None) -> list[tuple[int, Attachment]]:
        return [
            (i, a)
            for i, a in enumerate(self.hf2.attachments)
            if device is None or a.die.params.device_id == device
        ]

    def _start(self, f: Fault, name: str) -> None:
        """A fault becomes active before call ``name``: apply the state ones."""
        if f.kind in _COUNTED:
            return
        self._hit(f.kind, name)
        if f.kind == "drop":
            self.dropped = True
            return
        hf2 = self.hf2
        hf2.advance()  # the physics up to now, then the fault from now on
        if f.kind == "pull_in":
            for _, att in self._attachments(f.device):
                att.die.stick("fault injection: pull-in (the plate snapped to its electrode)")
        elif f.kind == "pll_unlock":
            for ai, att in self._attachments(f.device):
                if att.input != DETACHED_INPUT:
                    self._detached[ai] = att.input
                    att.input = DETACHED_INPUT
        elif f.kind == "input_overload":
            wired = {inp for inp in self._detached.values()}
            wired |= {a.input for a in hf2.attachments if a.input != DETACHED_INPUT}
            inputs = sorted(wired) if f.input is None else [f.input]
            for i in inputs:
                self._overloaded.add(i)
                hf2.overload_held.add(i)
                hf2.nodes.values[f"status/flags/adcclip/{i}"] = 1
            for eng in hf2.demods:
                if "emit" not in eng.__dict__:
                    eng.emit = self._saturating(eng.index, eng.emit)  # type: ignore[method-assign]

    # ------------------------------------------------------------------ saturation
    def full_scale_rms_v(self, input: int) -> float:
        """What a saturated demodulator of ``input`` reads: the input range's rms."""
        return float(self.hf2.nodes.values[f"sigins/{input}/range"]) / math.sqrt(2.0)

    def saturate_z(self, d: int, z: np.ndarray) -> np.ndarray:
        """Demodulator ``d``'s complex output, saturated when its input is overloaded."""
        inp = int(self.hf2.nodes.values[f"demods/{d}/adcselect"])
        if inp not in self._overloaded:
            return z
        mag = self.full_scale_rms_v(inp)
        return np.asarray(mag * np.exp(1j * np.angle(z)))

    def saturate_sample(self, d: int, sample: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """A ``getSample`` record of demodulator ``d``, saturated when its input is."""
        z = self.saturate_z(d, sample["x"] + 1j * sample["y"])
        out = dict(sample)
        out["x"], out["y"], out["phase"] = z.real.copy(), z.imag.copy(), np.angle(z)
        return out

    def _saturating(self, d: int, emit: Callable[..., None]) -> Callable[..., None]:
        def emit_saturated(
            t0_s: float, dt_s: float, y: np.ndarray, freq_hz: Any, **kwargs: Any
        ) -> None:
            emit(t0_s, dt_s, self.saturate_z(d, np.asarray(y)), freq_hz, **kwargs)

        return emit_saturated
