"""Driver of the Zurich Instruments HF2LI lock-in amplifier, on top of zhinst-toolkit.

Everything goes through the toolkit's node tree (``dev.demods[0].harmonic(3)``); the only raw
data-server calls are the ones the toolkit cannot do right:

* ``sigouts/n/range`` is documented as an enumerated integer (0.01/0.1/1/10), so a toolkit
  read truncates 0.1 V to 0 (Qcodes_contrib_drivers issue 138): it is read as a double
  through the data server (:meth:`HF2LI.output_range_v`).
* An HF2LI without the MF option drives signal output 1 from mixer channel 6 and output 2 from
  channel 7 (``sigouts/0/amplitudes/6``, ``sigouts/1/amplitudes/7``); the amplitude and the
  offset are fractions of the output range, and |amplitude| + |offset| must stay <= 1 of it.

Against a real instrument :meth:`HF2LI.open` makes ``Session(host, port, hf2=True)``; on the
simulated bench the station hands it a session over the simulated connection instead.

Links that fail
---------------
Every idempotent read (node values, settings read-backs, a demodulator's latest sample, PLL
and PID status, the sweeper's progress and results) is retried on a *link failure* — a
timeout or a lost connection, as ``zhinst.core.errors.TimeoutError`` / ``ConnectionError``
(or a ``RuntimeError`` whose message says so) — at most :data:`READ_ATTEMPTS` times with
exponential backoff on the station clock (:func:`labgyro.core.retry`), then raises
:class:`~labgyro.core.InstrumentError` naming the instrument, the node and the number of
attempts. Any other error (unknown node, read-only ...) raises at once. Writes are never
retried: a failed write raises at once, saying it was not retried and may or may not have
reached the instrument. The one exception is :meth:`HF2LI.safe_state`, whose writes (outputs
off, amplitudes and offsets to zero, loops off) are absolute and idempotent: each is retried
like a read, because leaving a bias on an electrode is worse than repeating an "off".

zhinst-toolkit has no reconnect: when the driver is given a session factory (``reconnect``;
:meth:`HF2LI.open` passes one that makes a new ``Session(host, port, hf2=True)``), a lost
connection makes it build a new session and reconnect the device between two attempts.

Input overload: :meth:`HF2LI.record` and the sweeps read the HF2's ADC-clip flag
(``status/flags/adcclip/<input>``) of the inputs their demodulators read, and raise an
:class:`~labgyro.core.InstrumentError` naming the input when it is set: samples taken
from a clipping input are not data (:attr:`HF2LI.check_overload` turns this off).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from functools import partial
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from drivers.zurich._loops import HF2Loops
from drivers.zurich._stream import DemodSubscription, streams_from_chunks
from drivers.zurich._stream import server_call as _server_call
from drivers.zurich._types import (
    DemodSample,
    DemodSettings,
    DemodStream,
    InputSettings,
    OutputSettings,
    SweepResult,
    SweepSettings,
)
from labgyro.core import Clock, InstrumentError, retry

if TYPE_CHECKING:  # zhinst-toolkit is imported where a session is made (0.6 s of CPU)
    from zhinst.toolkit import Session

__all__ = ["HF2LI", "READ_ATTEMPTS", "READ_BACKOFF_S", "link_failure"]

_log = logging.getLogger(__name__)

T = TypeVar("T")

OUTPUT_RANGES_V = (0.01, 0.1, 1.0, 10.0)
INPUT_RANGE_MAX_V = 2.0
MAX_FREQ_HZ = 50e6  # HF2LI specification (DC–50 MHz)
N_DEMODS = 6
N_OUTPUTS = 2
N_INPUTS = 2
CLOCKBASE_HZ_DEFAULT = 210e6
#: Calls allowed for an idempotent read (the first and two retries).
READ_ATTEMPTS = 3
#: Wait after the first failed attempt (doubled after each further one), station-clock s.
READ_BACKOFF_S = 0.1


def link_failure(exc: BaseException) -> str | None:
    """``"timeout"`` or ``"connection"`` when ``exc`` is a link failure worth retrying.

    zhinst-core raises ``zhinst.core.errors.TimeoutError`` / ``ConnectionError``, which are
    also the built-in ``TimeoutError`` / ``ConnectionError``; older releases raise a plain
    ``RuntimeError`` whose message names the problem. Anything else (unknown node, read-only
    node, bad value) is not a link failure: None.
    """
    if isinstance(exc, TimeoutError):
        return "timeout"
    if isinstance(exc, ConnectionError):
        return "connection"
    text = str(exc).lower()
    if "timeout" in text or "timed out" in text:
        return "timeout"
    if "connection" in text and any(w in text for w in ("lost", "closed", "reset", "refused")):
        return "connection"
    return None


class _LinkFailureError(Exception):
    """A link failure of one attempt, carried through :func:`retry` (internal)."""

    def __init__(self, error: Exception, kind: str) -> None:
        super().__init__(str(error))
        self.error = error
        self.kind = kind


class HF2LI:
    """An HF2LI reached through a zhinst-toolkit device object.

    Parameters
    ----------
    session : zhinst.toolkit.Session
        Session to the HF2 data server (real or simulated).
    serial : str
        Device serial, e.g. ``"dev1234"``.
    clock : Clock
        The station clock; every wait of the driver goes through it.
    name : str
        Station name of the instrument, used in error messages.
    required_options : sequence of str
        Options the procedures need (``PLL``, ``PID``); missing ones are an error at connect.
    reconnect : callable, optional
        Makes a new session to the same data server (``lambda: Session(host, port,
        hf2=True)``); used after a lost connection. None: no reconnection.
    read_attempts : int
        Calls allowed for an idempotent read (>= 1).
    read_backoff_s : float
        Wait after the first failed read attempt (doubling after each further one).
    """

    def __init__(
        self,
        session: Session,
        serial: str,
        *,
        clock: Clock,
        name: str = "hf2li",
        interface: str = "USB",
        required_options: Sequence[str] = (),
        reconnect: Callable[[], Session] | None = None,
        read_attempts: int = READ_ATTEMPTS,
        read_backoff_s: float = READ_BACKOFF_S,
    ) -> None:
        if isinstance(read_attempts, bool) or not isinstance(read_attempts, int):
            raise TypeError(f"read_attempts must be an integer, got {read_attempts!r}")
        if read_attempts < 1 or not (math.isfinite(read_backoff_s) and read_backoff_s >= 0):
            raise ValueError(
                f"read_attempts must be >= 1 and read_backoff_s finite and >= 0 "
                f"(got {read_attempts}, {read_backoff_s})"
            )
        self.name = name
        self.clock = clock
        self.session = session
        self.serial = serial.lower()
        self.interface = interface
        self.read_attempts = read_attempts
        self.read_backoff_s = float(read_backoff_s)
        #: Raise when an input used by a recording or a sweep clipped (see the module docs).
        self.check_overload = True
        self._loops: HF2Loops | None = None
        #: Successful reconnections so far.
        self.reconnects = 0
        self._session_factory = reconnect
        try:
            self.device = session.connect_device(self.serial, interface=interface)
            devtype = str(session.daq_server.getString(f"/{self.serial}/features/devtype"))
            options = str(session.daq_server.getString(f"/{self.serial}/features/options"))
        except RuntimeError as exc:
            raise InstrumentError(name, f"connect {self.serial}", str(exc)) from exc
        if "HF2" not in devtype:
            raise InstrumentError(name, "features/devtype", f"{devtype!r} is not an HF2")
        self.devtype = devtype
        self.options = tuple(o.strip().upper() for o in options.split("\n") if o.strip())
        missing = [o for o in required_options if o.upper() not in self.options]
        if missing:
            raise InstrumentError(
                name,
                "features/options",
                f"missing option(s) {', '.join(missing)} (instrument has "
                f"{', '.join(self.options) or 'none'})",
            )
        self.has_mf = "MF" in self.options
        try:
            self.clockbase_hz = float(self.device.clockbase())
        except (RuntimeError, KeyError):
            self.clockbase_hz = CLOCKBASE_HZ_DEFAULT

    @classmethod
    def open(
        cls,
        host: str,
        port: int,
        serial: str,
        *,
        clock: Clock,
        interface: str = "USB",
        name: str = "hf2li",
        required_options: Sequence[str] = (),
    ) -> HF2LI:
        """Connect to a real HF2 data server (``Session(host, port, hf2=True)``)."""

        def new_session() -> Session:
            from zhinst.toolkit import Session

            return Session(host, port, hf2=True)

        try:
            session = new_session()
        except RuntimeError as exc:
            raise InstrumentError(name, f"data server {host}:{port}", str(exc)) from exc
        return cls(
            session,
            serial,
            clock=clock,
            name=name,
            interface=interface,
            required_options=required_options,
            reconnect=new_session,
        )

    # ------------------------------------------------------------------ helpers
    @contextmanager
    def _errors(self, what: str) -> Iterator[None]:
        """Writes and other calls that are not repeated: a failure raises at once."""
        try:
            yield
        except (RuntimeError, OSError) as exc:
            reason = str(exc)
            if link_failure(exc) is not None:
                reason += "; not retried (it may or may not have reached the instrument)"
            raise InstrumentError(self.name, what, reason) from exc

    def _read(self, what: str, call: Callable[[], T], *, attempts: int | None = None) -> T:
        """``call()``, an idempotent read of ``what``, retried on link failures.

        Up to ``attempts`` (default :attr:`read_attempts`) calls with backoff on the station
        clock; a lost connection triggers :meth:`reconnect` between attempts when the driver
        has a session factory. Raises :class:`InstrumentError` naming ``what``.
        """
        n = self.read_attempts if attempts is None else attempts

        def attempt() -> T:
            try:
                return call()
            except (RuntimeError, OSError) as exc:  # zhinst errors; a socket's, just in case
                kind = link_failure(exc)
                if kind is None:
                    raise InstrumentError(self.name, what, str(exc)) from exc
                raise _LinkFailureError(exc, kind) from exc

        def on_retry(k: int, err: Exception, wait_s: float) -> None:
            if isinstance(err, _LinkFailureError) and err.kind == "connection":
                self._try_reconnect()

        try:
            return retry(
                attempt,
                attempts=n,
                backoff_s=self.read_backoff_s,
                clock=self.clock,
                retry_on=(_LinkFailureError,),
                on_retry=on_retry,
                what=f"{self.name} {what}",
            )
        except _LinkFailureError as exc:
            noun = "attempt" if n == 1 else "attempts"
            raise InstrumentError(
                self.name, what, f"{exc.error} (gave up after {n} {noun})"
            ) from exc.error

    def reconnect(self) -> None:
        """A new session from the factory and the device connected again.

        zhinst-toolkit sessions cannot reconnect; this replaces :attr:`session` and
        :attr:`device` (every driver call looks them up afresh).

        Raises
        ------
        InstrumentError
            No factory was given, or the data server or the device does not answer.
        """
        if self._session_factory is None:
            raise InstrumentError(
                self.name, "reconnect", "no session factory (the driver was given a session)"
            )
        try:
            session = self._session_factory()
            device = session.connect_device(self.serial, interface=self.interface)
        except RuntimeError as exc:
            raise InstrumentError(self.name, "reconnect", str(exc)) from exc
        self.session = session
        self.device = device
        self.reconnects += 1
        _log.warning("%s: reconnected to the data server (%d so far)", self.name, self.reconnects)

    def _try_reconnect(self) -> bool:
        """:meth:`reconnect` when there is a factory; False (logged) when it fails."""
        if self._session_factory is None:
            return False
        try:
            self.reconnect()
        except InstrumentError as exc:
            _log.warning("%s", exc)
            return False
        return True

    def _path(self, rel: str) -> str:
        return f"/{self.serial}/{rel}"

    @staticmethod
    def _check_index(kind: str, idx: int, count: int) -> None:
        if not (0 <= int(idx) < count):
            raise ValueError(f"{kind} index must be 0..{count - 1}, got {idx}")

    def mixer_channel(self, output: int) -> int:
        """Amplitude/enable channel that drives ``output``.

        Without MF: 6 for output 0 and 7 for output 1. With MF each demodulator has its own
        channel; labgyro then uses demodulator ``3·output + 2`` (the last of each bank, never
        a PLL's detector nor a probe's demodulator: the channel's oscillator, harmonic and
        phase are the demodulator's, so it must not be reconfigured for a measurement).
        """
        self._check_index("signal output", output, N_OUTPUTS)
        return 3 * output + 2 if self.has_mf else 6 + output

    def route_output(self, output: int, *, osc: int, phase_deg: float = 0.0) -> None:
        """Drive signal output ``output`` from oscillator ``osc`` at phase ``phase_deg``.

        Needs the MF option (the output's mixer channel is a demodulator's: its
        ``oscselect``, ``harmonic`` 1 and ``phaseshift`` are written). Without MF output n is
        fixed to oscillator n at zero phase: that routing is accepted (nothing written),
        anything else raises before any write. This is how two electrodes are driven from
        one oscillator 90° (or 45°) apart, e.g. for a circular orbit.
        """
        self._check_index("signal output", output, N_OUTPUTS)
        if not math.isfinite(phase_deg):
            raise ValueError(f"phase must be finite, got {phase_deg}")
        if not self.has_mf:
            if osc == output and phase_deg % 360.0 == 0.0:
                return
            raise InstrumentError(
                self.name,
                f"sigouts/{output}",
                f"driving output {output + 1} from oscillator {osc + 1} at {phase_deg:g}° needs "
                f"the MF option (installed: {', '.join(self.options) or 'none'})",
            )
        self._check_index("oscillator", osc, 6)
        with self._errors(f"demods/{self.mixer_channel(output)} (output routing)"):
            self._route_raw(output, osc, phase_deg)

    def _route_raw(self, output: int, osc: int, phase_deg: float) -> None:
        d = self.device.demods[self.mixer_channel(output)]
        with self.device.set_transaction():
            d.oscselect(osc)
            d.harmonic(1)
            d.phaseshift(phase_deg)

    @staticmethod
    def choose_output_range_v(peak_v: float) -> float:
        """Smallest output range that holds ``peak_v`` (amplitude + |offset|)."""
        for r in OUTPUT_RANGES_V:
            if peak_v <= r * (1 + 1e-12):  # full scale (fraction 1) fits the range
                return r
        raise ValueError(
            f"{peak_v:.4g} V exceeds the HF2LI's largest output range ({OUTPUT_RANGES_V[-1]} V)"
        )

    @property
    def loops(self) -> HF2Loops:
        """The PLLs and PIDs (options PLL, PID); one object per driver (it keeps the
        tracking poll's query, :meth:`HF2Loops.poll_status`)."""
        if self._loops is None:
            self._loops = HF2Loops(self)
        return self._loops

    # ------------------------------------------------------------------ oscillators
    def set_oscillator(self, osc: int, freq_hz: float) -> float:
        """Set oscillator ``osc`` to ``freq_hz``; returns the frequency the instrument took.

        Refused while a PLL drives that oscillator.
        """
        n_osc = 6 if self.has_mf else 2
        self._check_index("oscillator", osc, n_osc)
        if not (0.0 <= freq_hz <= MAX_FREQ_HZ) or not math.isfinite(freq_hz):
            raise ValueError(f"oscillator frequency must be 0..{MAX_FREQ_HZ:g} Hz, got {freq_hz}")
        self.loops.check_oscillator_free(osc)
        with self._errors(f"oscs/{osc}/freq"):
            return float(self.device.oscs[osc].freq(freq_hz, deep=True))

    def oscillator_freq_hz(self, osc: int) -> float:
        """Present frequency of oscillator ``osc``."""
        return self._read(f"oscs/{osc}/freq", lambda: float(self.device.oscs[osc].freq()))

    # ------------------------------------------------------------------ outputs
    def output_range_v(self, output: int) -> float:
        """Output range read as a double (the toolkit's integer read truncates 0.1 to 0)."""
        self._check_index("signal output", output, N_OUTPUTS)
        return self._read(f"sigouts/{output}/range", lambda: self._range_v(output))

    def _range_v(self, output: int) -> float:
        return float(self.session.daq_server.getDouble(self._path(f"sigouts/{output}/range")))

    def configure_output(
        self,
        output: int,
        *,
        amplitude_vpk: float,
        offset_v: float = 0.0,
        on: bool = True,
        range_v: float | None = None,
    ) -> OutputSettings:
        """Set a signal output's range, offset and drive amplitude (volts at the HF2 output).

        The range is the smallest that holds ``amplitude_vpk + |offset_v|`` unless given; the
        offset and amplitude are written as fractions of it. Nothing is written when the
        request is invalid.
        """
        self._check_index("signal output", output, N_OUTPUTS)
        if not (math.isfinite(amplitude_vpk) and math.isfinite(offset_v)) or amplitude_vpk < 0:
            raise ValueError(
                f"amplitude must be finite and >= 0 and offset finite "
                f"(got {amplitude_vpk}, {offset_v})"
            )
        peak = amplitude_vpk + abs(offset_v)
        rng = self.choose_output_range_v(peak) if range_v is None else float(range_v)
        if rng not in OUTPUT_RANGES_V:
            raise ValueError(f"output range must be one of {OUTPUT_RANGES_V} V, got {range_v}")
        if peak > rng * (1 + 1e-12):
            raise ValueError(f"amplitude + |offset| = {peak:.4g} V exceeds the {rng} V range")
        ch = self.mixer_channel(output)
        p = f"sigouts/{output}/"
        self.set_in_one_call(
            f"sigouts/{output}",
            [
                (p + "range", rng),
                (p + "offset", offset_v / rng),
                (p + f"amplitudes/{ch}", amplitude_vpk / rng),
                (p + f"enables/{ch}", 1 if amplitude_vpk > 0 else 0),
                (p + "add", 0),
                (p + "on", 1 if on else 0),
            ],
        )
        return self.output_settings(output)

    def set_in_one_call(self, what: str, settings: Sequence[tuple[str, Any]]) -> None:
        """Write ``settings`` (paths relative to the device, values as each node takes them)
        as ONE data-server ``set([...])``: a toolkit transaction given the list itself
        (``Transaction.add_raw_list``, as the toolkit's own nodes send a settings list), not
        node by node (each node's first use in a session resolved its node info with
        ``fnmatch`` over the whole node tree; the HF2's nodes have no set parsers). Not
        retried: a failure raises :class:`InstrumentError` naming ``what``."""
        with self._errors(what), self.device.set_transaction():
            self.device.root.transaction.add_raw_list([(self._path(p), v) for p, v in settings])

    def output_settings(self, output: int) -> OutputSettings:
        """Read a signal output back, in volts (its five nodes in one data-server call:
        :meth:`_read_back`)."""
        ch = self.mixer_channel(output)

        def read() -> OutputSettings:
            rng = self._range_v(output)
            out = self.device.sigouts[output]
            enabled = int(out.enables[ch]()) == 1
            return OutputSettings(
                output=output,
                range_v=rng,
                offset_v=float(out.offset()) * rng,
                amplitude_vpk=float(out.amplitudes[ch]()) * rng if enabled else 0.0,
                on=int(out.on()) == 1,
                mixer_channel=ch,
            )

        return self._read_back(
            f"sigouts/{output}", _output_paths(output, ch), partial(_output_from, output, ch), read
        )

    def _read_back(
        self,
        what: str,
        rel: Sequence[str],
        convert: Callable[[Mapping[str, Any]], T],
        per_node: Callable[[], T],
    ) -> T:
        """A read-back's nodes in one data-server call (:meth:`read_leaf_values`, as the
        snapshot reads them), converted by ``convert`` as ``per_node`` converts the toolkit's
        reads; ``per_node`` itself (a retried read) when the server refuses the call or its
        answer lacks a node. A lost link raises at once."""
        try:
            values = self.read_leaf_values(rel, what)
        except InstrumentError as exc:
            cause = exc.__cause__
            if isinstance(cause, Exception) and link_failure(cause) is not None:
                raise
            _log.debug("%s: one-call read of %s refused, node by node (%s)", self.name, what, exc)
            values = None
        if values is None:
            return self._read(what, per_node)
        return convert(values)

    def output_off(self, output: int) -> None:
        """Amplitude and offset to zero, channel disabled, output off."""
        with self._errors(f"sigouts/{output} off"):
            self._output_off_raw(output)

    def _loop_off_raw(self, kind: str, index: int) -> None:
        # the single set the toolkit's node call makes, without resolving the node's info
        self.session.daq_server.set(self._path(f"{kind}/{index}/enable"), 0)

    def _output_off_raw(self, output: int) -> None:
        ch = self.mixer_channel(output)
        p = f"/{self.serial}/sigouts/{output}/"
        settings = [(p + f"amplitudes/{ch}", 0.0), (p + f"enables/{ch}", 0), (p + "offset", 0.0)]
        settings.append((p + "on", 0))
        with self.device.set_transaction():  # one set([...]), as set_in_one_call writes it
            self.device.root.transaction.add_raw_list(settings)

    # ------------------------------------------------------------------ inputs
    def configure_input(
        self,
        input: int,
        *,
        range_v: float = 1.0,
        ac: bool = False,
        imp50: bool = False,
        diff: bool = False,
    ) -> InputSettings:
        """Signal input range (V, up to 2 V), coupling and impedance."""
        self._check_index("signal input", input, N_INPUTS)
        if not (0 < range_v <= INPUT_RANGE_MAX_V):
            raise ValueError(f"input range must be in (0, {INPUT_RANGE_MAX_V}] V, got {range_v}")
        p = f"sigins/{input}/"
        self.set_in_one_call(
            f"sigins/{input}",
            [
                (p + "range", range_v),
                (p + "ac", int(ac)),
                (p + "imp50", int(imp50)),
                (p + "diff", int(diff)),
            ],
        )
        return self.input_settings(input)

    def input_settings(self, input: int) -> InputSettings:
        """Read a signal input back."""
        self._check_index("signal input", input, N_INPUTS)

        def read() -> InputSettings:
            sig = self.device.sigins[input]
            return InputSettings(
                input=input,
                range_v=float(sig.range()),
                ac=bool(int(sig.ac())),
                imp50=bool(int(sig.imp50())),
                diff=bool(int(sig.diff())),
            )

        return self._read_back(
            f"sigins/{input}",
            [f"sigins/{input}/{n}" for n in _INPUT_NODES],
            partial(_input_from, input),
            read,
        )

    def input_overloaded(self, input: int) -> bool:
        """True while signal input ``input`` clips (``status/flags/adcclip/<input>``)."""
        self._check_index("signal input", input, N_INPUTS)
        return self._read(
            f"status/flags/adcclip/{input}",
            lambda: int(self.device.status.flags.adcclip[input]()) == 1,
        )

    def _demod_inputs(self, demods: Sequence[int]) -> list[int]:
        """Signal inputs read by ``demods`` (empty when overload checks are off)."""
        if not self.check_overload:
            return []
        found = {self._read(f"demods/{d}/adcselect", partial(self._adcselect, d)) for d in demods}
        return sorted(i for i in found if 0 <= i < N_INPUTS)

    def _adcselect(self, demod: int) -> int:
        return int(self.device.demods[demod].adcselect())

    def check_inputs(self, inputs: Sequence[int], during: str) -> None:
        """Raise :class:`InstrumentError` on ``sigins/<i>`` when one of ``inputs`` clipped
        since its flag was last read (``status/flags/adcclip/<i>``, latched by the HF2).

        The check :meth:`record` and the sweeps make, for a step that reads the input
        otherwise (a PLL's lock flag, a sample); off with :attr:`check_overload` like theirs.
        """
        if self.check_overload:
            self._check_overload([i for i in inputs if 0 <= i < N_INPUTS], during)

    def _check_overload(self, inputs: Sequence[int], during: str) -> None:
        for i in inputs:
            if self.input_overloaded(i):
                rng = self._read(f"sigins/{i}/range", partial(self._input_range_v, i))
                raise InstrumentError(
                    self.name,
                    f"sigins/{i}",
                    f"input overload (status/flags/adcclip/{i} = 1) {during}: HF2 input "
                    f"{i + 1} overloaded on its {rng:g} V range; samples from a clipping input "
                    "are not data: lower the drive or the HF2TA gain, or raise the input range",
                )

    def _input_range_v(self, input: int) -> float:
        return float(self.device.sigins[input].range())

    # ------------------------------------------------------------------ demodulators
    def configure_demod(
        self,
        demod: int,
        *,
        input: int,
        osc: int,
        tc_s: float,
        rate_hz: float,
        harmonic: int = 1,
        order: int = 4,
        enable: bool = True,
        phase_deg: float = 0.0,
        sinc: bool = False,
    ) -> DemodSettings:
        """Configure a demodulator and read back what the instrument took."""
        self._check_index("demodulator", demod, N_DEMODS)
        self._check_index("signal input", input, N_INPUTS)
        self._check_index("oscillator", osc, 6 if self.has_mf else 2)
        if not 1 <= order <= 8:
            raise ValueError(f"filter order must be 1..8, got {order}")
        if harmonic < 1 or harmonic > 1023:
            raise ValueError(f"harmonic must be 1..1023, got {harmonic}")
        if not (tc_s > 0 and rate_hz > 0):
            raise ValueError(f"time constant and rate must be > 0 (got {tc_s}, {rate_hz})")
        p = f"demods/{demod}/"
        self.set_in_one_call(
            f"demods/{demod}",
            [
                (p + "adcselect", input),
                (p + "oscselect", osc),
                (p + "harmonic", harmonic),
                (p + "order", order),
                (p + "timeconstant", tc_s),
                (p + "rate", rate_hz),
                (p + "phaseshift", phase_deg),
                (p + "sinc", int(sinc)),
                (p + "enable", int(enable)),
            ],
        )
        return self.demod_settings(demod)

    def demod_settings(self, demod: int) -> DemodSettings:
        """Read a demodulator's settings back."""

        def read() -> DemodSettings:
            d = self.device.demods[demod]
            return DemodSettings(
                demod=demod,
                input=int(d.adcselect()),
                osc=int(d.oscselect()),
                harmonic=int(d.harmonic()),
                order=int(d.order()),
                tc_s=float(d.timeconstant()),
                rate_hz=float(d.rate()),
                enable=int(d.enable()) == 1,
                phase_deg=float(d.phaseshift()),
            )

        return self._read_back(
            f"demods/{demod}",
            [f"demods/{demod}/{n}" for n in _DEMOD_NODES],
            partial(_demod_from, demod=demod),
            read,
        )

    def demod_sample(self, demod: int) -> DemodSample:
        """The latest sample of an enabled demodulator."""
        self._check_index("demodulator", demod, N_DEMODS)
        s = self._read(f"demods/{demod}/sample", lambda: self.device.demods[demod].sample())
        return DemodSample(
            timestamp_s=float(s["timestamp"][0]) / self.clockbase_hz,
            x_v=float(s["x"][0]),
            y_v=float(s["y"][0]),
            freq_hz=float(s["frequency"][0]),
        )

    def record(
        self, demods: Sequence[int], duration_s: float, *, poll_s: float = 0.1
    ) -> dict[int, DemodStream]:
        """Stream ``demods`` for ``duration_s`` (subscribe, poll, unsubscribe).

        Streaming is not retried (a poll consumes the server's buffer). Raises
        :class:`InstrumentError` when the link fails or an input the demodulators read
        clipped during the recording.
        """
        if duration_s <= 0:
            raise ValueError(f"duration must be > 0, got {duration_s}")
        inputs = self._demod_inputs(demods)
        nodes = [self.device.demods[d].sample for d in demods]
        chunks: dict[int, list[dict[str, np.ndarray]]] = {d: [] for d in demods}
        what = f"demods/{','.join(str(d) for d in demods)}/sample stream"
        subscribed: list[Any] = []
        try:
            with self._errors(what):
                for n in nodes:
                    _server_call(n.subscribe)
                    subscribed.append(n)
                self.session.sync()
                t_end = self.clock.now() + duration_s
                while self.clock.now() < t_end - 1e-12:
                    data = self.session.poll(min(poll_s, t_end - self.clock.now()))
                    for d, n in zip(demods, nodes, strict=True):
                        if n in data:
                            chunks[d].append(data[n])
        except BaseException:
            self._quiet_unsubscribe(subscribed)  # the first error is the one to report
            raise
        with self._errors(f"{what} (unsubscribe)"):
            for n in subscribed:
                _server_call(n.unsubscribe)
        self._check_overload(inputs, f"while recording demodulator(s) {list(demods)}")
        return streams_from_chunks(chunks, self.clockbase_hz)

    def stream(self, demods: Sequence[int]) -> DemodSubscription:
        """A subscription of ``demods`` held over many polls (a context manager): subscribe
        and ``sync`` once, then :meth:`DemodSubscription.poll` window after window, each
        window checked for input overload as :meth:`record` checks its recording.

        The way to record in short windows (a tracking loop's 0.1 s polls) without the
        subscribe/sync/unsubscribe round trips of a :meth:`record` per window.
        """
        return DemodSubscription(self, demods)

    def _quiet_unsubscribe(self, nodes: Sequence[Any]) -> None:
        for n in nodes:
            try:
                _server_call(n.unsubscribe)
            except RuntimeError as exc:  # the link is likely down: report the first error
                _log.debug("%s: unsubscribe %s failed: %s", self.name, n, exc)

    # ------------------------------------------------------------------ sweeper
    def sweep(
        self,
        settings: SweepSettings,
        *,
        poll_s: float = 0.5,
        progress: Callable[[float], None] | None = None,
        timeout_s: float | None = None,
    ) -> list[SweepResult]:
        """Run the sweeper over oscillator ``settings.osc``; one result per loop.

        Waits on the station clock; the sweeper is always finished and unsubscribed, even
        when the wait is interrupted.
        """
        return self.sweep_multi(settings, poll_s=poll_s, progress=progress, timeout_s=timeout_s)[
            settings.demod
        ]

    def sweep_multi(
        self,
        settings: SweepSettings,
        *,
        poll_s: float = 0.5,
        progress: Callable[[float], None] | None = None,
        timeout_s: float | None = None,
    ) -> dict[int, list[SweepResult]]:
        """Like :meth:`sweep`, recording ``settings.demod`` and ``settings.extra_demods``."""
        for d in (settings.demod, *settings.extra_demods):
            self._check_index("demodulator", d, N_DEMODS)
        for f in (settings.start_hz, settings.stop_hz):
            if f > MAX_FREQ_HZ:
                raise ValueError(f"sweep frequency {f} Hz exceeds {MAX_FREQ_HZ:g} Hz")
        sw = self.session.modules.sweeper
        ids = (settings.demod, *settings.extra_demods)
        nodes = [self.device.demods[d].sample for d in ids]
        with self._errors("sweeper setup"):
            sw.device(self.device)
            sw.gridnode(self.device.oscs[settings.osc].freq)
            sw.start(settings.start_hz)
            sw.stop(settings.stop_hz)
            sw.samplecount(settings.points)
            sw.xmapping(1 if settings.log_spacing else 0)
            sw.scan(0)
            sw.loopcount(settings.loops)
            sw.bandwidthcontrol(0)
            sw.settling.time(settings.settle_s)
            sw.settling.tc(settings.settle_tc)
            sw.settling.inaccuracy(settings.settle_inaccuracy)
            sw.averaging.sample(settings.avg_samples)
            sw.averaging.tc(settings.avg_tc)
            sw.averaging.time(0.0)
            for n in nodes:
                sw.subscribe(n)
        # the clip flag is read before and after the sweep, not while it runs: the simulated
        # sweeper computes a point when it is polled, and a node read in between would run
        # the physics ahead of its frequency steps
        inputs = self._demod_inputs(ids)
        self._check_overload(inputs, f"before the sweep of oscillator {settings.osc}")
        t_limit = self.clock.now() + (timeout_s if timeout_s is not None else 1e9)
        try:
            with self._errors("sweeper execute"):
                sw.execute()
            while not self._read("sweeper finished", lambda: bool(sw.finished())):
                if self.clock.now() > t_limit:
                    raise InstrumentError(self.name, "sweeper", f"timed out after {timeout_s} s")
                self.clock.sleep(poll_s)
                if progress is not None:
                    progress(self._read("sweeper progress", lambda: float(sw.progress())))
            raw = self._read("sweeper read", lambda: sw.read())
            self._check_overload(inputs, f"during the sweep of oscillator {settings.osc}")
        finally:
            try:
                sw.finish()
                for n in nodes:
                    sw.unsubscribe(n)
            except RuntimeError:
                pass
        out: dict[int, list[SweepResult]] = {}
        for d, n in zip(ids, nodes, strict=True):
            loops = raw.get(n) if hasattr(raw, "get") else None
            if not loops:
                raise InstrumentError(self.name, "sweeper read", f"no data for demod {d}")
            out[d] = [self._sweep_result(loop[0]) for loop in loops]
        return out

    @staticmethod
    def _sweep_result(rec: dict[str, Any]) -> SweepResult:
        def arr(k: str) -> np.ndarray:
            return np.asarray(rec[k], dtype=float)

        return SweepResult(
            grid_hz=arr("grid"),
            freq_hz=arr("frequency"),
            x_v=arr("x"),
            y_v=arr("y"),
            r_v=arr("r"),
            phase_rad=arr("phase"),
            x_std_v=arr("xstddev"),
            y_std_v=arr("ystddev"),
            count=np.asarray(rec["count"]),
            settle_s=arr("settling"),
            tc_s=arr("tc"),
            bandwidth_hz=arr("bandwidth"),
        )

    # ------------------------------------------------------------------ safety
    def safe_state(self) -> None:
        """Outputs off with zero amplitude and offset, PLLs and PIDs off; with MF, each
        output's mixer channel routed back to its own oscillator at zero phase (the routing
        of a circular drive must not outlive its run).

        Every step is attempted even when an earlier one fails; the failures are raised
        together at the end, grouped by error. The steps are absolute, idempotent writes, so
        each is retried on a link failure like a read (after a lost connection that the
        driver could not re-establish, the remaining steps get one attempt each).
        """
        steps: list[tuple[str, Callable[[], None]]] = [
            (f"sigouts/{o} off", partial(self._output_off_raw, o)) for o in range(N_OUTPUTS)
        ]
        for kind, count in (("plls", 2), ("pids", 4)):
            steps += [
                (f"{kind}/{i}/enable", partial(self._loop_off_raw, kind, i)) for i in range(count)
            ]
        if self.has_mf:
            steps += [
                (f"demods/{self.mixer_channel(o)} routing", partial(self._route_raw, o, o, 0.0))
                for o in range(N_OUTPUTS)
            ]
        failed: dict[str, list[str]] = {}  # error text -> steps that failed with it
        link_down = False
        for what, step in steps:
            try:
                self._read(what, step, attempts=1 if link_down else None)
            except Exception as exc:  # keep going: every step must be tried
                cause = exc.__cause__ if isinstance(exc.__cause__, Exception) else exc
                failed.setdefault(f"{type(cause).__name__}: {cause}", []).append(what)
                link_down = link_down or link_failure(cause) == "connection"
        if failed:
            text = "; ".join(
                f"{', '.join(names)} not done ({why})" for why, names in failed.items()
            )
            if any(n.startswith("sigouts/") for names in failed.values() for n in names):
                text += "; the outputs may still drive the die"
            raise InstrumentError(self.name, "safe state", text)

    def snapshot(self) -> dict[str, Any]:
        """Every setting labgyro uses, in plain types (for the run file).

        Read in one data-server call, ``get("<path>,<path>,...", flat=True)`` of the
        snapshot's leaf nodes (comma-separated paths, as zhinst-toolkit's own drivers read
        several nodes; an HF2 server answers each with a one-element array, a newer one
        with ``{"timestamp", "value"}``: both are read), converted as the per-node
        read-backs convert them (:meth:`output_settings`, :meth:`demod_settings`,
        :meth:`input_settings`), so the snapshot is theirs (``tests/drivers/test_hf2li.py``
        compares the two). The toolkit's node objects resolved ~100 node paths one by one
        for it. When that call is refused or its answer lacks a node (not a lost link:
        that raises), the per-node reads (:meth:`snapshot_per_node`).
        """
        try:
            values = self._snapshot_values()
        except InstrumentError as exc:
            cause = exc.__cause__
            if isinstance(cause, Exception) and link_failure(cause) is not None:
                raise  # the link is down: node-by-node reads would only fail slower
            _log.warning("%s: one-call snapshot refused, reading node by node (%s)", self.name, exc)
            values = None
        if values is None:
            return self.snapshot_per_node()
        snap = self._snapshot_head()
        snap["oscs"] = {str(o): {"freq_hz": float(values[f"oscs/{o}/freq"])} for o in range(2)}
        snap["sigouts"] = {
            str(o): vars(_output_from(o, self.mixer_channel(o), values)) for o in range(N_OUTPUTS)
        }
        snap["demods"] = {str(d): vars(_demod_from(values, d)) for d in range(N_DEMODS)}
        snap["sigins"] = {
            str(i): {
                "range_v": float(values[f"sigins/{i}/range"]),
                "ac": bool(int(values[f"sigins/{i}/ac"])),
                "imp50": bool(int(values[f"sigins/{i}/imp50"])),
            }
            for i in range(N_INPUTS)
        }
        return snap

    def _snapshot_paths(self) -> list[str]:
        """The leaf nodes the snapshot reads, relative to the device."""
        paths = [f"oscs/{o}/freq" for o in range(2)]
        for o in range(N_OUTPUTS):
            ch = self.mixer_channel(o)
            paths += [f"sigouts/{o}/{n}" for n in ("range", "offset", "on")]
            paths += [f"sigouts/{o}/amplitudes/{ch}", f"sigouts/{o}/enables/{ch}"]
        paths += [f"demods/{d}/{n}" for d in range(N_DEMODS) for n in _DEMOD_NODES]
        paths += [f"sigins/{i}/{n}" for i in range(N_INPUTS) for n in ("range", "ac", "imp50")]
        return paths

    def _snapshot_values(self) -> dict[str, Any] | None:
        """The snapshot's node values by relative path, from one ``get``; None when the
        answer lacks one of them."""
        return self.read_leaf_values(self._snapshot_paths(), "snapshot")

    def read_leaf_values(self, rel: Sequence[str], what: str) -> dict[str, Any] | None:
        """Leaf nodes' values by path relative to the device (``"sigouts/0/range"``), read in
        one data-server call, ``get("<path>,<path>,...", flat=True)`` (a retried read named
        ``what``: an :class:`InstrumentError` when the server refuses it or the link is
        lost); each the last element of its answer, in plain Python types; None when the
        answer lacks one of them (the caller reads node by node then)."""
        full = [self._path(p) for p in rel]
        raw = self._read(what, lambda: self.session.daq_server.get(",".join(full), flat=True))
        got = {str(k).lower(): v for k, v in dict(raw).items()}
        values: dict[str, Any] = {}
        for p, f in zip(rel, full, strict=True):
            entry = got.get(f.lower())
            if isinstance(entry, dict):  # API level >= 4: {"timestamp": [...], "value": [...]}
                entry = entry.get("value")
            arr = np.asarray(entry).ravel() if entry is not None else np.empty(0)
            if arr.size == 0:
                return None
            values[p] = arr[-1].item()
        return values

    def _snapshot_head(self) -> dict[str, Any]:
        return {"serial": self.serial, "devtype": self.devtype, "options": list(self.options)}

    def snapshot_per_node(self) -> dict[str, Any]:
        """:meth:`snapshot` read node by node through the read-backs (the fallback)."""
        snap = self._snapshot_head()
        snap["oscs"] = {str(o): {"freq_hz": self.oscillator_freq_hz(o)} for o in range(2)}
        snap["sigouts"] = {str(o): vars(self.output_settings(o)) for o in range(N_OUTPUTS)}
        snap["demods"] = {str(d): vars(self.demod_settings(d)) for d in range(N_DEMODS)}
        snap["sigins"] = {
            str(i): {
                k: v
                for k, v in vars(self.input_settings(i)).items()
                if k in ("range_v", "ac", "imp50")
            }
            for i in range(N_INPUTS)
        }
        return snap


#: A demodulator's nodes its read-back reads (:meth:`HF2LI.demod_settings`).
_DEMOD_NODES = (
    "adcselect", "oscselect", "harmonic", "order", "timeconstant", "rate", "enable", "phaseshift",
)  # fmt: skip


#: A signal input's nodes its read-back reads (:meth:`HF2LI.input_settings`).
_INPUT_NODES = ("range", "ac", "imp50", "diff")


def _output_paths(output: int, ch: int) -> list[str]:
    """A signal output's nodes its read-back reads (:meth:`HF2LI.output_settings`)."""
    p = f"sigouts/{output}/"
    return [p + "range", p + "offset", p + "on", p + f"amplitudes/{ch}", p + f"enables/{ch}"]


def _output_from(output: int, ch: int, values: Mapping[str, Any]) -> OutputSettings:
    """A signal output's settings from its node values (converted as the toolkit read-back:
    the fractions of the range as volts, no amplitude while its channel is disabled)."""
    p = f"sigouts/{output}/"
    rng = float(values[p + "range"])
    enabled = int(values[p + f"enables/{ch}"]) == 1
    return OutputSettings(
        output=output,
        range_v=rng,
        offset_v=float(values[p + "offset"]) * rng,
        amplitude_vpk=float(values[p + f"amplitudes/{ch}"]) * rng if enabled else 0.0,
        on=int(values[p + "on"]) == 1,
        mixer_channel=ch,
    )


def _input_from(input: int, values: Mapping[str, Any]) -> InputSettings:
    """A signal input's settings from its node values (as the toolkit read-back)."""
    p = f"sigins/{input}/"
    return InputSettings(
        input=input,
        range_v=float(values[p + "range"]),
        ac=bool(int(values[p + "ac"])),
        imp50=bool(int(values[p + "imp50"])),
        diff=bool(int(values[p + "diff"])),
    )


def _demod_from(values: Mapping[str, Any], demod: int) -> DemodSettings:
    """A demodulator's settings from its node values (converted as the toolkit read-back)."""
    p = f"demods/{demod}/"
    return DemodSettings(
        demod=demod,
        input=int(values[p + "adcselect"]),
        osc=int(values[p + "oscselect"]),
        harmonic=int(values[p + "harmonic"]),
        order=int(values[p + "order"]),
        tc_s=float(values[p + "timeconstant"]),
        rate_hz=float(values[p + "rate"]),
        enable=int(values[p + "enable"]) == 1,
        phase_deg=float(values[p + "phaseshift"]),
    )
