"""A simulated N9010A EXA signal analyzer: a SCPI server on loopback whose spectrum is the
simulated bench's physics.

What the analyzer sees
----------------------
:class:`HF2InputSpectrum` is the signal at one HF2 signal input: the HF2TA output voltage
``G · i(t)`` (G = ``currentgain × voltagegain``), read as power into 50 Ω. The port current is
the sum, over every die wired to that input, of the current lines of the die's **steady state
under its present drive** (``GyroModel.steady_state`` at the die's rate, then
``GyroModel.current_lines`` / ``evaluate_lines``: 1ω feedthrough, 3ω and 5ω motional current,
mixing products) — the line machinery the HF2 demodulators use, read out independently. A
line of two-sided coefficient ``c`` (A) has rms voltage ``√2 G |c|`` and power
``2 G² |c|² / 50 Ω`` (W); a die stuck after pull-in carries only its feedthrough. The noise
floor is the HF2's own detection noise (:class:`~sim_backend.HF2Noise`: HF2TA Johnson and
input-voltage noise, HF2 input noise), one-sided ``S_v(f)`` V²/Hz → ``S_v / 50`` W/Hz.

How it is displayed
-------------------
Each trace point at ``f`` (``points`` evenly over ``center ± span/2``) holds the power through
a Gaussian resolution filter of 3-dB bandwidth RBW: every line contributes
``P · exp(−4 ln2 (f − f_line)² / RBW²)`` and the noise ``S(f) · ENBW`` with the Gaussian's
noise bandwidth ``ENBW = RBW · sqrt(π / (4 ln 2)) ≈ 1.065 RBW``. The detector is an RMS
(power) average of ``averages`` independent samples of ``|a + n|²`` (line amplitude ``a``,
circular Gaussian noise ``n``; drawn as the noncentral χ² that average is, one draw per
point), so the floor fluctuates by about ``4.3 / sqrt(averages)`` dB
and a line reads ``P_line + P_noise``. The RBW snaps to the EXA's steps (1 Hz to 3 MHz in
E24 steps, then 4, 5, 6, 8 MHz). A sweep takes no simulated time (the server never waits on
the bench clock): wait for the bench to settle before triggering it.

SCPI understood (long or short forms, any case, optional ``SENSe``/``IMMediate``/
``RESolution``/``DATA``/``NEXT`` nodes, ``;``-separated commands, frequency suffixes
HZ/KHZ/MHZ/GHZ)::

    *IDN? *OPC? *OPC *WAI *CLS *RST *ESR?
    [:SENS]:FREQ:CENT[?]  :FREQ:SPAN[?]  :FREQ:STAR?  :FREQ:STOP?
    [:SENS]:BAND|BWID[:RES][?]   [:SENS]:SWE:POIN[?]   [:SENS]:SWE:TIME?
    :INIT:CONT ON|OFF|1|0[?]   :INIT[:IMM]
    :CALC:MARK<n>:MAX   :CALC:MARK<n>:X?   :CALC:MARK<n>:Y?   :CALC:MARK<n>:STAT[?]
    :FORM[:DATA] ASC|ASCii|REAL,32[?]   :FORM:BORD NORM|SWAP[?]
    :TRAC[:DATA]? TRACE1     :UNIT:POW DBM[?]     :SYST:ERR[:NEXT]?

Errors go to the error queue (``-113,"Undefined header"``, ``-222,"Data out of range"``, ...),
read by ``:SYST:ERR?``; a query that fails sends no reply (the client times out), as an
instrument does.
"""

from __future__ import annotations

import math
import re
import socket
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from labgyro.core import Clock
from sim_backend._gyro import SteadyState
from sim_backend._lineserver import LineServer
from sim_backend.zi import SimHF2LI

