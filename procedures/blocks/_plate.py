"""Hot-plate block: limits, ramping to a plateau, the band suspender, dwell, heater off, cooling.

Every function takes the plate (or a :class:`PlateLog`, which holds the run and the plate) and
plain numbers: no protocol config. A protocol checks the limits before anything is touched
(:func:`check_plate_limits`, then :func:`check_safety_dial`, a query), then per plateau
``heat_to`` → :func:`wait_reach` → :func:`plate_band` (a context in which the run's checkpoints
hold while the plate is out of band) → :func:`dwell`; on every exit path :func:`heater_off`, and
after a normal end :func:`cool_down`.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from drivers.ika import HotPlate, HotPlateError
from labgyro.core import InstrumentError, InterlockError, StationConfigError
from labgyro.run import Result, Run, Suspender
from labgyro.station import Station

__all__ = [
    "PLATE_SUSPENDER",
    "PlateLog",
    "PlateauNotReachedError",
    "check_plate_limits",
    "check_safety_dial",
    "cool_down",
    "dwell",
    "heater_off",
    "plate_band",
    "plate_suspender",
    "start_plate",
    "wait_reach",
]

#: Name of the plate suspender.
PLATE_SUSPENDER = "plate temperature"


class PlateauNotReachedError(InstrumentError):
    """The plate did not reach a plateau's setpoint within the timeout."""


def check_plate_limits(
    station: Station, temps_c: Sequence[float], watchdog_s: int | None
) -> HotPlate:
    """The station's hot plate, after the checks that need no instrument.

    Raises :class:`StationConfigError` (no hot plate), :class:`InterlockError` (a setpoint above
    the station's ``max_temp_c``, ``safe_temp_c`` above it), :class:`ValueError` (a non-integral
    setpoint, a watchdog outside 20..1500 s).
    """
    plate = station.plate
    if plate is None:
        raise StationConfigError(
            station.source,
            "instruments.hotplate",
            "the thermal protocol needs a hot plate (section instruments.hotplate)",
        )
    for t in temps_c:
        plate.check_setpoint_c(t)  # InterlockError above max_temp_c, ValueError if not whole
    hp = station.config.instruments.hotplate
    if hp is not None and hp.safe_temp_c > plate.max_temp_c:
        raise InterlockError(f"safe_temp_c {hp.safe_temp_c} above max_temp_c")
    if watchdog_s is not None and not 20 <= watchdog_s <= 1500:
        raise ValueError(f"watchdog_s must be 20..1500 s, got {watchdog_s}")
    return plate


def check_safety_dial(plate: HotPlate, temps_c: Sequence[float]) -> None:
    """Refuse a plateau above the plate's safety dial (``IN_SP_3``, a query: nothing is sent)."""
    dial = plate.safety_temp_c()
    top = max(temps_c)
    if top > dial:
        raise InterlockError(
            f"{plate.name}: plateau {top:g} °C is above the plate's safety temperature "
            f"({dial:g} °C, IN_SP_3); nothing was sent"
        )


def start_plate(plate: HotPlate, watchdog_s: int | None) -> None:
    """Known state (heater off, watchdog off, a latched ER 2 cleared), then arm the watchdog."""
    plate.reset()
    if watchdog_s is not None:
        plate.set_watchdog(int(watchdog_s))


class PlateLog:
    """Plate readings: logged to the run, kept for the plateau's means."""

    def __init__(self, run: Run, plate: HotPlate, has_probe: bool = True) -> None:
        self.run = run
        self.plate = plate
        self.has_probe = has_probe
        self.plate_c: list[float] = []
        self.probe_c: list[float] = []
        self._fresh: float | None = None

    def latest(self) -> float:
        """The last reading if none was asked for since, else a new one (the suspender)."""
        temp = self.read() if self._fresh is None else self._fresh
        self._fresh = None
        return temp

    def read(self, *, keep: bool = False) -> float:
        """Read (and log) the plate sensor; with ``keep`` also the probe, kept for the means."""
        temp = self.plate.plate_temp_c()
        self._fresh = temp
        self.run.log("plate_temp", temp, units="degC", long_name="plate sensor (IN_PV_2)")
        if keep:
            self.plate_c.append(temp)
            if self.has_probe:
                try:
                    probe = self.plate.probe_temp_c()
                except HotPlateError:
                    self.has_probe = False  # no probe plugged in: stop asking
                else:
                    self.probe_c.append(probe)
                    self.run.log("probe_temp", probe, units="degC", long_name="probe (IN_PV_1)")
        return temp

    def reset(self) -> None:
        """Forget the kept readings (a new set of sweeps)."""
        self.plate_c.clear()
        self.probe_c.clear()


def wait_reach(
    log: PlateLog,
    setpoint_c: float,
    *,
    tol_c: float,
    timeout_s: float,
    poll_s: float,
    where: str,
) -> float:
    """Poll until the plate is within ``tol_c`` of ``setpoint_c``; the time it took (clock s).

    Raises :class:`PlateauNotReachedError` after ``timeout_s``.
    """
    run = log.run
    clock = run.clock
    t0 = clock.now()
    history: list[tuple[float, float]] = []
    while True:
        run.checkpoint(where)
        temp = log.read()
        now = clock.now()
        history.append((now, temp))
        if abs(temp - setpoint_c) <= tol_c:
            return now - t0
        if now - t0 >= timeout_s:
            raise _not_reached(log.plate, setpoint_c, history, tol_c=tol_c, timeout_s=timeout_s)
        clock.sleep(poll_s)


