"""The rate-table block: the station's Soloist checked against its limits, ramped, held at a
rate and polled (velocity feedback and fault word, one row per poll), made safe on a fault;
and the cyclic rate schedules of a rate-table run."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

from drivers.aerotech import (
    Soloist,
    SoloistError,
    SoloistFaultError,
    SoloistTimeoutError,
    flag_names,
)
from labgyro.core import InstrumentError, StationConfigError
from labgyro.run import DataStream, Field, Result
from labgyro.station import Station

__all__ = [
    "PHASE_DWELL",
    "PHASE_RAMP",
    "PHASE_RETURN",
    "PHASE_SETTLE",
    "TABLE_FIELDS",
    "RateTableError",
    "TableMotion",
    "TablePlan",
    "check_table_idle",
    "cyclic_rates",
    "pass_directions",
    "plan_table",
    "require_table",
    "table_fault_results",
    "table_safe_state",
]

#: the phase column of the table polls
PHASE_RAMP, PHASE_SETTLE, PHASE_DWELL, PHASE_RETURN = 0, 1, 2, 3

#: one row per poll of the table
TABLE_FIELDS = [
    Field("time", "s", long_name="time since the run started"),
    Field("velocity", "deg/s", long_name="table velocity feedback"),
    Field("rate_cmd", "deg/s", long_name="commanded table rate"),
    Field("step", "1", dtype="i4", long_name="step index (-1: return to rest)"),
    Field("phase", "1", dtype="i1", long_name="0 ramp, 1 settle, 2 dwell, 3 return to rest"),
]


class RateTableError(InstrumentError):
    """The rate-table run failed at a step (table fault, dropped link, timeout)."""


# ---------------------------------------------------------------------------------- schedules
def cyclic_rates(step: float, top: float) -> tuple[float, ...]:
    """0, +step … +top, back down to 0, −step … −top, back up to 0 (°/s)."""
    if not (math.isfinite(step) and math.isfinite(top) and 0 < step <= top):
        raise ValueError(f"need 0 < step ({step}) <= top ({top})")
    up = [min(step * k, top) for k in range(1, math.ceil(top / step - 1e-9) + 1)]
    down = up[-2::-1]
    return (0.0, *up, *down, 0.0, *(-r for r in up), *(-r for r in down), 0.0)


def pass_directions(rates_dps: Sequence[float]) -> tuple[int, ...]:
    """Pass direction of each step: +1 reached from below (up), −1 from above (down).

    The first step counts as reached from rest (0 °/s); a repeated rate keeps the previous
    step's direction.
    """
    out: list[int] = []
    prev, d = 0.0, 1
    for r in rates_dps:
        if r != prev:
            d = 1 if r > prev else -1
        out.append(d)
        prev = r
    return tuple(out)


# ---------------------------------------------------------------------------------- checks
def require_table(station: Station) -> Soloist:
    """The station's rate table; :class:`StationConfigError` if it has none."""
    table: Soloist | None = getattr(station, "table", None)
    if table is None:
        raise StationConfigError(
            station.source,
            "instruments.soloist",
            "this station has no rate table (add an instruments.soloist section)",
        )
    return table


@dataclass(frozen=True)
class TablePlan:
    """The table of a run and its checked rates and ramp rate."""

    table: Soloist
    rates_dps: tuple[float, ...]
    accel_dps2: float

    def rest_timeout_s(self) -> float:
        """Bound on a return to rest from any of the rates."""
        return 1.5 * max(abs(r) for r in self.rates_dps) / self.accel_dps2 + 5.0

    def ramp_timeout_s(self, from_dps: float, to_dps: float) -> float:
        """Default bound on a ramp between two rates."""
        return 1.5 * abs(to_dps - from_dps) / self.accel_dps2 + 5.0


def plan_table(station: Station, rates_dps: Sequence[float], accel_dps2: float | None) -> TablePlan:
    """Check every rate and the ramp rate (default: the station's) against the table's limits
    (:class:`InterlockError` before anything moves)."""
    table = require_table(station)
    rates = tuple(table.check_rate(r) for r in rates_dps)
    accel = table.check_accel(table.accel_dps2 if accel_dps2 is None else accel_dps2)
    return TablePlan(table, rates, accel)