__all__ = [
    "ENBW_PER_RBW",
    "LINK_FAULTS",
    "RBW_STEPS_HZ",
    "HF2InputSpectrum",
    "SimEXA",
    "SpectralLine",
    "SpectrumSource",
    "gaussian_response",
    "snap_rbw_hz",
]

LOAD_OHM = 50.0
#: Noise bandwidth of a Gaussian filter per unit of its 3-dB bandwidth.
ENBW_PER_RBW = math.sqrt(math.pi / (4.0 * math.log(2.0)))
#: E24 mantissas × 10: the EXA's RBW steps of about 10 % (1 Hz to 3 MHz, then 4, 5, 6, 8 MHz)
_E24_X10 = (10, 11, 12, 13, 15, 16, 18, 20, 22, 24, 27, 30, 33, 36, 39, 43, 47, 51, 56, 62, 68)
_E24_X10_TOP = (75, 82, 91)
_DECADES = [m * 10.0**e for e in range(7) for m in (*_E24_X10, *_E24_X10_TOP)]
RBW_STEPS_HZ = tuple(
    sorted({round(x / 10, 6) for x in _DECADES if x <= 3e7} | {4e6, 5e6, 6e6, 8e6})
)
MAX_POINTS = 40001
LINK_FAULTS = ("no_reply", "drop_connection", "garbled", "delay")
_FLOOR_W = 1e-23  # -200 dBm: what an empty, noiseless trace shows


def snap_rbw_hz(rbw_hz: float) -> float:
    """The EXA resolution bandwidth nearest (in log) to ``rbw_hz``."""
    steps = np.array(RBW_STEPS_HZ)
    return float(steps[int(np.argmin(np.abs(np.log(steps) - math.log(rbw_hz))))])


def gaussian_response(df_hz: np.ndarray, rbw_hz: float) -> np.ndarray:
    """Power response of the Gaussian RBW filter at offset ``df_hz`` (−3 dB at ±RBW/2)."""
    return np.asarray(np.exp(-4.0 * math.log(2.0) * (np.asarray(df_hz) / rbw_hz) ** 2))


class _Unhandled:
    """The sentinel of a command group that does not know a header."""


UNHANDLED = _Unhandled()


@dataclass(frozen=True)
class SpectralLine:
    """One line of the signal: frequency, two-sided voltage coefficient, power into 50 Ω."""

    freq_hz: float
    coefficient_v: complex

    @property
    def rms_v(self) -> float:
        """RMS voltage of the line: √2 |c|."""
        return math.sqrt(2.0) * abs(self.coefficient_v)

    @property
    def power_w(self) -> float:
        """Power into 50 Ω: V_rms² / 50."""
        return self.rms_v**2 / LOAD_OHM

    @property
    def power_dbm(self) -> float:
        """Power in dBm (−inf for a null line)."""
        p = self.power_w
        return 10.0 * math.log10(p / 1e-3) if p > 0 else -math.inf


class SpectrumSource(Protocol):
    """What the analyzer looks at."""

    def lines(self) -> list[SpectralLine]:
        """The lines of the signal now (positive frequencies)."""
        ...

    def noise_psd_w_per_hz(self, freq_hz: np.ndarray) -> np.ndarray:
        """One-sided noise power density into 50 Ω at ``freq_hz`` (W/Hz)."""
        ...


