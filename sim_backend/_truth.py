"""What the simulator knows about a die, and its recorder beside the measurement.

:class:`DieTruth` is the typed state of one simulated die under its present drive, rate
and temperature (:meth:`SimBench.truth <sim_backend.SimBench.truth>`). A
:class:`TruthRecorder` is the run subscriber the simulated station gives every run
(:attr:`Station.run_subscribers <labgyro.station.Station.run_subscribers>`): whenever the
run appends to a data group or writes results, it appends one row of each die's truth to
``/entry/sim_truth/<device>/<name>`` (``<name>`` the data group's, or ``results``), so a
run file of the simulated bench carries, beside every measurement, what it should have
found. Procedures know nothing of it. Each table is one 2-D dataset (a matrix table of
:data:`COLUMNS`, with its column names, units and dtypes as attributes); files written
before hold a group of one dataset per column, which every reader here reads the same.
"""

from __future__ import annotations

import dataclasses
import math
import operator
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import h5py
import numpy as np

from labgyro.run import read_table_any

if TYPE_CHECKING:
    from sim_backend._bench import DieState, SimBench

__all__ = [
    "TRUTH_GROUP",
    "DieTruth",
    "TruthRecorder",
    "conservative_frequencies_hz",
    "mean_frequency_hz",
    "read_truth",
    "read_truth_table",
    "truth_at",
    "truth_path",
]

#: Group (under ``/entry``) the truth recorder writes to.
TRUTH_GROUP = "sim_truth"
#: Table name of the truth taken when a run writes results.
RESULTS_TABLE = "results"