def _not_reached(
    plate: HotPlate,
    setpoint_c: float,
    history: Sequence[tuple[float, float]],
    *,
    tol_c: float,
    timeout_s: float,
) -> PlateauNotReachedError:
    """The error of a plateau not reached: where the plate is and how fast it moves."""
    now, temp_c = history[-1]
    recent = [(t, v) for t, v in history if t >= now - 300.0]
    rate = (
        (recent[-1][1] - recent[0][1]) / (recent[-1][0] - recent[0][0]) * 60.0
        if len(recent) > 1 and recent[-1][0] > recent[0][0]
        else math.nan
    )
    dial = ""
    with contextlib.suppress(HotPlateError):
        dial = f", safety dial {plate.safety_temp_c():g} °C (IN_SP_3)"
    return PlateauNotReachedError(
        plate.name,
        f"plateau {setpoint_c:g} °C",
        f"not reached within {timeout_s:g} s: plate at {temp_c:.1f} °C "
        f"(tolerance ±{tol_c:g} °C), changing {rate:+.2f} °C/min over the "
        f"last 5 min{dial}; check the heater, the safety dial and reach_timeout_s",
    )


def plate_suspender(
    log: PlateLog,
    setpoint_c: float,
    *,
    band_c: float,
    timeout_s: float,
    resume_after_s: float,
    poll_s: float,
) -> Suspender:
    """Holds while the plate is within ``band_c`` of the plateau's setpoint."""

    def condition() -> tuple[bool, Any, str]:
        temp = log.latest()
        dev = temp - setpoint_c
        text = (
            f"{log.plate.name}: plate at {temp:.2f} °C, {dev:+.2f} °C from the "
            f"{setpoint_c:g} °C plateau (band ±{band_c:g} °C)"
        )
        return bool(abs(dev) <= band_c), temp, text

    return Suspender(
        PLATE_SUSPENDER,
        condition,
        timeout_s=timeout_s,
        resume_after_s=resume_after_s,
        poll_s=poll_s,
    )


@contextlib.contextmanager
def plate_band(
    log: PlateLog,
    setpoint_c: float,
    *,
    band_c: float | None,
    timeout_s: float,
    resume_after_s: float,
    poll_s: float,
) -> Iterator[None]:
    """While inside, the run's checkpoints hold while the plate is out of band (None: no band)."""
    if band_c is None:
        yield
        return
    log.run.add_suspender(
        plate_suspender(
            log,
            setpoint_c,
            band_c=float(band_c),
            timeout_s=timeout_s,
            resume_after_s=resume_after_s,
            poll_s=poll_s,
        )
    )
    try:
        yield
    finally:
        with contextlib.suppress(KeyError, RuntimeError):
            log.run.remove_suspender(PLATE_SUSPENDER)


def dwell(log: PlateLog, duration_s: float, poll_s: float, where: str) -> float:
    """Dwell ``duration_s`` polling the plate; time suspended does not count (returned)."""
    run = log.run
    clock = run.clock
    end = clock.now() + duration_s
    suspended = 0.0
    while end - clock.now() > 1e-9:
        t, n = clock.now(), len(run.suspensions)
        run.checkpoint(where)
        if len(run.suspensions) > n:
            waited = clock.now() - t
            suspended += waited
            end += waited
        clock.sleep(min(poll_s, end - clock.now()))
        log.read()
    return suspended


def heater_off(run: Run, plate: HotPlate) -> None:
    """STOP_1 on every exit path (the run's safe state repeats it); never raises."""
    try:
        plate.safe_state()
    except Exception as exc:
        with contextlib.suppress(Exception):
            run.write_results({"heater_off_error": Result(f"{type(exc).__name__}: {exc}", None)})
    with contextlib.suppress(Exception):
        plate.reset()  # disarm the watchdog (it would latch ER 2 after the run)


def cool_down(
    log: PlateLog,
    safe_temp_c: float,
    *,
    timeout_s: float,
    poll_s: float,
    progress: Callable[[float, str], None] | None = None,
) -> None:
    """Wait (heater off) until the plate is below ``safe_temp_c``, at most ``timeout_s``.

    Polls every ``max(poll_s, 30 s)``; writes ``final_plate_temp_c``, ``cool_down_s`` and
    ``cooled`` (not a failure if it takes longer). ``progress(fraction, message)`` is told
    at every poll how far the cool-down is: the larger of the fraction of the temperature
    drop done (from the first reading to ``safe_temp_c``) and of ``timeout_s`` spent, below
    1 until it ends, then 1.
    """
    run = log.run
    clock = run.clock
    t0 = clock.now()
    temp = math.nan
    first = math.nan
    with contextlib.suppress(HotPlateError):
        while True:
            temp = log.read()
            first = temp if math.isnan(first) else first
            if temp <= safe_temp_c or clock.now() - t0 >= timeout_s:
                break
            if progress is not None:
                drop = first - safe_temp_c
                done = (first - temp) / drop if drop > 0 else 0.0
                frac = max(done, (clock.now() - t0) / timeout_s if timeout_s > 0 else 0.0)
                msg = f"cooling: {temp:.1f} °C, to {safe_temp_c:g} °C"
                progress(min(max(frac, 0.0), 0.99), msg)
            clock.sleep(max(poll_s, 30.0))
    if progress is not None:
        progress(1.0, f"cooled to {temp:.1f} °C in {clock.now() - t0:.0f} s")
    run.write_results(
        {
            "final_plate_temp_c": Result(temp, "degC"),
            "cool_down_s": Result(clock.now() - t0, "s"),
            "cooled": Result(bool(temp <= safe_temp_c), None),
        }
    )
