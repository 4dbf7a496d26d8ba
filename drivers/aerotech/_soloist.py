"""Driver of the Aerotech Soloist HLe controller of the ARMS-200 rate table (ASCII interface).

One command per line (LF), one reply line per command: ``%`` + data on success, ``!`` for an
invalid command or parameter, ``#`` when the axis is in fault, ``$`` for the controller's own
command timeout (characters configurable, :class:`~drivers.aerotech.SoloistCommands`).

Safety rules of the driver:

* the rate and acceleration limits (``max_rate_dps``, ``max_accel_dps2``, from the station
  file) are checked before anything is sent; NaN and infinities are refused;
* the ramp rate is written (at ``accel_dps2``) before the first motion of a session, so the
  controller's stored ramp rate never drives the table;
* only idempotent queries (position, velocity, status, fault, parameter read) are retried,
  with a bounded number of attempts, exponential back-off through the station clock and a
  reconnect when the link dropped; motion commands are never retried — when their reply is
  lost the error says the command may have been executed;
* after a lost or garbled reply the link is closed (a late reply could otherwise be taken for
  the answer to the next command) and re-opened by the next command.

Every wait goes through the station :class:`~labgyro.core.Clock`; socket reads time out in
wall time (``timeout_s``), as any I/O does.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from drivers.aerotech._protocol import (
    SoloistCommands,
    SoloistError,
    SoloistFaultError,
    SoloistSafeStateError,
    SoloistTimeoutError,
)
from drivers.aerotech._session import SoloistSession
from drivers.aerotech._status import AxisFault, AxisStatus, flag_names
from labgyro.core import Clock, InterlockError

__all__ = ["Soloist"]


class Soloist(SoloistSession):
    """An Aerotech Soloist HLe driving one rotary axis (the rate table).

    Parameters
    ----------
    address : (str, int) or str
        ``(host, port)`` for the Ethernet ASCII interface, or a pyserial URL or port name
        (``"/dev/ttyUSB0"``, ``"COM3"``, ``"socket://host:port"``, ``"loop://"``).
    clock : Clock
        The station clock; every wait of the driver (polls, back-off) goes through it.
    max_rate_dps : float
        Largest |rate| the driver will command (°/s), from the station file.
    max_accel_dps2 : float
        Largest ramp rate the driver will set (°/s²), from the station file.
    accel_dps2 : float, optional
        Ramp rate written before the first motion and used by :meth:`safe_state` to
        decelerate; defaults to ``max_accel_dps2``.
    commands : SoloistCommands, optional
        Command and reply spellings of the controller's firmware.
    name : str
        Station name of the instrument, used in error messages.
    timeout_s : float
        Reply timeout of every command (wall time).
    home_timeout_s : float
        Reply timeout of ``HOME`` (the Soloist may answer only once homing is done) and the
        bound of :meth:`home`'s wait for the HOMED bit.
    connect_timeout_s : float
        Timeout of opening the link.
    query_retries : int
        Extra attempts of an idempotent query after a timeout, a garbled reply or a dropped
        link (0: no retry).
    retry_backoff_s : float
        Wait before the first retry; doubled at each further one.
    baudrate : int
        Serial links only.
    rest_tol_dps : float
        |velocity| below which the table counts as at rest (:meth:`safe_state`).
    poll_s : float
        Polling period of the waits (station-clock time).
    """

    def __init__(
        self,
        address: tuple[str, int] | str,
        *,
        clock: Clock,
        max_rate_dps: float,
        max_accel_dps2: float,
        accel_dps2: float | None = None,
        commands: SoloistCommands | None = None,
        name: str = "soloist",
        timeout_s: float = 2.0,
        home_timeout_s: float = 120.0,
        connect_timeout_s: float = 5.0,
        query_retries: int = 2,
        retry_backoff_s: float = 0.1,
        baudrate: int = 115200,
        rest_tol_dps: float = 0.5,
        poll_s: float = 0.1,
    ) -> None:
        super().__init__(
            address,
            clock=clock,
            commands=commands,
            name=name,
            timeout_s=timeout_s,
            connect_timeout_s=connect_timeout_s,
            query_retries=query_retries,
            retry_backoff_s=retry_backoff_s,
            baudrate=baudrate,
        )
        for label, value in (
            ("max_rate_dps", max_rate_dps),
            ("max_accel_dps2", max_accel_dps2),
            ("home_timeout_s", home_timeout_s),
            ("rest_tol_dps", rest_tol_dps),
            ("poll_s", poll_s),
        ):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: {label} must be finite and > 0, got {value}")
        accel = float(max_accel_dps2 if accel_dps2 is None else accel_dps2)
        if not (math.isfinite(accel) and 0 < accel <= max_accel_dps2):
            raise ValueError(
                f"{name}: accel_dps2 must be finite, > 0 and <= max_accel_dps2 "
                f"({max_accel_dps2} °/s²), got {accel_dps2}"
            )
        self.max_rate_dps = float(max_rate_dps)
        self.max_accel_dps2 = float(max_accel_dps2)
        self.accel_dps2 = accel
        self.home_timeout_s = float(home_timeout_s)
        self.rest_tol_dps = float(rest_tol_dps)
        self.poll_s = float(poll_s)
        self._ramp_rate_dps2: float | None = None  # last ramp rate written this session
        self._commanded_rate_dps: float | None = None

    # ------------------------------------------------------------------ limits
    def check_rate(self, rate_dps: float) -> float:
        """The rate as a float if it is finite and within ``max_rate_dps``, else InterlockError."""
        rate = float(rate_dps)
        if not math.isfinite(rate):
            raise InterlockError(f"{self.name}: rate {rate_dps} °/s is not finite; nothing sent")
        if abs(rate) > self.max_rate_dps:
            raise InterlockError(
                f"{self.name}: |rate| {abs(rate):g} °/s exceeds max_rate_dps = "
                f"{self.max_rate_dps:g} °/s; nothing sent"
            )
        return rate

    def check_accel(self, accel_dps2: float) -> float:
        """The ramp rate if finite, > 0 and within ``max_accel_dps2``, else InterlockError."""
        accel = float(accel_dps2)
        if not math.isfinite(accel) or accel <= 0:
            raise InterlockError(
                f"{self.name}: ramp rate {accel_dps2} °/s² must be finite and > 0; nothing sent"
            )
        if accel > self.max_accel_dps2:
            raise InterlockError(
                f"{self.name}: ramp rate {accel:g} °/s² exceeds max_accel_dps2 = "
                f"{self.max_accel_dps2:g} °/s²; nothing sent"
            )
        return accel

    # ------------------------------------------------------------------ axis commands
    def enable(self) -> None:
        """Enable the axis (servo on)."""
        self._command(self.commands.enable)

    def disable(self) -> None:
        """Disable the axis (servo off)."""
        self._command(self.commands.disable)
        self._commanded_rate_dps = None

    def abort(self) -> None:
        """Abort motion: the controller decelerates at its abort rate; the axis stays enabled."""
        self._command(self.commands.abort)
        self._commanded_rate_dps = 0.0

    def home(self, *, wait: bool = True, timeout_s: float | None = None) -> None:
        """Home the axis.

        The Soloist may answer ``HOME`` only when homing is done, so its reply timeout is
        ``home_timeout_s``; with ``wait`` the driver then polls AXISSTATUS (through the clock)
        until HOMED is set and HOMING clear.
        """
        bound_s = self.home_timeout_s if timeout_s is None else float(timeout_s)
        self._command(self.commands.home, timeout_s=bound_s)
        self._commanded_rate_dps = 0.0
        if not wait:
            return
        t0 = self.clock.now()
        while True:
            status = self.axis_status()
            if AxisStatus.HOMED in status and AxisStatus.HOMING not in status:
                return
            if self.clock.now() - t0 >= bound_s:
                raise SoloistTimeoutError(
                    self.name,
                    self.commands.home,
                    f"not homed after {bound_s:g} s (status {', '.join(flag_names(status))})",
                )
            self.clock.sleep(self.poll_s)

    def set_ramp_rate(self, accel_dps2: float) -> None:
        """Write the ramp rate (°/s², parameter ``ramp_rate_parameter``) after the limit check."""
        accel = self.check_accel(accel_dps2)
        c = self.commands
        self._command(c.set_parameter_command(c.ramp_rate_parameter, accel))
        self._ramp_rate_dps2 = accel

    def _ensure_ramp_rate(self) -> None:
        if self._ramp_rate_dps2 is None:
            self.set_ramp_rate(self.accel_dps2)

    def run_velocity(self, rate_dps: float) -> None:
        """Constant velocity (FREERUN) at ``rate_dps`` (°/s, signed), reached at the ramp rate.

        The limit is checked before anything is sent; the ramp rate is written first when
        this session has not written one yet.
        """
        rate = self.check_rate(rate_dps)
        self._ensure_ramp_rate()
        self._command(self.commands.freerun_command(rate))
        self._commanded_rate_dps = rate

    def stop(self) -> None:
        """Decelerate to rest at the ramp rate (FREERUN at 0 unless ``commands.stop`` says)."""
        self._command(self.commands.stop_command())
        self._commanded_rate_dps = 0.0

    def acknowledge_faults(self) -> AxisFault:
        """Acknowledge the faults; returns the fault word read afterwards (empty when cleared)."""
        self._command(self.commands.acknowledge)
        return self.axis_fault()

    # ------------------------------------------------------------------ queries
    def position_deg(self) -> float:
        """Position feedback (deg)."""
        return self._query_float(self.commands.position_query, "position")

    def velocity_dps(self) -> float:
        """Velocity feedback (°/s)."""
        return self._query_float(self.commands.velocity_query, "velocity")

    def ramp_rate_dps2(self) -> float:
        """The ramp rate stored in the controller (°/s²)."""
        c = self.commands
        return self._query_float(c.get_parameter_command(c.ramp_rate_parameter), "ramp rate")

    def axis_status(self) -> AxisStatus:
        """The AXISSTATUS word, decoded (a signed 32-bit print of bit 31 is accepted)."""
        word = self._query_int(self.commands.status_query, "axis status")
        return AxisStatus(word & 0xFFFFFFFF)

    def axis_fault(self) -> AxisFault:
        """The AXISFAULT word, decoded (empty when no fault)."""
        return AxisFault(self._query_int(self.commands.fault_query, "axis fault") & 0xFFFFFFFF)

    # ------------------------------------------------------------------ waits
    def wait_for_velocity(
        self,
        rate_dps: float,
        tol_dps: float,
        timeout_s: float,
        clock: Clock | None = None,
        *,
        hold_s: float = 0.0,
        check_faults: bool = True,
    ) -> float:
        """Poll the velocity feedback until it is within ``tol_dps`` of ``rate_dps``.

        Parameters
        ----------
        rate_dps, tol_dps : float
            Target velocity and tolerance (°/s).
        timeout_s : float
            Bound of the wait, in ``clock`` time.
        clock : Clock, optional
            Clock to wait on (the procedures pass the station clock); the driver's otherwise.
        hold_s : float
            The velocity must stay within the tolerance this long.
        check_faults : bool
            Read AXISFAULT at every poll and raise :class:`SoloistFaultError` when set.

        Returns
        -------
        float
            The last velocity read (°/s).
        """
        if not (math.isfinite(tol_dps) and tol_dps > 0 and math.isfinite(timeout_s)):
            raise ValueError(f"tolerance must be > 0 and timeout finite ({tol_dps}, {timeout_s})")
        clk = self.clock if clock is None else clock
        t0 = clk.now()
        since: float | None = None
        while True:
            v = self.velocity_dps()
            if check_faults:
                fault = self.axis_fault()
                if fault:
                    raise SoloistFaultError(
                        self.name,
                        "wait_for_velocity",
                        f"axis fault {', '.join(flag_names(fault))} while waiting for "
                        f"{rate_dps:g} °/s (at {v:.4f} °/s)",
                        fault,
                    )
            now = clk.now()
            if abs(v - rate_dps) <= tol_dps:
                since = now if since is None else since
                if now - since >= hold_s:
                    return v
            else:
                since = None
            if now - t0 >= timeout_s:
                raise SoloistTimeoutError(
                    self.name,
                    "wait_for_velocity",
                    f"velocity {v:.4f} °/s not within {tol_dps:g} °/s of {rate_dps:g} °/s "
                    f"after {now - t0:.3g} s",
                )
            clk.sleep(self.poll_s)

    def rest_timeout_s(self, speed_dps: float) -> float:
        """Bound of the wait for rest from ``speed_dps`` at ``accel_dps2`` (1.5× + 2 s)."""
        return 1.5 * abs(speed_dps) / self.accel_dps2 + 2.0 + 2 * self.poll_s

    # ------------------------------------------------------------------ safe state
    def safe_state(self) -> list[str]:
        """Decelerate to rest at ``accel_dps2``, wait (bounded), disable; then check.

        Every step is tried even when an earlier one failed (a failed stop is followed by
        ABORT). The end state is then read back: disabled and at rest.

        Returns
        -------
        list of str
            Steps that failed although the table ended safe, and an active fault (left
            unacknowledged: a person should look at its cause). Empty when all went well.

        Raises
        ------
        SoloistSafeStateError
            The table could not be confirmed at rest and disabled; ``problems`` lists every
            failed step and what the check found.
        """
        problems: list[str] = []

        def attempt(label: str, step: Any) -> bool:
            try:
                step()
            except Exception as exc:  # keep going: every step must be tried
                problems.append(f"{label}: {exc}")
                return False
            return True

        attempt("set ramp rate", lambda: self.set_ramp_rate(self.accel_dps2))
        if not attempt("stop", self.stop):
            attempt("abort", self.abort)
        speed = [self.max_rate_dps]
        attempt("read velocity", lambda: speed.__setitem__(0, self.velocity_dps()))
        bound_s = self.rest_timeout_s(speed[0])
        attempt(
            "wait for rest",
            lambda: self.wait_for_velocity(
                0.0, self.rest_tol_dps, bound_s, check_faults=False, hold_s=self.poll_s
            ),
        )
        attempt("disable", self.disable)
        final: list[str] = []
        notes: list[str] = []
        try:
            status = self.axis_status()
            v = self.velocity_dps()
            if AxisStatus.ENABLED in status:
                final.append("check: axis still enabled")
            if abs(v) > self.rest_tol_dps:
                final.append(f"check: table still turning at {v:.4f} °/s")
        except Exception as exc:
            final.append(f"check: could not read the axis back: {exc}")
        try:
            fault = self.axis_fault()
            if fault:
                notes.append(f"axis fault {', '.join(flag_names(fault))} active (not acknowledged)")
        except Exception as exc:
            notes.append(f"axis fault word unread: {exc}")
        if final:
            raise SoloistSafeStateError(self.name, problems + final + notes)
        return problems + notes

    # ------------------------------------------------------------------ run file
    def snapshot(self) -> dict[str, Any]:
        """Settings and readings in plain types (for the run file); failed reads under
        ``errors`` rather than raising."""
        snap: dict[str, Any] = {
            "link": self.link_description,
            "max_rate_dps": self.max_rate_dps,
            "max_accel_dps2": self.max_accel_dps2,
            "accel_dps2": self.accel_dps2,
            "ramp_rate_written_dps2": self._ramp_rate_dps2,
            "commanded_rate_dps": self._commanded_rate_dps,
            "timeout_s": self.timeout_s,
            "query_retries": self.query_retries,
            "commands": dataclasses.asdict(self.commands),
        }
        errors: dict[str, str] = {}
        readings: dict[str, Any] = {}
        for key, read in (
            ("position_deg", self.position_deg),
            ("velocity_dps", self.velocity_dps),
            ("ramp_rate_dps2", self.ramp_rate_dps2),
        ):
            try:
                readings[key] = read()
            except SoloistError as exc:
                errors[key] = str(exc)
        for key, flags in (("axis_status", self.axis_status), ("axis_fault", self.axis_fault)):
            try:
                word = flags()
                readings[key] = {"word": int(word), "flags": flag_names(word)}
            except SoloistError as exc:
                errors[key] = str(exc)
        snap["readings"] = readings
        snap["errors"] = errors
        return snap