def check_table_idle(table: Soloist) -> None:
    """The table must not start in fault (a query: nothing moves)."""
    fault = table.axis_fault()
    if fault:
        raise RateTableError(
            table.name,
            "start",
            f"axis in fault ({', '.join(flag_names(fault))}): clear the cause and "
            "acknowledge it first; nothing was moved",
        )


# ---------------------------------------------------------------------------------- motion
class TableMotion:
    """Commands the table and writes every poll of it to ``polls`` (:data:`TABLE_FIELDS`).

    Parameters
    ----------
    station : Station
        Its clock paces the polls.
    table : Soloist
        The rate table.
    polls : DataStream
        Where each poll is appended.
    t0_s : float
        Station-clock time of the run's origin (the ``time`` column counts from it).
    velocity_tol_dps, hold_s, poll_s : float
        Settle criterion: |velocity − rate| <= tol for ``hold_s``, polled every ``poll_s``.
    max_hold_s : float
        Longest a held row waits for its append (:meth:`poll`'s ``hold``): a poll that holds
        appends every held row when the oldest would be more than this old (station-clock
        seconds since its poll) at the next poll, ``poll_s`` later at most. Default: no bound
        (the rows wait for the next poll that does not hold).
    """

    def __init__(
        self,
        station: Station,
        table: Soloist,
        polls: DataStream,
        *,
        t0_s: float,
        velocity_tol_dps: float,
        hold_s: float,
        poll_s: float,
        max_hold_s: float = math.inf,
    ) -> None:
        if not max_hold_s >= 0:
            raise ValueError(f"max_hold_s must be >= 0, got {max_hold_s}")
        self.clock = station.clock
        self.table = table
        self.polls = polls
        self.t0_s = t0_s
        self.velocity_tol_dps = velocity_tol_dps
        self.hold_s = hold_s
        self.poll_s = poll_s
        self.max_hold_s = max_hold_s
        self.commanded_dps = 0.0
        self._held: list[tuple[float, float, float, int, int]] = []

    def append_held(self) -> None:
        """Append the rows of the polls made so far and not yet appended (one append)."""
        rows, self._held = self._held, []
        if rows:
            t, v, cmd, step, phase = zip(*rows, strict=True)
            self.polls.append(time=t, velocity=v, rate_cmd=cmd, step=step, phase=phase)

    def enable(self, accel_dps2: float) -> None:
        """Set the ramp rate and enable the axis (commanded rate: rest)."""
        self.table.set_ramp_rate(accel_dps2)
        self.table.enable()
        self.commanded_dps = 0.0

    def at_rest(self) -> bool:
        """Whether the velocity feedback is within tolerance of 0 (one query, not recorded)."""
        return abs(self.table.velocity_dps()) <= self.velocity_tol_dps

    def move(
        self, rate_dps: float, timeout_s: float, phase: int, step: int, *, hold: bool = False
    ) -> float:
        """Command ``rate_dps`` (FREERUN) and wait until the table holds it (:meth:`wait`)."""
        self.table.run_velocity(rate_dps)
        self.commanded_dps = rate_dps
        return self.wait(rate_dps, timeout_s, phase, step, hold=hold)

    def poll(self, phase: int, step: int, *, hold: bool = False) -> float:
        """Read velocity and fault word, append them; :class:`SoloistFaultError` on a fault.

        ``hold``: the row is kept to be appended with the next poll that does not hold (or at
        :meth:`append_held`) in one append, with its own time; a fault appends it at once,
        and so does a held poll after which the oldest held row would wait past
        ``max_hold_s``.
        """
        v = self.table.velocity_dps()
        fault = self.table.axis_fault()
        t = self.clock.now() - self.t0_s
        held = self._held
        held.append((t, v, self.commanded_dps, step, phase))
        # held: appended now if the oldest row would be more than max_hold_s old at the next
        # poll (polls come every poll_s at most)
        if not hold or fault or t - held[0][0] + self.poll_s > self.max_hold_s + 1e-9:
            self.append_held()
        if fault:
            raise SoloistFaultError(
                self.table.name,
                "AXISFAULT()",
                f"axis fault {', '.join(flag_names(fault))} at {v:.4f} °/s "
                f"(commanded {self.commanded_dps:+g} °/s)",
                fault,
            )
        return v

    def wait(
        self, rate_dps: float, timeout_s: float, phase: int, step: int, *, hold: bool = False
    ) -> float:
        """Poll until the velocity feedback holds within tolerance of ``rate_dps`` for
        ``hold_s``; :class:`SoloistTimeoutError` after ``timeout_s``.

        ``hold``: the rows of the polls after the first are held (:meth:`poll`), appended by
        a later poll, at ``max_hold_s`` or by :meth:`append_held`; any error appends them
        first. The first poll, right after the command, appends its row (and any held) at
        once: the held rows' ``max_hold_s`` counts from the ramp's second poll.
        """
        with self._appending_held_on_error() if hold else contextlib.nullcontext():
            return self._wait(rate_dps, timeout_s, phase, step, hold)

    def _wait(self, rate_dps: float, timeout_s: float, phase: int, step: int, hold: bool) -> float:
        clk = self.clock
        t_begin = clk.now()
        since: float | None = None
        first = True
        while True:
            v = self.poll(phase, step, hold=hold and not first)
            first = False
            now = clk.now()
            if abs(v - rate_dps) <= self.velocity_tol_dps:
                since = now if since is None else since
                if now - since >= self.hold_s:
                    return v
            else:
                since = None
            if now - t_begin >= timeout_s:
                raise SoloistTimeoutError(
                    self.table.name,
                    "velocity",
                    f"velocity {v:.4f} °/s not within {self.velocity_tol_dps:g} °/s of "
                    f"{rate_dps:+g} °/s after {now - t_begin:.3g} s",
                )
            clk.sleep(self.poll_s)

    def watch(self, duration_s: float, phase: int, step: int, *, hold: bool = False) -> None:
        """Wait ``duration_s`` on the station clock, polling the table (``hold``: as
        :meth:`wait`)."""
        clk = self.clock
        t_end = clk.now() + duration_s
        with self._appending_held_on_error() if hold else contextlib.nullcontext():
            while clk.now() < t_end - 1e-12:
                clk.sleep(min(self.poll_s, t_end - clk.now()))
                self.poll(phase, step, hold=hold)

    @contextlib.contextmanager
    def _appending_held_on_error(self) -> Iterator[None]:
        """Any error in the block appends the held rows first (the fault's rows on file)."""
        try:
            yield
        except BaseException:
            with contextlib.suppress(Exception):  # the block's error is the one to report
                self.append_held()
            raise