class HF2InputSpectrum:
    """The signal at HF2 signal input ``input`` of a simulated HF2LI (see the module doc).

    Parameters
    ----------
    hf2 : SimHF2LI
        The simulated lock-in (its attachments, HF2TA gains, noise model).
    input : int
        The HF2 signal input the analyzer is tapped on.
    advance : bool
        Bring the HF2 simulation up to the clock's now before reading (the dies' contact
        state, rate and temperature follow the bench). The server thread then runs the
        physics: fine while the only client waits for the reply (a procedure), which is the
        simulated-time bench; a real-time bench with other clients passes False.
    """

    def __init__(self, hf2: SimHF2LI, input: int = 0, *, advance: bool = True) -> None:
        if input not in (0, 1):
            raise ValueError(f"HF2 signal input must be 0 or 1, got {input!r}")
        self.hf2 = hf2
        self.input = int(input)
        self.advance = advance
        self._lines_memo: tuple[tuple[Any, ...], list[SpectralLine]] | None = None

    def steady_states(self) -> list[SteadyState]:
        """Steady state of every die wired to the input, under its present drive."""
        if self.advance:
            self.hf2.advance()
        return self._steady_states()

    def _inputs_key(self) -> tuple[Any, ...]:
        """Everything :meth:`lines` is a function of: the gain, the oscillators, and each
        wired die's model (the object: a die makes a new one when its parameters change,
        and it is held here, so compared by identity), drives, rate and contact."""
        hf2 = self.hf2
        key: list[Any] = [hf2.transimpedance_v_per_a(self.input), len(hf2.oscs)]
        for att in hf2.attachments:
            if att.input == self.input:
                drives = tuple(sorted(hf2.die_drives(att).items()))
                die = att.die
                key.append((att, die.model, drives, die.rate_dps, die.contact))
        return tuple(key)

    def _steady_states(self) -> list[SteadyState]:
        hf2 = self.hf2
        out: list[SteadyState] = []
        for att in hf2.attachments:
            if att.input != self.input:
                continue
            drives = hf2.die_drives(att)
            die = att.die
            model = die.model
            if die.contact:  # stuck on the electrode: no motion, contact capacitance
                u, _ = model.static_state(drives, contact=True)
                x = np.zeros((len(model.tones()), 2), dtype=complex)
                out.append(SteadyState(model, dict(drives), u, x, True))
            else:
                out.append(model.steady_state(drives, rate_dps=die.rate_dps))
        return out

    def lines(self) -> list[SpectralLine]:
        """Lines of ``G · i(t)`` at the input, equal frequencies summed (coherently).

        Computed again only when what they are a function of changed (:meth:`_inputs_key`):
        a spectrum's six sweeps at one working point solve its steady state once."""
        if self.advance:
            self.hf2.advance()
        key = self._inputs_key()
        memo = self._lines_memo
        if memo is None or memo[0] != key:
            memo = self._lines_memo = (key, self._lines())
        return list(memo[1])

    def _lines(self) -> list[SpectralLine]:
        gain = self.hf2.transimpedance_v_per_a(self.input)
        freqs: list[float] = []
        coefs: list[complex] = []
        if gain == 0.0:
            return []
        n_osc = len(self.hf2.oscs)
        for ss in self._steady_states():
            model = ss.model
            lines = model.current_lines(ss.drives, n_osc)
            if not lines:
                continue
            vals = model.evaluate_lines(lines, ss.x, ss.u_static)
            for ln, v in zip(lines, vals, strict=True):
                c = complex(v) * gain
                for k, f in enumerate(freqs):
                    if abs(f - ln.freq_hz) <= 1e-9 * max(f, 1.0):
                        coefs[k] += c
                        break
                else:
                    freqs.append(ln.freq_hz)
                    coefs.append(c)
        return [
            SpectralLine(f, c) for f, c in sorted(zip(freqs, coefs, strict=True)) if abs(c) > 0.0
        ]

    def noise_psd_w_per_hz(self, freq_hz: np.ndarray) -> np.ndarray:
        """The HF2 detection chain's noise (HF2Noise) at the input, into 50 Ω."""
        f = np.asarray(freq_hz, dtype=float)
        # S_v(f) = a + b f² (white terms plus the TA voltage noise through the port
        # capacitance): evaluated from the simulator's own density at two frequencies
        a = self.hf2._noise_psd_v2_per_hz(self.input, 0.0)
        b = self.hf2._noise_psd_v2_per_hz(self.input, 1e6) - a
        return np.asarray((a + b * (f / 1e6) ** 2) / LOAD_OHM)


