"""A simulated Aerotech Soloist HLe with its ARMS-200 rate table, served on loopback TCP.

An independent implementation of the Soloist ASCII interface (it shares no code with the
driver): one command per LF-terminated line, one reply line per command — status character
(``%`` success, ``!`` invalid, ``#`` axis fault, ``$`` command timeout) then data.

Commands understood (case-insensitive; empty parentheses and an ``X``/``@0`` axis argument
accepted on the queries)::

    ENABLE  DISABLE  HOME  ABORT  ACKNOWLEDGEALL  FAULTACK
    FREERUN F<v>  |  FREERUN X <v>  |  FREERUN X F<v>  |  FREERUN X STOP
    MOVEINC D<d> [F<v>]   MOVEABS D<p> [F<v>]
    SETPARM n, v  |  SETPARM(n, v)     GETPARM(n)     (102 speed, 103 ramp rate)
    AXISSTATUS()  AXISFAULT()  PFBKPROG()  PFBK  VFBK  PCMD  VCMD

Behaviour:

* every state is a function of ``clock.now()`` (a :class:`~labgyro.core.SimClock` or a
  :class:`~labgyro.core.WallClock`); the server never waits on simulated time;
* FREERUN ramps at the ramp rate (parameter 103) to the commanded velocity (trapezoid); DISABLE,
  ABORT and faults bring the table to rest at the hardware deceleration ``hw_decel_dps2``;
* HOME answers at once (the real controller may answer only when done) and moves forward to
  the next home marker (angle ≡ 0 mod 360°) at ``home_speed_dps``; the HOMING bit is set until
  it arrives, then HOMED, and the position feedback reads 0 there;
* motion on a disabled axis, during homing, above the controller's own ``max_rate_dps`` or
  ``max_accel_dps2``, or of an unknown command answers ``!``; while a fault is latched, ENABLE,
  HOME, FREERUN, MOVE* and SETPARM answer ``#`` (queries, DISABLE, ABORT and the acknowledge
  answer normally) until ACKNOWLEDGEALL/FAULTACK;
* the velocity feedback carries white noise (``noise_dps``, from the Generator passed in); the
  true rate (:meth:`SimSoloist.rate_dps`) carries the ripple, not the noise.

AXISSTATUS bits: 0 enabled, 1 homed, 2 in position, 3 move active, 14 homing, 31 e-stop.
AXISFAULT bits: 0 position error, 1 over-current, 6 amplifier, 11 e-stop.
"""

from __future__ import annotations

import math
import re
import socket
from dataclasses import dataclass
from typing import overload

import numpy as np

from labgyro.core import Clock
from sim_backend._lineserver import LineServer
from sim_backend.aerotech._table import FloatArray, TableProfile

__all__ = ["AXIS_FAULTS", "LINK_FAULTS", "SimSoloist"]

ST_ENABLED = 1 << 0
ST_HOMED = 1 << 1
ST_IN_POSITION = 1 << 2
ST_MOVE_ACTIVE = 1 << 3
ST_HOMING = 1 << 14
ST_ESTOP = 1 << 31

AXIS_FAULTS = {
    "position_error": 1 << 0,
    "overcurrent": 1 << 1,
    "amplifier": 1 << 6,
    "estop": 1 << 11,
}
LINK_FAULTS = ("drop_connection", "garbled", "no_reply", "delay", "command_timeout")

PARM_SPEED = 102
PARM_RAMP_RATE = 103

_NUM = r"([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)"
_RE_SIMPLE = re.compile(
    r"^(ENABLE|DISABLE|HOME|ABORT|ACKNOWLEDGEALL|FAULTACK|AXISSTATUS|AXISFAULT|PFBKPROG|PFBK|"
    r"VFBK|PCMD|VCMD)\s*(?:\(\s*(?:X|@0)?\s*\))?$"
)
_RE_FREERUN = re.compile(r"^FREERUN\s*(?:X\s*)?(?:F\s*)?" + _NUM + r"$")
_RE_FREERUN_STOP = re.compile(r"^FREERUN\s*(?:X\s*)?STOP$")
_RE_MOVE = re.compile(
    r"^(MOVEINC|MOVEABS)\s*(?:X\s*)?(?:D\s*)?" + _NUM + r"(?:\s*(?:X?F)\s*" + _NUM + r")?$"
)
_RE_SETPARM = re.compile(r"^SETPARM\s*\(?\s*(\d+)\s*,\s*" + _NUM + r"\s*\)?$")
_RE_GETPARM = re.compile(r"^GETPARM\s*\(\s*(\d+)\s*\)$")

_OK, _INVALID, _FAULT, _TIMEOUT = 0, 1, 2, 3


@dataclass
class _LinkFault:
    kind: str
    remaining: int
    delay_s: float
    execute: bool