# ---------------------------------------------------------------------------------- faults
def table_safe_state(station: Station, table: Soloist) -> tuple[str, dict[str, Result]]:
    """The station's safe state at once; a sentence on the outcome and its results.

    Returns the sentence ("the table was stopped and disabled and the drive outputs were
    turned off", or which could not be confirmed) and the ``safe_state*`` results.
    """
    outcome = station.safe_state()
    problem = outcome.get(table.name)
    hf2_problem = outcome.get(station.hf2.name)
    parts = [
        "the table was stopped and disabled"
        if problem is None
        else f"the table could NOT be confirmed safe ({problem})",
        "the drive outputs were turned off"
        if hf2_problem is None
        else f"the drive outputs could NOT be confirmed off ({hf2_problem})",
    ]
    sentence = " and ".join(parts)
    results = {
        "safe_state_table": Result("ok" if problem is None else str(problem), None),
        "safe_state_notes": Result("; ".join(station.table_safe_state_notes), None),
        "safe_state": Result(sentence, None),
    }
    return sentence, results


def table_fault_results(exc: BaseException) -> dict[str, Result]:
    """``table_fault*`` results of a table error (none for any other exception)."""
    if not isinstance(exc, SoloistError):
        return {}
    flags = getattr(exc, "fault", None)
    return {
        "table_fault": Result(str(exc), None),
        "table_fault_flags": Result(", ".join(flag_names(flags)) if flags else "", None),
        "table_fault_kind": Result(type(exc).__name__, None),
    }