# ---------------------------------------------------------------------- SCPI parsing
_MNEMONICS = {
    # short form -> long form (upper case); a token matches either, with a numeric suffix
    "SENS": "SENSE",
    "FREQ": "FREQUENCY",
    "CENT": "CENTER",
    "SPAN": "SPAN",
    "STAR": "START",
    "STOP": "STOP",
    "BAND": "BANDWIDTH",
    "BWID": "BWIDTH",
    "RES": "RESOLUTION",
    "SWE": "SWEEP",
    "POIN": "POINTS",
    "TIME": "TIME",
    "INIT": "INITIATE",
    "CONT": "CONTINUOUS",
    "IMM": "IMMEDIATE",
    "CALC": "CALCULATE",
    "MARK": "MARKER",
    "MAX": "MAXIMUM",
    "X": "X",
    "Y": "Y",
    "STAT": "STATE",
    "FORM": "FORMAT",
    "DATA": "DATA",
    "BORD": "BORDER",
    "TRAC": "TRACE",
    "SYST": "SYSTEM",
    "ERR": "ERROR",
    "NEXT": "NEXT",
    "UNIT": "UNIT",
    "POW": "POWER",
}
_OPTIONAL_LAST = {"IMM", "RES", "DATA", "NEXT"}
_TOKEN = re.compile(r"^([A-Za-z]+?)(\d*)$")
_NUMBER = re.compile(
    r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(HZ|KHZ|MHZ|GHZ|MAHZ)?\s*$", re.IGNORECASE
)
_SUFFIX = {None: 1.0, "HZ": 1.0, "KHZ": 1e3, "MHZ": 1e6, "MAHZ": 1e6, "GHZ": 1e9}


class _ScpiError(Exception):
    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message


def _node(token: str) -> tuple[str, str]:
    """(short form, numeric suffix) of a header token, or -113 Undefined header."""
    m = _TOKEN.match(token)
    if m is None:
        raise _ScpiError(-113, "Undefined header")
    word, suffix = m.group(1).upper(), m.group(2)
    for short, long in _MNEMONICS.items():
        if word in (short, long):
            return short, suffix
    raise _ScpiError(-113, "Undefined header")


def _canonical(path: list[str]) -> tuple[str, str]:
    """Header tokens → (key of short forms without optional nodes, marker number)."""
    nodes = [_node(t) for t in path if t]
    if not nodes:
        raise _ScpiError(-113, "Undefined header")
    if nodes[0][0] == "SENS":
        nodes = nodes[1:]
    marker = ""
    shorts: list[str] = []
    for short, suffix in nodes:
        if short == "MARK":
            marker = suffix or "1"
        elif suffix:
            raise _ScpiError(-114, "Header suffix out of range")
        shorts.append(short)
    while len(shorts) > 1 and shorts[-1] in _OPTIONAL_LAST:
        shorts.pop()
    if shorts == ["BWID"]:
        shorts = ["BAND"]
    return ":".join(shorts), marker


def _parse_number(text: str) -> float:
    m = _NUMBER.match(text)
    if m is None:
        raise _ScpiError(-104, "Data type error")
    value = float(m.group(1)) * _SUFFIX[m.group(2).upper() if m.group(2) else None]
    if not math.isfinite(value):
        raise _ScpiError(-222, "Data out of range")
    return value


def _nr3(value: float) -> str:
    """A number as the EXA prints it: ``+4.01890000000E+04``."""
    return f"{value:+.11E}"


@dataclass
class _LinkFault:
    kind: str
    remaining: int
    delay_s: float


@dataclass
class _State:
    center_hz: float
    span_hz: float
    rbw_hz: float = 3e6
    points: int = 1001
    continuous: bool = True
    real32: bool = False
    swapped: bool = False
    marker_on: bool = False
    marker_index: int = 0