@dataclass(frozen=True)
class DieTruth:
    """What the simulator knows about a die under its present drive (for validation).

    Frequencies of the coupled modes under the present drive (electrostatic softening) and
    rate, where a resonance fit finds them; their free-decay (damped) and bent (with the
    amplitude-dependent spring of the present motion) values; the mechanical values; the
    effective Q (damping c = m ω0/Q is fixed, so a softened mode has Q ω_eff/ω0); the port
    capacitances, the drive at the die, the static pull-in, the rate, the die temperature
    and the contact state; and the two eigenmodes named by their orbit (``plus``: x leads
    z), which a circular drive tracks (the drive/sense naming then picks by the larger axis,
    i.e. the lower eigenmode at matched modes, which is even in the rate).
    """

    f0_hz: float
    f_drive_hz: float
    f_sense_hz: float
    f_drive_damped_hz: float
    f_drive_bent_hz: float
    f_sense_bent_hz: float
    f_sense_damped_hz: float
    f0_mechanical_hz: float
    f_sense_mechanical_hz: float
    q: float
    q_sense: float
    q_mechanical: float
    port_capacitance_f: float
    port_capacitance_side_f: float
    vdc_at_die_v: float
    vac_at_die_pk_v: float
    static_pull_in_v: float
    rate_dps: float
    temp_c: float
    contact: bool
    #: the eigenmodes named by their orbit (x leading / lagging z), bent by the present
    #: motion: what a circular drive's PLL tracks (with matched modes f0 ± κΩ/2π)
    f_orbit_plus_bent_hz: float = float("nan")
    f_orbit_minus_bent_hz: float = float("nan")
    #: the die's own frequency noise y = δf/f (white, flicker, random walk), which none of
    #: the frequencies above contains: ∫ y dt of each mode over the time it moved since the
    #: bench was built, and that time. A measurement over [t1, t2] finds its mode at
    #: f (1 + ΔI/ΔT) (:func:`mean_frequency_hz`); without it a 10 s track of crab-leg-2
    #: sat 0.04-0.30 mHz (0.21 rms) from the truth at seeds 1-8, its error bars 0.05 mHz
    y_drive_integral_s: float = float("nan")
    y_drive_time_s: float = float("nan")
    y_sense_integral_s: float = float("nan")
    y_sense_time_s: float = float("nan")

    UNITS: ClassVar[dict[str, str]] = {
        "y_drive_integral_s": "s",
        "y_drive_time_s": "s",
        "y_sense_integral_s": "s",
        "y_sense_time_s": "s",
        "port_capacitance_f": "F",
        "port_capacitance_side_f": "F",
        "vdc_at_die_v": "V",
        "vac_at_die_pk_v": "V",
        "static_pull_in_v": "V",
        "rate_dps": "deg/s",
        "temp_c": "degC",
    }

    def __getitem__(self, name: str) -> float | bool:
        """``truth["f0_hz"]``: a field by name (KeyError for an unknown one)."""
        if name not in self.__dataclass_fields__:
            raise KeyError(name)
        value: float | bool = getattr(self, name)
        return value

    def as_dict(self) -> dict[str, float | bool]:
        """Field name -> value."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def units(cls) -> dict[str, str]:
        """Field name -> unit (``Hz`` for ``*_hz``, ``1`` for Q and the contact flag)."""
        out: dict[str, str] = {}
        for f in dataclasses.fields(cls):
            if f.name in cls.UNITS:
                out[f.name] = cls.UNITS[f.name]
            else:
                out[f.name] = "Hz" if f.name.endswith("_hz") else "1"
        return out


#: The columns of a truth table, in order: every :class:`DieTruth` field, then ``time_s``.
COLUMNS: tuple[str, ...] = (*(f.name for f in dataclasses.fields(DieTruth)), "time_s")
_FIELD_VALUES = operator.attrgetter(*COLUMNS[:-1])
_UNITS: dict[str, str] = {**DieTruth.units(), "time_s": "s"}
#: The flag columns of a truth table (stored 0/1, read back as bool).
_BOOLS: frozenset[str] = frozenset({"contact"})


def conservative_frequencies_hz(
    K: np.ndarray, G: np.ndarray, mass_kg: float
) -> tuple[float, float, tuple[float, float] | None] | None:
    """The natural frequencies of ``K``, ``G`` (damping dropped), in closed form, Hz.

    ``(f_drive, f_sense, (f_plus, f_minus))``: the two roots of
    ``det(K − ω² m I + j ω G) = 0`` with ``G = [[0, −g], [g, 0]]``, a quadratic in ω²,
    ``m² ω⁴ − (m (k_z + k_x) + g²) ω² + k_z k_x − k_q² = 0``, named as
    :meth:`GyroModel.mode_frequencies_hz` (by the larger ``z`` share of the eigenvector)
    and :meth:`GyroModel.orbit_frequencies_hz` (``plus``: ``x`` leads ``z``) name them. Its
    discriminant is written as a sum of squares and the lower root from the roots' product,
    so that nearly matched modes lose no digits. The same numbers as the two methods' 4×4
    eigenvalue problems (to rounding) at a tenth of their cost: a recording takes a truth
    row at every poll.

    None where the closed form does not name what those methods name: a stiffness not
    positive (past a pull-in one mode no longer oscillates) or two eigenvectors of one
    ``z`` share; the orbit pair is None without rate (``g = 0``: the eigenmodes are linear,
    and which one is ``plus`` is left to the 4×4 problem's rounding).
    """
    kz, kx, kq, g = float(K[0, 0]), float(K[1, 1]), float(K[0, 1]), float(G[1, 0])
    m = float(mass_kg)
    prod = kz * kx - kq * kq
    if not (kz > 0.0 and kx > 0.0 and prod > 0.0):
        return None
    disc = m * m * ((kz - kx) ** 2 + 4.0 * kq * kq) + g * g * (2.0 * m * (kz + kx) + g * g)
    w2_hi = (m * (kz + kx) + g * g + math.sqrt(disc)) / (2.0 * m * m)
    w2_lo = prod / (m * m * w2_hi)
    share: list[float] = []
    lead: list[float] = []
    for w2 in (w2_hi, w2_lo):
        w = math.sqrt(w2)
        # an eigenvector from the better conditioned row of D(ω) q = 0
        r0 = (kz - m * w2, complex(kq, -w * g))
        r1 = (complex(kq, w * g), kx - m * w2)
        if abs(r0[0]) + abs(r0[1]) >= abs(r1[0]) + abs(r1[1]):
            z, x = complex(r0[1]), complex(-r0[0])
        else:
            z, x = complex(-r1[1]), complex(r1[0])
        share.append(abs(z) / max(abs(z) + abs(x), 1e-300))
        lead.append(math.atan2((x / z).imag, (x / z).real) if abs(z) > 1e-300 else math.pi / 2)
    if share[0] == share[1]:
        return None
    f_hi, f_lo = (math.sqrt(w2) / (2.0 * math.pi) for w2 in (w2_hi, w2_lo))
    f_z, f_x = (f_hi, f_lo) if share[0] > share[1] else (f_lo, f_hi)
    in_hi, in_lo = (0.0 < a < math.pi for a in lead)
    if g == 0.0 or in_hi == in_lo:
        return f_z, f_x, None
    return f_z, f_x, ((f_hi, f_lo) if in_hi else (f_lo, f_hi))


def truth_path(device_id: str, name: str = RESULTS_TABLE) -> str:
    """Path (under ``/entry``) of a die's truth table recorded with data group ``name``."""
    return f"{TRUTH_GROUP}/{device_id}/{name}"


class _Taken:
    """A die's state taken at a poll (:meth:`SimBench.truth_state`) and, once computed, its
    truth row's field values (shared by the tables of one poll)."""

    __slots__ = ("state", "values")

    def __init__(self, state: DieState) -> None:
        self.state = state
        self.values: tuple[float | bool, ...] | None = None


#: a pending truth row: the state taken and the run's time then
_Row = tuple[_Taken, float]


class TruthRecorder:
    """Run subscriber writing each die's :class:`DieTruth` beside the run's data.

    On an ``append`` event of data group ``name`` and on a ``results`` event (table
    ``results``), one row per die of the bench is appended to
    ``/entry/sim_truth/<device>/<name>`` (a matrix table of the columns :data:`COLUMNS`), at
    the moment of the event: under the drive, rate and temperature the appended data was
    taken at. Each row also has ``time_s`` (the run's elapsed time, the data's time axis:
    :func:`truth_at`).
    Appends to a group that come less than ``min_interval_s`` of lab time after its last
    recorded row are not recorded (a
    recording's polls: the truth moves slowly, and computing it costs milliseconds);
    results always are.

    The rows of a recording's polls are taken at each poll — the die's state then
    (:meth:`SimBench.truth_state`, a copy) — and computed and written to the file in
    batches: the same numbers bit for bit as a row computed at its poll, computed together
    (in a run, a row computed between two calls of the compiled loop costs ~2.5x the CPU
    of one computed beside the others: the numpy and LAPACK code is cold), and written as
    rows of one matrix table (:meth:`Run.write_table_matrix`: one 2-D dataset, one HDF5
    resize and write per batch; a file that already holds the table as a group of columns,
    written before, resumed, gets them as columns). A batch is
    written when ``max_pending_wall_s`` of wall time has passed since the table's last
    write (the run's own flush interval: the truth is as durable as the data), when
    ``batch_rows`` are pending, and whatever is pending when the run writes results or
    closes. A process killed mid-run therefore loses at most the truth rows of the last
    wall second (and of the run's unflushed data), never a flushed measurement.

    Parameters
    ----------
    bench : SimBench
        The bench whose dies are recorded.
    min_interval_s : float
        Shortest lab time between two recorded rows of one data group.
    batch_rows : int
        Rows of one table taken before they are written (1: every row at once).
    max_pending_s : float
        Lab time: a row taken this long after the table's previous one (a sparse recording,
        e.g. a thermal plateau's) is written at once, so a killed run keeps it.
    max_pending_wall_s : float
        Wall time after which the pending rows of a table are written even if the batch is
        not full (1 s: the run's flush interval, the durability promise of its data).
    """

    def __init__(
        self,
        bench: SimBench,
        min_interval_s: float = 0.25,
        batch_rows: int = 4096,
        max_pending_s: float = 5.0,
        max_pending_wall_s: float = 1.0,
    ) -> None:
        if int(batch_rows) < 1:
            raise ValueError(f"batch_rows must be at least 1, got {batch_rows!r}")
        self.bench = bench
        self.min_interval_s = float(min_interval_s)
        self.batch_rows = int(batch_rows)
        self.max_pending_s = float(max_pending_s)
        self.max_pending_wall_s = float(max_pending_wall_s)
        self._written_wall: dict[tuple[int, str], float] = {}  # (run, table) -> last write
        self._last: dict[tuple[int, str], float] = {}
        self._taken: dict[tuple[int, str], float] = {}  # (run, table) -> its last row's time
        self._pending: dict[tuple[int, str], tuple[Any, list[_Row]]] = {}
        self._states: dict[str, tuple[tuple[Any, ...], _Taken]] = {}  # device -> last taken

    def __call__(self, event: Any) -> None:
        if event.kind == "append" and event.name:
            key = (id(event.run), str(event.name))
            now = float(event.run.elapsed_s())
            last = self._last.get(key)
            if last is not None and now - last < self.min_interval_s:
                return
            self._last[key] = now
            self._take(event.run, str(event.name))
        elif event.kind == "results":
            self.flush(event.run)
            self.record(event.run, RESULTS_TABLE)
        elif event.kind == "close":
            self.flush(event.run)
            self._last = {k: v for k, v in self._last.items() if k[0] != id(event.run)}
            self._taken = {k: v for k, v in self._taken.items() if k[0] != id(event.run)}
            self._written_wall = {
                k: v for k, v in self._written_wall.items() if k[0] != id(event.run)
            }

    def _rows(self, run: Any) -> dict[str, _Row]:
        """Device -> its present state (:meth:`SimBench.truth_state`, a copy) and the run's
        ``time_s``: a row to compute when it is written. A die in the very state of the last
        call (the second data group a poll appends to) shares that call's state, computed
        once."""
        time_s = float(run.elapsed_s())
        rows: dict[str, _Row] = {}
        for d in self.bench.dies:
            key, state = self.bench.truth_state(d)
            kept = self._states.get(d)
            if kept is None or kept[0] != key:
                kept = self._states[d] = (key, _Taken(state))
            rows[d] = (kept[1], time_s)
        return rows

    def _take(self, run: Any, name: str) -> None:
        """Take every die's present state for table ``name``; write the batches that are due."""
        for device_id, row in self._rows(run).items():
            path = truth_path(device_id, name)
            _, rows = self._pending.setdefault((id(run), path), (run, []))
            time_s = row[1]
            previous_s = self._taken.get((id(run), path))
            self._taken[(id(run), path)] = time_s
            rows.append(row)
            sparse = previous_s is None or time_s - previous_s >= self.max_pending_s
            waited_s = time.monotonic() - self._written_wall.get((id(run), path), -math.inf)
            if sparse or len(rows) >= self.batch_rows or waited_s >= self.max_pending_wall_s:
                self._write(run, path, rows)

    def _write(self, run: Any, path: str, rows: list[_Row]) -> None:
        """Compute the truth of ``rows`` (each state once), write them to the table ``path``
        of ``run`` as columns and empty the list."""
        if rows:
            values = [(*self._values_of(taken), time_s) for taken, time_s in rows]
            run.write_table_matrix(path, COLUMNS, values, units=_UNITS, bools=_BOOLS)
            rows.clear()
            self._written_wall[(id(run), path)] = time.monotonic()

    def _values_of(self, taken: _Taken) -> tuple[float | bool, ...]:
        """The :class:`DieTruth` field values of a taken state (computed at its first use)."""
        if taken.values is None:
            taken.values = _FIELD_VALUES(self.bench.truth_of(taken.state))
        return taken.values

    def flush(self, run: Any) -> None:
        """Write every truth row of ``run`` taken and not yet written."""
        for key in [k for k in self._pending if k[0] == id(run)]:
            _, rows = self._pending.pop(key)
            self._write(run, key[1], rows)

    def record(self, run: Any, name: str) -> None:
        """Append every die's present truth to ``sim_truth/<device>/<name>`` of ``run`` now."""
        for device_id, row in self._rows(run).items():
            self._write(run, truth_path(device_id, name), [row])


def read_truth_table(
    path: str | os.PathLike[str], device_id: str, name: str = RESULTS_TABLE
) -> dict[str, np.ndarray] | None:
    """The truth table ``/entry/sim_truth/<device>/<name>`` of a run file (column -> array,
    in column-name order; ``contact`` as bool, the others float64), or None when the file
    has none (a real bench's run).

    Either layout: one 2-D dataset (a matrix table, :meth:`Run.write_table_matrix
    <labgyro.run.Run.write_table_matrix>`: what the recorder writes since issue 19's third
    pass) or a group of one dataset per column (files written before it)."""
    with h5py.File(path, "r") as f:
        table = read_table_any(f.get(f"entry/{truth_path(device_id, name)}"))
    return None if table is None else {col: table[col] for col in sorted(table)}


def read_truth(
    path: str | os.PathLike[str], device_id: str, name: str = RESULTS_TABLE, row: int = -1
) -> DieTruth | None:
    """One row (default the last) of a die's truth table in a run file, or None."""
    table = read_truth_table(path, device_id, name)
    if not table or len(next(iter(table.values()))) == 0:
        return None
    values: dict[str, Any] = {}
    for f in dataclasses.fields(DieTruth):
        if f.name not in table:  # a file written before the field existed
            continue
        v = table[f.name][row]
        values[f.name] = bool(v) if f.name == "contact" else float(v)
    return DieTruth(**values)


def truth_at(
    path: str | os.PathLike[str],
    device_id: str,
    name: str,
    times_s: Sequence[float] | np.ndarray,
) -> dict[str, np.ndarray] | None:
    """A die's truth as recorded with data group ``name`` at the last append at or before
    each of ``times_s`` (the run's time axis); NaN where none was. None without a table.
    """
    table = read_truth_table(path, device_id, name)
    if not table or "time_s" not in table:
        return None
    t = np.asarray(table["time_s"], dtype=float)
    order = np.argsort(t, kind="stable")
    t_sorted = t[order]
    idx = np.searchsorted(t_sorted, np.asarray(times_s, dtype=float), side="right") - 1
    out: dict[str, np.ndarray] = {}
    for col, values in table.items():
        v = np.asarray(values)[order].astype(float)
        out[col] = np.where(idx >= 0, v[np.clip(idx, 0, None)], np.nan)
    return out


def mean_frequency_hz(
    path: str | os.PathLike[str], device_id: str, name: str, mode: str = "drive"
) -> float:
    """The mean frequency of a die's ``mode`` ("drive" or "sense") between the first and the
    last row of its truth table ``name``, its own frequency noise included: the rows' mean
    ``f_<mode>_bent_hz`` times ``1 + ΔI/ΔT`` (``y_<mode>_integral_s``, ``y_<mode>_time_s``).

    What a measurement over that span finds (a tracked mean): the die's frequency wanders
    (flicker and random-walk FM) by more than a short record's error bar, so a record is
    compared with the frequency the die had while it was taken. NaN without the columns
    (a file from before them) or when the mode did not move between the rows.
    """
    table = read_truth_table(path, device_id, name)
    if not table or f"y_{mode}_integral_s" not in table:
        return float("nan")
    f = np.asarray(table[f"f_{mode}_bent_hz"], dtype=float)
    d_int = float(table[f"y_{mode}_integral_s"][-1] - table[f"y_{mode}_integral_s"][0])
    d_time = float(table[f"y_{mode}_time_s"][-1] - table[f"y_{mode}_time_s"][0])
    if f.size < 2 or not d_time > 0:
        return float("nan")
    return float(np.mean(f) * (1.0 + d_int / d_time))