class SimSoloist(LineServer):
    """Soloist ASCII server on 127.0.0.1 over a simulated ARMS-200 table.

    Parameters
    ----------
    clock : Clock
        The simulation's clock; every state is a function of ``clock.now()``.
    rng : numpy.random.Generator, optional
        Source of the feedback noise (``default_rng(0)`` when omitted).
    host, port : str, int
        Where to listen; port 0 lets the OS choose (see :attr:`address`).
    max_rate_dps, max_accel_dps2 : float
        The controller's own limits (above them it answers ``!``).
    ramp_rate_dps2 : float
        Initial value of the ramp-rate parameter (103).
    hw_decel_dps2 : float
        Deceleration of DISABLE, ABORT and faults.
    home_speed_dps : float
        Speed of the homing move (also the initial speed parameter 102).
    ripple_amplitude_dps, ripple_freq_hz : float
        Rate ripple while moving.
    noise_dps : float
        Standard deviation of the white noise on the velocity feedback.
    reply_chars : str
        The four status characters: success, invalid, fault, timeout.
    """

    name = "sim-soloist"
    recv_bytes = 4096
    quickack = False
    recv_timeout_s = None  # a blocking receive: a table poll's queries cost less CPU

    def __init__(
        self,
        clock: Clock,
        *,
        rng: np.random.Generator | None = None,
        host: str = "127.0.0.1",
        port: int = 0,
        max_rate_dps: float = 1500.0,
        max_accel_dps2: float = 1000.0,
        ramp_rate_dps2: float = 100.0,
        hw_decel_dps2: float = 500.0,
        home_speed_dps: float = 20.0,
        ripple_amplitude_dps: float = 0.01,
        ripple_freq_hz: float = 10.0,
        noise_dps: float = 0.002,
        reply_chars: str = "%!#$",
    ) -> None:
        if len(reply_chars) != 4 or len(set(reply_chars)) != 4:
            raise ValueError(f"reply_chars must be four distinct characters, got {reply_chars!r}")
        for label, value in (
            ("max_rate_dps", max_rate_dps),
            ("max_accel_dps2", max_accel_dps2),
            ("ramp_rate_dps2", ramp_rate_dps2),
            ("hw_decel_dps2", hw_decel_dps2),
            ("home_speed_dps", home_speed_dps),
        ):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{label} must be finite and > 0, got {value}")
        if not (math.isfinite(noise_dps) and noise_dps >= 0):
            raise ValueError(f"noise_dps must be finite and >= 0, got {noise_dps}")
        self.clock = clock
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.max_rate_dps = float(max_rate_dps)
        self.max_accel_dps2 = float(max_accel_dps2)
        self.hw_decel_dps2 = float(hw_decel_dps2)
        self.home_speed_dps = float(home_speed_dps)
        self.noise_dps = float(noise_dps)
        self.reply_chars = reply_chars
        self.profile = TableProfile(ripple_amplitude_dps, ripple_freq_hz)
        self.params: dict[int, float] = {
            PARM_SPEED: float(home_speed_dps),
            PARM_RAMP_RATE: float(ramp_rate_dps2),
        }
        self.log: list[tuple[float, str]] = []  # (clock time, line as received, without LF)
        self.connections = 0  # connections accepted so far
        self._init_server(host, port)
        self._enabled = False
        self._homed = False
        self._fault = 0
        self._estop_input = False
        self._homing_until: float | None = None
        self._home_offset_deg = 0.0
        self._pending_offset_deg = 0.0
        self._link_faults: list[_LinkFault] = []

    # ------------------------------------------------------------------ server
    def _handle(self, conn: socket.socket, raw: bytes) -> bool:
        """Answer one command line; False when the connection must end."""
        line = raw.decode("ascii", errors="replace")
        text = line.strip()
        with self._lock:
            self.log.append((self.clock.now(), line))
            link = self._take_link_fault()
            if link is not None and link.kind == "drop_connection":
                if link.execute:
                    self._execute(text)
                return False
            if link is not None and link.kind == "command_timeout":
                status, data = _TIMEOUT, ""
            else:
                status, data = self._execute(text)
        if link is not None and link.kind == "no_reply":
            return True
        reply = self.reply_chars[status] + data
        if link is not None and link.kind == "garbled":
            reply = _bad_char(self.reply_chars) + reply[1:]
        if link is not None and link.kind == "delay" and self._stop.wait(link.delay_s):
            return False  # closing
        try:
            conn.sendall(reply.encode("ascii") + b"\n")
        except OSError:
            return False
        return True

    def _take_link_fault(self) -> _LinkFault | None:
        if not self._link_faults:
            return None
        head = self._link_faults[0]
        head.remaining -= 1
        if head.remaining <= 0:
            self._link_faults.pop(0)
        return head

    # ------------------------------------------------------------------ fault injection
    def inject_fault(
        self, kind: str, *, count: int = 1, delay_s: float = 1.0, execute: bool = False
    ) -> None:
        """Inject a fault.

        Parameters
        ----------
        kind : str
            Axis faults, at once: ``"position_error"``, ``"estop"`` (also sets the e-stop
            status bit), ``"overcurrent"``, ``"amplifier"`` — the axis is disabled, the table
            decelerates at ``hw_decel_dps2`` and the fault word is latched until acknowledged.
            Link faults, on the next ``count`` commands (queued in order):
            ``"drop_connection"`` (the client socket is closed instead of replying; the command
            runs first when ``execute``), ``"garbled"`` (bad status character),
            ``"no_reply"`` (the command runs, its reply is swallowed), ``"delay"`` (the reply
            is held ``delay_s`` of wall time), ``"command_timeout"`` (``$``, not executed).
        count : int
            Number of commands a link fault affects.
        delay_s : float
            Wall-time hold of ``"delay"``.
        execute : bool
            ``"drop_connection"`` only: run the command before dropping.
        """
        with self._lock:
            if kind in AXIS_FAULTS:
                self._latch_fault(AXIS_FAULTS[kind], estop=kind == "estop")
            elif kind in LINK_FAULTS:
                if count < 1:
                    raise ValueError(f"count must be >= 1, got {count}")
                self._link_faults.append(_LinkFault(kind, int(count), float(delay_s), execute))
            else:
                known = ", ".join((*AXIS_FAULTS, *LINK_FAULTS))
                raise ValueError(f"unknown fault {kind!r} (known: {known})")

    def clear_link_faults(self) -> None:
        """Forget pending link faults."""
        with self._lock:
            self._link_faults.clear()

    def _latch_fault(self, bits: int, *, estop: bool = False) -> None:
        now = self.clock.now()
        self._update(now)
        self._fault |= bits
        if estop:
            self._estop_input = True
        self._enabled = False
        self._brake(now)

    def _brake(self, now: float) -> None:
        """Cancel homing and moves; decelerate to rest at the hardware deceleration."""
        self._homing_until = None
        if self.profile.moving(now):
            self.profile.ramp_to(now, 0.0, self.hw_decel_dps2)

    # ------------------------------------------------------------------ physics, public
    @overload
    def rate_dps(self, t_s: float) -> float: ...
    @overload
    def rate_dps(self, t_s: FloatArray) -> FloatArray: ...
    def rate_dps(self, t_s: float | FloatArray) -> float | FloatArray:
        """True table rate (°/s) at ``t_s`` (clock seconds): the gyro's input."""
        with self._lock:
            return self.profile.rate(t_s)

    @overload
    def position_deg(self, t_s: float) -> float: ...
    @overload
    def position_deg(self, t_s: FloatArray) -> FloatArray: ...
    def position_deg(self, t_s: float | FloatArray) -> float | FloatArray:
        """True table angle (deg) since the start, never re-zeroed (homing only moves the
        position feedback's origin)."""
        with self._lock:
            return self.profile.position(t_s)

    @overload
    def profile_rate_dps(self, t_s: float) -> float: ...
    @overload
    def profile_rate_dps(self, t_s: FloatArray) -> FloatArray: ...
    def profile_rate_dps(self, t_s: float | FloatArray) -> float | FloatArray:
        """Deterministic velocity profile (°/s), without ripple."""
        with self._lock:
            return self.profile.profile_rate(t_s)

    def set_ripple(self, amplitude_dps: float, freq_hz: float) -> None:
        """Set the rate ripple (applies to the whole time line)."""
        with self._lock:
            self.profile.set_ripple(amplitude_dps, freq_hz)

    def status_word(self) -> int:
        """AXISSTATUS at ``clock.now()``."""
        with self._lock:
            now = self.clock.now()
            self._update(now)
            moving = self.profile.moving(now)
            homing = self._homing_until is not None
            word = 0
            if self._enabled:
                word |= ST_ENABLED
                if not moving and not homing:
                    word |= ST_IN_POSITION
            if self._homed:
                word |= ST_HOMED
            if moving:
                word |= ST_MOVE_ACTIVE
            if homing:
                word |= ST_HOMING
            if self._estop_input:
                word |= ST_ESTOP
            return word

    def fault_word(self) -> int:
        """AXISFAULT (latched faults)."""
        with self._lock:
            return self._fault

    @property
    def enabled(self) -> bool:
        """Axis enabled."""
        with self._lock:
            return self._enabled

    def feedback_position_deg(self) -> float:
        """What PFBKPROG answers now: the angle from the home position."""
        with self._lock:
            now = self.clock.now()
            self._update(now)
            return self.profile.position(now) - self._home_offset_deg

    # ------------------------------------------------------------------ commands
    def _update(self, now: float) -> None:
        if self._homing_until is not None and now >= self._homing_until:
            self._homing_until = None
            self._homed = True
            self._home_offset_deg = self._pending_offset_deg

    def _execute(self, text: str) -> tuple[int, str]:
        now = self.clock.now()
        self._update(now)
        cmd = text.upper()
        if m := _RE_SIMPLE.match(cmd):
            return self._simple(m.group(1), now)
        if m := _RE_FREERUN.match(cmd):
            return self._freerun(float(m.group(1)), now)
        if _RE_FREERUN_STOP.match(cmd):
            return self._freerun(0.0, now)
        if m := _RE_MOVE.match(cmd):
            speed = float(m.group(3)) if m.group(3) is not None else None
            return self._move(m.group(1), float(m.group(2)), speed, now)
        if m := _RE_SETPARM.match(cmd):
            return self._setparm(int(m.group(1)), float(m.group(2)))
        if m := _RE_GETPARM.match(cmd):
            n = int(m.group(1))
            return (_OK, f"{self.params[n]:.6f}") if n in self.params else (_INVALID, "")
        return _INVALID, ""

    def _simple(self, name: str, now: float) -> tuple[int, str]:
        if name == "ENABLE":
            if self._fault:
                return _FAULT, ""
            self._enabled = True
        elif name == "DISABLE":
            self._enabled = False
            self._brake(now)
        elif name == "ABORT":
            self._brake(now)
        elif name == "HOME":
            return self._home(now)
        elif name in ("ACKNOWLEDGEALL", "FAULTACK"):
            self._fault = 0
            self._estop_input = False
        elif name == "AXISSTATUS":
            return _OK, str(self.status_word())
        elif name == "AXISFAULT":
            return _OK, str(self._fault)
        elif name in ("PFBKPROG", "PFBK"):
            return _OK, f"{self.profile.position(now) - self._home_offset_deg:.6f}"
        elif name == "VFBK":
            noise = float(self.rng.normal(0.0, self.noise_dps)) if self.noise_dps > 0 else 0.0
            return _OK, f"{self.profile.rate(now) + noise:.6f}"
        elif name == "PCMD":
            return _OK, f"{self.profile.state(now)[0] - self._home_offset_deg:.6f}"
        elif name == "VCMD":
            return _OK, f"{self.profile.state(now)[1]:.6f}"
        return _OK, ""

    def _motion_refusal(self, now: float) -> int | None:
        if self._fault:
            return _FAULT
        if not self._enabled or self._homing_until is not None:
            return _INVALID
        return None

    def _freerun(self, rate: float, now: float) -> tuple[int, str]:
        if (refusal := self._motion_refusal(now)) is not None:
            return refusal, ""
        if not math.isfinite(rate) or abs(rate) > self.max_rate_dps:
            return _INVALID, ""
        self.profile.ramp_to(now, rate, self.params[PARM_RAMP_RATE])
        return _OK, ""

    def _move(self, kind: str, value: float, speed: float | None, now: float) -> tuple[int, str]:
        if (refusal := self._motion_refusal(now)) is not None:
            return refusal, ""
        v = self.params[PARM_SPEED] if speed is None else speed
        if self.profile.moving(now) or not (0 < v <= self.max_rate_dps):
            return _INVALID, ""
        here = self.profile.position(now) - self._home_offset_deg
        dist = value if kind == "MOVEINC" else value - here
        self.profile.move_by(now, dist, v, self.params[PARM_RAMP_RATE])
        return _OK, ""

    def _home(self, now: float) -> tuple[int, str]:
        if (refusal := self._motion_refusal(now)) is not None:
            return refusal, ""
        if self.profile.moving(now):
            return _INVALID, ""
        dist = (-self.profile.position(now)) % 360.0
        end = self.profile.move_by(
            now, dist, self.home_speed_dps, min(self.params[PARM_RAMP_RATE], self.max_accel_dps2)
        )
        self._homed = False
        self._homing_until = end
        self._pending_offset_deg = self.profile.position(end)
        return _OK, ""

    def _setparm(self, n: int, value: float) -> tuple[int, str]:
        if self._fault:
            return _FAULT, ""
        limit = {PARM_SPEED: self.max_rate_dps, PARM_RAMP_RATE: self.max_accel_dps2}.get(n)
        if limit is None or not (math.isfinite(value) and 0 < value <= limit):
            return _INVALID, ""
        self.params[n] = value
        return _OK, ""


def _bad_char(chars: str) -> str:
    for c in "?&*~":
        if c not in chars:
            return c
    return "\x7f"