class SimEXA(LineServer):
    """SCPI server on 127.0.0.1 with the behaviour of an N9010A EXA (module doc).

    Parameters
    ----------
    clock : Clock
        The bench clock (time stamps of the command log only).
    source : SpectrumSource
        What the analyzer looks at (:class:`HF2InputSpectrum` on the simulated bench).
    rng : numpy.random.Generator, optional
        Source of the detector noise (``default_rng(0)`` when omitted).
    host, port : str, int
        Where to listen; port 0 lets the OS choose (see :attr:`address`, :attr:`resource`).
    max_freq_hz : float
        Top of the frequency range (option 526: 26.5 GHz); the preset shows it all.
    averages : int
        Power samples averaged per trace point (RMS detector).
    identity : str
        The ``*IDN?`` reply.
    """

    name = "sim-exa"
    recv_bytes = 65536
    quickack = True

    def __init__(
        self,
        clock: Clock,
        source: SpectrumSource,
        *,
        rng: np.random.Generator | None = None,
        host: str = "127.0.0.1",
        port: int = 0,
        max_freq_hz: float = 26.5e9,
        averages: int = 16,
        identity: str = "Agilent Technologies,N9010A,MY00000000,A.14.16",
    ) -> None:
        if not (math.isfinite(max_freq_hz) and max_freq_hz > 10.0):
            raise ValueError(f"max_freq_hz must be > 10 Hz, got {max_freq_hz}")
        if averages < 1:
            raise ValueError(f"averages must be >= 1, got {averages}")
        self.clock = clock
        self.source = source
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.max_freq_hz = float(max_freq_hz)
        self.averages = int(averages)
        self.identity = identity
        self.log: list[tuple[float, str]] = []  # (clock time, line received, without LF)
        self.connections = 0
        self.sweeps = 0  # sweeps computed so far
        #: The lines of the source at the last sweep (what the trace shows).
        self.last_lines: list[SpectralLine] = []
        self._init_server(host, port)
        self._state = self._preset()
        self._errors: list[tuple[int, str]] = []
        self._trace: np.ndarray | None = None  # dBm of the last sweep
        self._trace_freqs: np.ndarray | None = None
        self._link_faults: list[_LinkFault] = []

    def _preset(self) -> _State:
        return _State(center_hz=0.5 * self.max_freq_hz, span_hz=self.max_freq_hz)

    # ------------------------------------------------------------------ server
    @property
    def resource(self) -> str:
        """The VISA resource name of the server (``TCPIP0::127.0.0.1::PORT::SOCKET``)."""
        host, port = self.address
        return f"TCPIP0::{host}::{port}::SOCKET"

    def _handle(self, conn: socket.socket, raw: bytes) -> bool:
        """Execute one program message; False when the connection must end."""
        line = raw.decode("ascii", errors="replace").rstrip("\r")
        with self._lock:
            self.log.append((self.clock.now(), line))
            fault = self._take_link_fault()
            reply = self._execute_message(line)
        if reply is None:
            return True
        if fault is not None:
            if fault.kind == "drop_connection":
                return False
            if fault.kind == "no_reply":
                return True
            if fault.kind == "garbled":
                reply = b"\x15\x80?garbled\x80" + reply[len(reply) // 2 :]
            if fault.kind == "delay" and self._stop.wait(fault.delay_s):
                return False
        try:
            conn.sendall(reply)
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

    def inject_fault(self, kind: str, *, count: int = 1, delay_s: float = 1.0) -> None:
        """Spoil the replies of the next ``count`` program messages that have one.

        ``"no_reply"`` (swallowed), ``"drop_connection"`` (the connection is closed instead),
        ``"garbled"`` (the reply starts with non-ASCII bytes), ``"delay"`` (held ``delay_s``
        of wall time). Messages without a reply do not use up a fault.
        """
        if kind not in LINK_FAULTS:
            raise ValueError(f"unknown fault {kind!r}; one of {LINK_FAULTS}")
        if count < 1:
            raise ValueError(f"count must be >= 1, got {count}")
        with self._lock:
            self._link_faults.append(_LinkFault(kind, int(count), float(delay_s)))

    # ------------------------------------------------------------------ SCPI
    def _execute_message(self, line: str) -> bytes | None:
        """Run every command of a program message; the response message, if any."""
        parts: list[bytes] = []
        prefix: list[str] = []
        for unit in line.split(";"):
            text = unit.strip()
            if not text:
                continue
            try:
                out, prefix = self._execute(text, prefix)
            except _ScpiError as exc:
                self._push_error(exc.code, exc.message)
                return None if not parts else b";".join(parts) + b"\n"
            if out is not None:
                parts.append(out)
        return b";".join(parts) + b"\n" if parts else None

    def _push_error(self, code: int, message: str) -> None:
        if len(self._errors) >= 10:
            self._errors[-1] = (-350, "Queue overflow")
            return
        self._errors.append((code, message))

    def _execute(self, text: str, prefix: list[str]) -> tuple[bytes | None, list[str]]:
        header, _, arg = text.partition(" ")
        arg = arg.strip()
        if header.startswith("*"):
            return self._common(header.upper(), arg), prefix
        query = header.endswith("?")
        header = header.rstrip("?")
        path = header[1:].split(":") if header.startswith(":") else prefix + header.split(":")
        key, marker = _canonical(path)
        new_prefix = path[:-1]
        return self._command(key, marker, query, arg), new_prefix

    def _common(self, header: str, arg: str) -> bytes | None:
        if header == "*IDN?":
            return self.identity.encode("ascii")
        if header == "*OPC?":
            return b"1"
        if header in ("*OPC", "*WAI"):
            return None
        if header == "*CLS":
            self._errors.clear()
            return None
        if header == "*RST":
            self._state = self._preset()
            self._trace = None
            return None
        if header == "*ESR?":
            return b"+0"
        raise _ScpiError(-113, "Undefined header")

    def _command(self, key: str, marker: str, query: bool, arg: str) -> bytes | None:
        if key.startswith("CALC:MARK"):
            return self._marker(key.removeprefix("CALC:MARK").lstrip(":"), marker, query, arg)
        for handler in (self._frequency_command, self._sweep_command, self._io_command):
            reply = handler(key, query, arg)
            if reply is not UNHANDLED:
                return reply  # type: ignore[return-value]
        raise _ScpiError(-113, "Undefined header")

    def _frequency_command(self, key: str, query: bool, arg: str) -> bytes | _Unhandled | None:
        """Center, span, start and stop frequency."""
        s = self._state
        if key == "FREQ:CENT":
            if query:
                return _nr3(s.center_hz).encode()
            s.center_hz = self._bounded(_parse_number(arg), 0.0, self.max_freq_hz)
            self._trace = None
            return None
        if key == "FREQ:SPAN":
            if query:
                return _nr3(s.span_hz).encode()
            span = _parse_number(arg)
            if span == 0.0:
                raise _ScpiError(-221, "Settings conflict;zero span is not simulated")
            s.span_hz = self._bounded(span, 10.0, self.max_freq_hz)
            self._trace = None
            return None
        if key in ("FREQ:STAR", "FREQ:STOP") and query:
            edge = s.center_hz + (0.5 if key.endswith("STOP") else -0.5) * s.span_hz
            return _nr3(edge).encode()
        return UNHANDLED

    def _sweep_command(self, key: str, query: bool, arg: str) -> bytes | _Unhandled | None:
        """Resolution bandwidth, points, sweep time, triggering."""
        s = self._state
        if key == "BAND":
            if query:
                return _nr3(s.rbw_hz).encode()
            rbw = _parse_number(arg)
            if not RBW_STEPS_HZ[0] * 0.5 <= rbw <= RBW_STEPS_HZ[-1] * 1.5:
                raise _ScpiError(-222, "Data out of range")
            s.rbw_hz = snap_rbw_hz(rbw)
            self._trace = None
            return None
        if key == "SWE:POIN":
            if query:
                return str(s.points).encode()
            n = _parse_number(arg)
            if not n.is_integer():
                raise _ScpiError(-104, "Data type error")
            if not 1 <= n <= MAX_POINTS:
                raise _ScpiError(-222, "Data out of range")
            s.points = int(n)
            self._trace = None
            return None
        if key == "SWE:TIME" and query:
            return _nr3(self.sweep_time_s()).encode()
        if key == "INIT:CONT":
            if query:
                return b"1" if s.continuous else b"0"
            s.continuous = self._boolean(arg)
            return None
        if key == "INIT" and not query:
            self._sweep()
            return None
        return UNHANDLED

    def _io_command(self, key: str, query: bool, arg: str) -> bytes | _Unhandled | None:
        """Data format, byte order, trace transfer, error queue, units."""
        s = self._state
        if key == "FORM":
            if query:
                return b"REAL,32" if s.real32 else b"ASC,8"
            fmt = arg.replace(" ", "").upper()
            if fmt in ("REAL,32", "REAL"):
                s.real32 = True
            elif fmt in ("ASC", "ASCII", "ASC,8", "ASCII,8"):
                s.real32 = False
            else:
                raise _ScpiError(-224, "Illegal parameter value")
            return None
        if key == "FORM:BORD":
            if query:
                return b"SWAP" if s.swapped else b"NORM"
            order = arg.upper()
            if order in ("SWAP", "SWAPPED"):
                s.swapped = True
            elif order in ("NORM", "NORMAL"):
                s.swapped = False
            else:
                raise _ScpiError(-224, "Illegal parameter value")
            return None
        if key == "TRAC" and query:
            if arg.upper() not in ("TRACE1", "TRACE", "TRACE1,"):
                raise _ScpiError(-224, "Illegal parameter value")
            return self._trace_block()
        if key == "SYST:ERR" and query:
            if not self._errors:
                return b'+0,"No error"'
            code, message = self._errors.pop(0)
            return f'{code:+d},"{message}"'.encode("ascii")
        if key == "UNIT:POW":
            if query:
                return b"DBM"
            if arg.upper() != "DBM":
                raise _ScpiError(-221, "Settings conflict;only DBM is simulated")
            return None
        return UNHANDLED

    @staticmethod
    def _boolean(arg: str) -> bool:
        a = arg.upper()
        if a in ("ON", "1"):
            return True
        if a in ("OFF", "0"):
            return False
        raise _ScpiError(-224, "Illegal parameter value")

    @staticmethod
    def _bounded(value: float, lo: float, hi: float) -> float:
        if not lo <= value <= hi:
            raise _ScpiError(-222, "Data out of range")
        return value

    def _marker(self, leaf: str, marker: str, query: bool, arg: str) -> bytes | None:
        if marker != "1":
            raise _ScpiError(-114, "Header suffix out of range")  # one marker simulated
        s = self._state
        if leaf == "MAX" and not query:
            trace = self._current_trace()
            s.marker_on = True
            s.marker_index = int(np.argmax(trace))
            return None
        if leaf == "STAT":
            if query:
                return b"1" if s.marker_on else b"0"
            s.marker_on = self._boolean(arg)
            return None
        if leaf in ("X", "Y") and query:
            if not s.marker_on:
                raise _ScpiError(-221, "Settings conflict;marker is off")
            trace = self._current_trace()
            i = min(s.marker_index, trace.size - 1)
            if leaf == "X":
                assert self._trace_freqs is not None
                return _nr3(float(self._trace_freqs[i])).encode()
            return _nr3(float(trace[i])).encode()
        raise _ScpiError(-113, "Undefined header")

    def _trace_block(self) -> bytes:
        trace = self._current_trace()
        s = self._state
        if not s.real32:
            return ",".join(f"{v:.6e}" for v in trace).encode("ascii")
        data = trace.astype("<f4" if s.swapped else ">f4").tobytes()
        n = str(len(data)).encode("ascii")
        return b"#" + str(len(n)).encode("ascii") + n + data

    # ------------------------------------------------------------------ the spectrum
    def frequency_axis(self) -> np.ndarray:
        """Frequencies of the trace points under the present settings (Hz)."""
        s = self._state
        return np.linspace(s.center_hz - 0.5 * s.span_hz, s.center_hz + 0.5 * s.span_hz, s.points)

    def sweep_time_s(self) -> float:
        """Swept-analyzer sweep time ``2 span / RBW²`` (at least 1 ms); reported only."""
        s = self._state
        return max(1e-3, 2.0 * s.span_hz / s.rbw_hz**2)

    def expected_power_w(self, freq_hz: np.ndarray | None = None) -> np.ndarray:
        """Noise-free mean power of every trace point (lines + mean noise), W."""
        f = self.frequency_axis() if freq_hz is None else np.asarray(freq_hz, dtype=float)
        line_w, noise_w = self._components(f, self.source.lines())
        return line_w + noise_w

    def _components(
        self, f: np.ndarray, lines: list[SpectralLine]
    ) -> tuple[np.ndarray, np.ndarray]:
        rbw = self._state.rbw_hz
        line_w = np.zeros(f.size)
        for ln in lines:
            near = np.abs(f - ln.freq_hz) < 6.0 * rbw
            if near.any():
                line_w[near] += ln.power_w * gaussian_response(f[near] - ln.freq_hz, rbw)
        noise_w = self.source.noise_psd_w_per_hz(f) * rbw * ENBW_PER_RBW
        return line_w, noise_w

    def _sweep(self) -> np.ndarray:
        f = self.frequency_axis()
        self.last_lines = self.source.lines()
        line_w, noise_w = self._components(f, self.last_lines)
        power_w = np.maximum(self._detected_w(line_w, noise_w), _FLOOR_W)
        self._trace = 10.0 * np.log10(power_w / 1e-3)
        self._trace_freqs = f
        self.sweeps += 1
        return self._trace

    def _detected_w(self, line_w: np.ndarray, noise_w: np.ndarray) -> np.ndarray:
        """The RMS detector: the mean of ``averages`` samples of ``|a + n|²`` per point.

        With ``|a|² = line_w`` and ``n`` circular Gaussian of power ``noise_w``, each sample
        over ``noise_w / 2`` is a noncentral χ² of 2 degrees of freedom and noncentrality
        ``2 |a|² / noise_w``; their sum over M samples is one of ``2M`` degrees of freedom
        and M times that noncentrality — drawn once per point, not ``2M`` normals."""
        m = self.averages
        half = noise_w / 2.0
        noisy = half > 0.0
        out = np.array(line_w, dtype=float)  # no noise: the line's own power
        if noisy.any():
            h = half[noisy]
            chi2 = self.rng.noncentral_chisquare(2 * m, m * line_w[noisy] / h)
            out[noisy] = h / m * chi2
        return out

    def _current_trace(self) -> np.ndarray:
        """The held trace in single-sweep mode, a fresh sweep in continuous mode."""
        if self._trace is None or self._state.continuous:
            return self._sweep()
        return self._trace

    def state(self) -> dict[str, float | int | bool]:
        """The present settings (for tests and ``labgyro sim serve``)."""
        s = self._state
        return {
            "center_hz": s.center_hz,
            "span_hz": s.span_hz,
            "rbw_hz": s.rbw_hz,
            "points": s.points,
            "continuous": s.continuous,
            "real32": s.real32,
            "swapped": s.swapped,
        }

    def errors(self) -> list[tuple[int, str]]:
        """The error queue (not consumed)."""
        with self._lock:
            return list(self._errors)
