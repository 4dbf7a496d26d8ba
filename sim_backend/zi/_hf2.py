"""The simulated HF2LI + HF2TA: node semantics and the signal chain to and from the dies.

Signal chain (per attached die): HF2 signal output ``o`` (offset + amplitude as fractions of
its range, oscillator ``o`` — an HF2LI without MF drives output 1 from mixer channel 6 and
output 2 from channel 7) → optional Tabor 9400 stage (gain, clipping at its maximum output) →
die drive electrode → port current → HF2TA channel ``i`` on ZCtrl 0 (transimpedance
``currentgain × voltagegain``) → HF2 signal input ``i`` → demodulators. Everything is computed
lazily: every API call first advances the physics to the clock's ``now()``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from operator import attrgetter, itemgetter
from typing import Any

import numpy as np

from labgyro.core import Clock
from sim_backend._gyro import ElectrodeDrive, LineGains
from sim_backend._gyro_params import BOLTZMANN_J_PER_K
from sim_backend._gyrodie import GyroDie
from sim_backend._stepping import baseband_lines, port_peak
from sim_backend.zi._demod import DemodEngine, enbw_hz
from sim_backend.zi._fastloop import FastLoop
from sim_backend.zi._nodes import hf2_node_store
from sim_backend.zi._pll import PIDState, PLLState

__all__ = ["HF2Noise", "SimHF2LI", "TaborStage"]

CLOCKBASE_HZ = 210e6
SIGOUT_RANGES_V = (0.01, 0.1, 1.0, 10.0)
TA_CURRENT_GAINS = tuple(10.0**k for k in range(2, 9))
MIN_TC_S = 7.8e-7
MAX_TC_S = 500.0
MAX_DEMOD_RATE_HZ = 460.8e3  # assumption: the manual's exact limit is open (instruments.md)
MAX_GRID_POINTS = 200_000
#: Longest piece of time over which a rate source's value is held (see ``rate_source``).
RATE_PIECE_S = 10e-3


def rate_piece_times(t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
    """The ends and midpoints of the rate pieces of an advance over [t0, t1] (at most
    ``RATE_PIECE_S`` each): where :meth:`SimHF2LI.advance` samples a rate source."""
    n = max(1, math.ceil((t1 - t0) / RATE_PIECE_S - 1e-9))
    edges = t0 + (t1 - t0) * np.arange(1, n + 1) / n
    edges[-1] = t1
    return edges, edges - 0.5 * (t1 - t0) / n


@dataclass(frozen=True)
class TaborStage:
    """The Tabor 9400: a passive gain stage with clipping (no remote interface)."""

    gain_v_per_v: float = 50.0
    max_output_v: float = 200.0


@dataclass(frozen=True)
class HF2Noise:
    """Electronic noise of the detection chain (one-sided densities).

    ``ta_voltage_noise_v_per_rthz`` is the HF2TA op-amp input voltage noise, which becomes a
    current noise ``e·ω·C`` through the port capacitance; the feedback resistor adds
    Johnson noise ``sqrt(4 kB T / R)``; the HF2 input adds ``hf2_input_noise_v_per_rthz``.
    """

    hf2_input_noise_v_per_rthz: float = 8e-9
    ta_voltage_noise_v_per_rthz: float = 3e-9
    temp_k: float = 295.15


@dataclass
class Attachment:
    """A die wired to the HF2: electrode -> HF2 output (through the Tabor), current -> input."""

    die: GyroDie
    electrodes: dict[str, int]
    input: int
    tabor: TaborStage | None
    clipped: bool = False


#: One die over a grid: its attachment, envelopes (tones, 2, N), statics, drives.
_GridState = tuple[Attachment, np.ndarray, dict[str, float], dict[str, ElectrodeDrive]]


#: The demodulators', PLLs' and PIDs' enables, each set in one call.
_DEMOD_ENABLES = itemgetter(*(f"demods/{d}/enable" for d in range(6)))
_PLL_ENABLES = itemgetter("plls/0/enable", "plls/1/enable")
_PID_ENABLES = itemgetter(*(f"pids/{q}/enable" for q in range(4)))
_LOOP_ENABLES = itemgetter(
    *(f"plls/{p}/enable" for p in range(2)), *(f"pids/{q}/enable" for q in range(4))
)
_LISTENERS = attrgetter("listeners")
#: :meth:`SimHF2LI._open_setup`'s entry: the active demodulators, whether samples are
#: wanted, the getter of their time constants and rates, (step, settling) by those values.
_OpenEntry = tuple[
    list[int], bool, Callable[[dict[str, Any]], Any] | None, dict[Any, tuple[float, float]]
]
#: Per ZCtrl and input: the HF2TA's availability, current gain and voltage gain.
_TA_NODES = [
    [
        itemgetter(
            f"zctrls/{z}/tamp/available",
            f"zctrls/{z}/tamp/{i}/currentgain",
            f"zctrls/{z}/tamp/{i}/voltagegain",
        )
        for i in (0, 1)
    ]
    for z in (0, 1)
]
#: Both oscillators' frequencies in one call (the HF2LI has two; MF does not add any).
_OSC_FREQS = itemgetter("oscs/0/freq", "oscs/1/freq")
#: Per signal input: its range node and the status nodes the overload flags write.
_INPUT_STATUS = [
    (f"sigins/{i}/range", f"status/adc{i}max", f"status/adc{i}min", f"status/flags/adcclip/{i}")
    for i in (0, 1)
]
#: Per demodulator, the nodes a grid reads (:meth:`SimHF2LI._grid`) and those its input
#: baseband reads (:meth:`SimHF2LI._baseband`), one C call each.
_DEMOD_GRID = [
    itemgetter(
        *(f"demods/{d}/{k}" for k in ("adcselect", "order", "timeconstant", "rate", "enable"))
    )
    for d in range(6)
]
_DEMOD_BASEBAND = [
    itemgetter(
        *(
            f"demods/{d}/{k}"
            for k in ("adcselect", "harmonic", "oscselect", "timeconstant", "phaseshift")
        )
    )
    for d in range(6)
]


@dataclass
class _Derived:
    """What one attachment's drive settings determine, computed once per settings change.

    ``getter`` reads every node the drives depend on but the oscillators' frequencies
    (outputs on, range, offset, the mixer channels' enables and amplitudes, with MF their
    demodulators' harmonic, oscillator and phase shift) in one call; ``snapshot`` is its
    last value, ``freqs`` the frequencies' (:data:`_OSC_FREQS`).
    The cache is valid while the snapshot, the die's contact state and its model (the
    temperature) are those it was computed for: a value comparison, so every writer of the
    node store is seen (``SimHF2LI.set``, the loops' own writes, a test's direct write),
    not only those that would bump a version counter.
    """

    att: Attachment
    electrodes: dict[str, int]
    tabor: TaborStage | None
    mf: bool
    getter: Callable[[dict[str, Any]], tuple[Any, ...]]
    snapshot: tuple[Any, ...] | None = None
    #: the oscillators' frequencies the drives are for (:data:`_OSC_FREQS`)
    freqs: tuple[Any, ...] | None = None
    drives: dict[str, ElectrodeDrive] = field(default_factory=dict)
    clipped: bool = False
    #: (contact, model) the statics and line gains below are for
    state_key: tuple[Any, ...] | None = None
    u: dict[str, float] = field(default_factory=dict)
    gains: LineGains | None = None
    f_osc: np.ndarray = field(default_factory=lambda: np.zeros(0))


def _level_key(mag: np.ndarray) -> bytes:
    """``round(100 log2(mag + 1e-30))`` as int64 bytes, computed in ``mag`` (which it
    overwrites; np.round's wrapper was a Python call): the input peak cache's level."""
    mag += 1e-30
    np.log2(mag, out=mag)
    mag *= 100.0
    np.rint(mag, out=mag)
    return mag.astype(np.int64).tobytes()


def _with_freq(d: ElectrodeDrive, freq_hz: float) -> ElectrodeDrive:
    """``d`` at frequency ``freq_hz``: its fields copied, the frequency replaced (what
    ``ElectrodeDrive(vdc_v=d.vdc_v, ..., freq_hz=freq_hz, ...)`` makes, without the frozen
    dataclass's ``__init__``, a fifth of a sweep point's settings entry)."""
    out = _new_object(ElectrodeDrive)
    fields = out.__dict__
    fields.update(d.__dict__)
    fields["freq_hz"] = freq_hz
    return out


_new_object = object.__new__


@dataclass
class _Osc:
    phase_rad: float = 0.0


def _small_frequency_step(parts: list[str], old: Any, new: Any) -> bool:
    """An oscillator moved by at most 1 % (a sweep's next point): the input's peak, whose
    lines go as their frequency at the envelopes it had, moves by at most that much, so a
    peak far below the range at the last advance (:meth:`SimHF2LI.clip_factor`'s 25 %
    margin) stays below it; the flags are exact anyway (every advance re-evaluates them)."""
    if parts[0] != "oscs" or parts[-1] != "freq":
        return False
    old_f, new_f = float(old), float(new)
    return old_f > 0.0 and abs(new_f - old_f) <= 0.01 * old_f


#: e^{j h φ} on 720 phases of a period, harmonics 0..15 (the port current's lines)
_PHASORS = np.exp(1j * np.arange(16)[:, None] * np.linspace(0.0, 2.0 * np.pi, 720, endpoint=False))


@dataclass
class SimHF2LI:
    """The instrument. ``clock`` is shared with the bench; ``rng`` makes runs reproducible."""

    clock: Clock
    rng: np.random.Generator
    serial: str = "dev1234"
    options: tuple[str, ...] = ("PLL", "PID")
    noise: HF2Noise = field(default_factory=HF2Noise)
    hf2ta_zctrl: int | None = 0
    #: A PID whose input or output the simulation does not model (only demodulator X/Y/R/
    #: Theta into a signal output's amplitude are) is refused when enabled, never a silent
    #: no-op. Node-level tests may set this to accept the node writes anyway.
    accept_unsimulated_loops: bool = False
    #: Use the compiled closed-loop stepper when it applies (tests compare both paths).
    fast_loops: bool = True
    #: Rotation rate of every attached die (°/s) as a function of clock time (s), e.g. the
    #: simulated rate table's true rate. Called with an array of times, it returns an array
    #: of rates. When set, :meth:`advance` runs in pieces of at most ``RATE_PIECE_S`` and
    #: sets each die's ``rate_dps`` to the source's value at the piece's midpoint before
    #: stepping (consecutive pieces with the same value are merged: a table at rest costs
    #: nothing). None: the dies keep the ``rate_dps`` they are given.
    rate_source: Callable[[np.ndarray], np.ndarray] | None = None

    def __post_init__(self) -> None:
        self.serial = self.serial.lower()
        self.nodes = hf2_node_store()  # the parsed node document, copied
        self.attachments: list[Attachment] = []
        self.demods = [DemodEngine(i) for i in range(6)]
        self.oscs = [_Osc() for _ in range(2)]
        self.t_s = self.clock.now()
        self.subscribed: set[str] = set()
        self.plls = [PLLState() for _ in range(2)]
        self.pids = [PIDState() for _ in range(4)]
        self.fastloop = FastLoop(self)
        #: Signal inputs held in overload by a fault (``input_overload``), whatever the signal.
        self.overload_held: set[int] = set()
        #: Inputs that clipped during the present :meth:`advance`.
        self._clipped: set[int] = set()
        #: the input peaks (:meth:`_cached_peak`): per settings key its peaks by level, the
        #: keys seen once (their magnitudes and peak), how many (key, level) pairs in all
        self._peak_cache: dict[Any, dict[bytes, float]] = {}
        self._peak_pending: dict[Any, tuple[np.ndarray, float]] = {}
        self._peak_pairs = 0
        self._last_peak_v: dict[int, float] = {}
        #: Per attachment (by id), its drives, statics and line gains (:class:`_Derived`).
        self._derived: dict[int, _Derived] = {}
        #: Called with the target time before every advance (:meth:`run_advance_hooks`).
        self.advance_hooks: list[Callable[[float], None]] = []
        self._hooks_running = False
        #: While an open-loop advance runs (no loop writes a node inside it): each
        #: attachment's settings entry (by id) and each input's HF2TA gain, read once
        #: (:meth:`_settings`, :meth:`transimpedance_v_per_a`); None otherwise.
        self._held: dict[int, _Derived] | None = None
        self._held_gain: dict[int, float] | None = None
        #: :meth:`_open_setup`'s entries, by the enables and listeners they are for
        self._open_cache: dict[Any, _OpenEntry] = {}
        #: per attachment (by id): its die's model, electrodes and their port capacitances
        self._c_ports: dict[int, tuple[Any, Any, dict[str, int], tuple[float, ...]]] = {}
        self._defaults()

    # ------------------------------------------------------------------ defaults
    def _defaults(self) -> None:
        v = self.nodes.values
        v["features/devtype"] = "HF2LI"
        v["features/options"] = "\n".join(self.options)
        v["features/serial"] = self.serial.upper()
        v["clockbase"] = int(CLOCKBASE_HZ)
        v["system/activeinterface"] = "USB"
        v["system/properties/minfreq"] = 0.0
        v["system/properties/maxfreq"] = 100e6
        v["system/properties/timebase"] = 1.0 / CLOCKBASE_HZ
        v["system/properties/freqresolution"] = 48
        v["system/properties/mintimeconstant"] = MIN_TC_S
        v["system/properties/maxtimeconstant"] = MAX_TC_S
        for d in range(6):
            v[f"demods/{d}/order"] = 4
            v[f"demods/{d}/timeconstant"] = 0.01
            v[f"demods/{d}/rate"] = 1800.0
            v[f"demods/{d}/oscselect"] = 0 if d < 3 else 1
            v[f"demods/{d}/adcselect"] = 0 if d < 3 else 1
            v[f"demods/{d}/harmonic"] = 1
        for o in range(2):
            v[f"oscs/{o}/freq"] = 100e3
            v[f"sigouts/{o}/range"] = 1.0
            v[f"sigins/{o}/range"] = 1.0
        for z in range(2):
            present = int(self.hf2ta_zctrl == z)
            v[f"zctrls/{z}/tamp/available"] = present
            for k in range(2):
                v[f"zctrls/{z}/tamp/{k}/currentgain"] = 10000
                v[f"zctrls/{z}/tamp/{k}/voltagegain"] = 1
        for p in range(2):
            v[f"plls/{p}/harmonic"] = 1
            v[f"plls/{p}/order"] = 4
            v[f"plls/{p}/timeconstant"] = 1e-3
            v[f"plls/{p}/rate"] = 1800.0
            v[f"plls/{p}/oscselect"] = p
            v[f"plls/{p}/demodselect"] = 0 if p == 0 else 3

    # ------------------------------------------------------------------ wiring
    def attach(
        self,
        die: GyroDie,
        *,
        electrodes: dict[str, int],
        input: int,
        tabor: TaborStage | None,
    ) -> Attachment:
        """Wire ``die``: each electrode to an HF2 signal output, its current to ``input``."""
        used_out = {o for a in self.attachments for o in a.electrodes.values()}
        for name, o in electrodes.items():
            if name not in ("bottom", "side"):
                raise ValueError(f"unknown electrode {name!r} (bottom or side)")
            if o in used_out or list(electrodes.values()).count(o) > 1:
                raise ValueError(f"HF2 output {o} already drives an electrode")
        if any(a.input == input for a in self.attachments):
            raise ValueError(f"HF2 input {input} already reads a die")
        att = Attachment(die=die, electrodes=dict(electrodes), input=input, tabor=tabor)
        self.attachments.append(att)
        return att

    # ------------------------------------------------------------------ node access
    def get(self, rel: str) -> Any:
        """Value of the node at relative lower-case path ``rel`` (after advancing)."""
        self.advance()
        spec = self.nodes.spec(rel)
        if rel == "status/time":
            return self.clock.now()
        if rel.startswith("demods/") and rel.endswith("/freq"):
            d = int(rel.split("/")[1])
            return self.demod_freq_hz(d)
        if rel.startswith("status/flags/adcclip/"):  # latched until read
            i = int(rel.rsplit("/", 1)[1])
            flag = self.nodes.values[rel]
            now = self.input_peak_v(i) > float(self.nodes.values[f"sigins/{i}/range"])
            self.nodes.values[rel] = int(now or i in self.overload_held)
            return flag
        if spec.is_sample:
            raise RuntimeError(f"ZIAPIException: {rel} is a streaming node; use getSample/poll")
        return self.nodes.values[rel]

    def set(self, rel: str, value: Any, *, at_s: float | None = None) -> Any:
        """Write a node as the HF2 does (snapping ranges, clamping); returns the value set.

        ``at_s`` applies the write at an earlier simulated time (the sweeper's schedule).
        """
        self.advance(at_s)
        spec = self.nodes.spec(rel)
        if not spec.writable:
            raise RuntimeError(f"ZIAPIReadOnlyException: {rel} is read-only")
        try:
            if spec.is_string:
                new: Any = str(value)
            elif spec.is_integer and not rel.endswith("/range"):
                new = round(float(value))
            else:
                new = float(value)
        except (TypeError, ValueError):
            raise RuntimeError(
                f"ZIAPIException: {rel} is a node of type {spec.type}; it cannot take {value!r}"
            ) from None
        parts = rel.split("/")
        leaf = parts[-1]
        if parts[0] == "pids" and leaf == "enable" and round(float(value)) == 1:
            q = int(parts[1])
            vals = self.nodes.values
            ok = int(vals[f"pids/{q}/input"]) in (0, 1, 2, 3) and int(vals[f"pids/{q}/output"]) in (
                0,
                1,
            )
            if not ok and not self.accept_unsimulated_loops:
                raise RuntimeError(
                    f"ZIAPIException: {rel}: the simulated bench runs PIDs from a demodulator's "
                    "X, Y, R or Theta to a signal output's amplitude only; nothing was enabled"
                )
            if int(vals[rel]) != 1:
                self.advance()
                self.pids[q].reset()
        if parts[0] == "sigouts" and leaf == "range":
            req = abs(float(value))
            new = next((r for r in SIGOUT_RANGES_V if r >= req * (1 - 1e-9)), SIGOUT_RANGES_V[-1])
        elif (parts[0] == "sigouts" and leaf in ("offset",)) or parts[-2:-1] == ["amplitudes"]:
            new = float(min(1.0, max(-1.0, new)))
        elif parts[0] == "demods" and leaf == "timeconstant":
            new = float(min(MAX_TC_S, max(MIN_TC_S, new)))
        elif parts[0] == "demods" and leaf == "rate":
            new = float(min(MAX_DEMOD_RATE_HZ, max(0.0, new)))
        elif parts[0] == "demods" and leaf == "order":
            new = int(min(8, max(1, new)))
        elif parts[0] == "demods" and leaf == "oscselect":
            # assumption: like the other range-limited nodes, clamped to the oscillators fitted
            new = int(min(len(self.oscs) - 1, max(0, new)))
        elif parts[0] == "oscs" and leaf == "freq":
            new = float(min(100e6, max(0.0, new)))
        elif leaf == "currentgain":
            new = int(
                min(TA_CURRENT_GAINS, key=lambda g: abs(math.log10(g) - math.log10(max(new, 1))))
            )
        elif leaf == "voltagegain":
            new = 10 if new >= 5 else 1
        if parts[0] == "plls" and leaf == "enable" and int(new) == 1:
            self.plls[int(parts[1])].reset()
            if int(self.nodes.values[rel]) != 1:  # start from the centre frequency
                self.nodes.values[f"oscs/{parts[1]}/freq"] = float(
                    self.nodes.values[f"plls/{parts[1]}/freqcenter"]
                )
        old = self.nodes.values[rel]
        self.nodes.values[rel] = new
        if not _small_frequency_step(parts, old, new):
            self._last_peak_v.clear()  # the input's peak is re-evaluated under the new setting
        return new

    def demod_freq_hz(self, d: int) -> float:
        """Reference frequency of demodulator ``d``: oscillator × harmonic."""
        v = self.nodes.values
        osc = int(v[f"demods/{d}/oscselect"])
        return float(v[f"oscs/{osc}/freq"]) * int(v[f"demods/{d}/harmonic"])

    def sample_now(self, d: int) -> dict[str, np.ndarray]:
        """The demodulator's present output as a one-sample record (``getSample``)."""
        self.advance()
        eng = self.demods[d]
        z = complex(eng.stages[max(0, int(self.nodes.values[f"demods/{d}/order"]) - 1)])
        return {
            "timestamp": np.array([round(self.clock.now() * CLOCKBASE_HZ)], dtype=np.uint64),
            "x": np.array([z.real]),
            "y": np.array([z.imag]),
            "frequency": np.array([self.demod_freq_hz(d)]),
            "phase": np.array([math.atan2(z.imag, z.real)]),
            "dio": np.zeros(1, dtype=np.uint32),
            "trigger": np.zeros(1, dtype=np.uint32),
            "auxin0": np.zeros(1),
            "auxin1": np.zeros(1),
        }

    # ------------------------------------------------------------------ signal chain
    @property
    def has_mf(self) -> bool:
        """The MF (multi-frequency) option: any demodulator's mixer channel on any output."""
        return "MF" in self.options

    def mixer_channel(self, o: int) -> int:
        """The mixer channel labgyro drives output ``o`` from (and a PID on it writes):
        6 + o without MF, the last demodulator of the output's bank (3·o + 2) with MF."""
        return 3 * o + 2 if self.has_mf else 6 + o

    def _output_channels(self, o: int) -> list[tuple[int, complex]]:
        """(oscillator, amplitude·e^{jφ} as a fraction of the range) of each enabled
        mixer channel of output ``o``.

        Without MF only channel 6 + o exists, on oscillator ``o``. With MF channel m < 6 is
        demodulator m's: its oscillator (``oscselect``) and its phase shift (``phaseshift``);
        channels 6 and 7 keep their fixed oscillator.
        """
        v = self.nodes.values
        chans = range(8) if self.has_mf else [6 + o]
        out: list[tuple[int, complex]] = []
        for m in chans:
            if int(v[f"sigouts/{o}/enables/{m}"]) != 1:
                continue
            a = float(v[f"sigouts/{o}/amplitudes/{m}"])
            if a == 0.0:
                continue
            if m < 6:
                if int(v[f"demods/{m}/harmonic"]) != 1:
                    raise RuntimeError(
                        f"signal output {o + 1}: mixer channel {m} is at harmonic "
                        f"{int(v[f'demods/{m}/harmonic'])} of its oscillator; the simulated "
                        "HF2 drives outputs at harmonic 1 only"
                    )
                osc = int(v[f"demods/{m}/oscselect"])
                ph = math.radians(float(v[f"demods/{m}/phaseshift"]))
            else:
                osc, ph = m - 6, 0.0
            out.append((osc, a * complex(math.cos(ph), math.sin(ph))))
        return out

    def output_drive(self, o: int, tabor: TaborStage | None) -> tuple[ElectrodeDrive, bool]:
        """The voltage after HF2 output ``o`` and the optional Tabor stage, and whether the
        stage clipped.

        The enabled channels of one output must share an oscillator (they sum into one AC
        line at the die); channels on different oscillators raise a clear error.
        """
        v = self.nodes.values
        on = int(v[f"sigouts/{o}/on"]) == 1
        rng_v = float(v[f"sigouts/{o}/range"])
        chans = self._output_channels(o) if on else []
        oscs = sorted({c[0] for c in chans})
        if len(oscs) > 1:
            raise RuntimeError(
                f"signal output {o + 1} sums mixer channels on oscillators "
                f"{', '.join(str(k + 1) for k in oscs)}: the simulated HF2 drives one "
                "oscillator per output"
            )
        osc = oscs[0] if oscs else o
        z = sum((c[1] for c in chans), 0j)
        vdc = rng_v * float(v[f"sigouts/{o}/offset"]) if on else 0.0
        vac = rng_v * abs(z)
        phase = math.atan2(z.imag, z.real) if vac else 0.0
        clipped = False
        if tabor is not None:
            g = tabor.gain_v_per_v
            vdc, vac = vdc * g, vac * g
            peak = abs(vdc) + vac
            if peak > tabor.max_output_v:
                clipped = True
                sc = tabor.max_output_v / peak
                vdc, vac = vdc * sc, vac * sc
        f = float(v[f"oscs/{osc}/freq"])
        return ElectrodeDrive(vdc_v=vdc, vac_pk_v=vac, freq_hz=f, osc=osc, phase_rad=phase), clipped

    def die_drives(self, att: Attachment) -> dict[str, ElectrodeDrive]:
        """Voltage at each wired electrode (its output's oscillator and phase).

        Computed once per settings change (:meth:`_settings`: the nodes the drives depend
        on, compared by value at every call); a fresh dict each call.
        """
        return dict(self._settings(att).drives)

    def _settings(self, att: Attachment) -> _Derived:
        """The attachment's drives (and the cache of what they determine), read anew when
        a node they depend on changed; when only an oscillator's frequency did (a sweep's
        next point), the drives keep their voltages and phases and take the new frequency.
        Inside an open-loop advance, the entry read first is kept (:attr:`_held`)."""
        held = self._held
        if held is not None:
            ent = held.get(id(att))
            if ent is not None:
                return ent
        ent = self._derived.get(id(att))
        if (
            ent is None
            or ent.att is not att
            or ent.tabor is not att.tabor
            or ent.mf != self.has_mf
            or ent.electrodes != att.electrodes
        ):
            keys = self._drive_nodes(att)
            ent = _Derived(att, dict(att.electrodes), att.tabor, self.has_mf, itemgetter(*keys))
            self._derived[id(att)] = ent
        values = self.nodes.values
        snap = ent.getter(values)
        freqs = _OSC_FREQS(values)
        if snap != ent.snapshot:
            ent.drives, ent.clipped = self._read_drives(att)
            ent.snapshot, ent.freqs, ent.state_key = snap, freqs, None
        elif freqs != ent.freqs:
            # output_drive's result but for its frequency, which is its oscillator's
            ent.drives = {
                name: _with_freq(d, float(freqs[d.osc])) for name, d in ent.drives.items()
            }
            ent.freqs = freqs
            if ent.state_key is not None:  # the statics and gains do not depend on it
                ent.f_osc = att.die.model.osc_freqs(ent.drives, len(self.oscs))
        if ent.clipped:
            att.clipped = True
        if held is not None:
            held[id(att)] = ent
        return ent

    def _drive_nodes(self, att: Attachment) -> list[str]:
        """Every node :meth:`output_drive` reads for the attachment's outputs."""
        keys: list[str] = []
        for o in att.electrodes.values():
            keys += [f"sigouts/{o}/on", f"sigouts/{o}/range", f"sigouts/{o}/offset"]
            for m in range(8) if self.has_mf else (6 + o,):
                keys += [f"sigouts/{o}/enables/{m}", f"sigouts/{o}/amplitudes/{m}"]
                if m < 6:
                    keys += [f"demods/{m}/{k}" for k in ("harmonic", "oscselect", "phaseshift")]
        return keys  # and the oscillators' frequencies: _OSC_FREQS

    def _derived_state(self, att: Attachment) -> _Derived:
        """:meth:`_settings` with the statics (contact included), the line gains and the
        drives' oscillator frequencies of the present settings, model and contact."""
        ent = self._settings(att)
        die = att.die
        key = (die.contact, die.model)
        if ent.state_key != key:
            model = die.model
            u, _ = model.static_state(ent.drives, contact=die.contact)
            n_osc = len(self.oscs)
            ent.u, ent.gains = u, model.line_gains(ent.drives, u, n_osc)
            ent.f_osc = model.osc_freqs(ent.drives, n_osc)
            ent.state_key = key
        return ent

    def _read_drives(self, att: Attachment) -> tuple[dict[str, ElectrodeDrive], bool]:
        out: dict[str, ElectrodeDrive] = {}
        any_clipped = False
        for name, o in att.electrodes.items():
            d, clipped = self.output_drive(o, att.tabor)
            any_clipped = any_clipped or clipped
            out[name] = d
        return out, any_clipped

    def transimpedance_v_per_a(self, inp: int) -> float:
        """HF2TA gain in front of signal input ``inp`` (0 when no HF2TA is fitted); inside
        an open-loop advance, read once per input (:attr:`_held_gain`)."""
        held = self._held_gain
        if held is not None:
            g = held.get(inp)
            if g is not None:
                return g
        z = self.hf2ta_zctrl
        if z is None or inp not in (0, 1):  # adcselect 2..5: auxiliary inputs, nothing wired
            g = 0.0
        else:
            available, current, voltage = _TA_NODES[z][inp](self.nodes.values)
            g = float(current) * float(voltage) if int(available) == 1 else 0.0
        if held is not None:
            held[inp] = g
        return g

    def _noise_psd_v2_per_hz(self, inp: int, freq_hz: float) -> float:
        g, i2, ta_2pi, c_port, floor = self.noise_psd_terms(inp)
        if g > 0:
            i2 += (ta_2pi * freq_hz * c_port) ** 2
        return g * g * i2 + floor

    def noise_psd_terms(self, inp: int) -> tuple[float, float, float, float, float]:
        """:meth:`_noise_psd_v2_per_hz`'s frequency-free terms at input ``inp``: (HF2TA gain
        ``g``, the feedback resistor's current noise, ``e_n · 2π``, the port capacitance,
        the HF2 input's floor), so that the density at ``f`` is ``g·g·(i2 + (e_n2π·f·C)²) +
        floor`` when ``g > 0`` (else ``g·g·0 + floor``): the same operations in the same
        order (a sweeper batch makes one per point)."""
        g = self.transimpedance_v_per_a(inp)
        n = self.noise
        c_port = sum(
            c for a in self.attachments if a.input == inp for c in self._port_capacitances_f(a)
        )
        i2 = 0.0
        if g > 0:
            z = self.hf2ta_zctrl
            r_fb = float(self.nodes.values[f"zctrls/{z}/tamp/{inp}/currentgain"])
            i2 = 4 * BOLTZMANN_J_PER_K * n.temp_k / r_fb
        ta_2pi = n.ta_voltage_noise_v_per_rthz * 2 * math.pi
        return g, i2, ta_2pi, float(c_port), n.hf2_input_noise_v_per_rthz**2

    def _port_capacitances_f(self, att: Attachment) -> tuple[float, ...]:
        """The port capacitance of each wired electrode of ``att`` (in its electrodes'
        order), kept per attachment while its die's model and its electrodes are those."""
        hit = self._c_ports.get(id(att))
        model = att.die.model
        if hit is None or hit[0] is not att or hit[1] is not model or hit[2] != att.electrodes:
            caps = tuple(model.params.electrode(e).port_capacitance_f for e in att.electrodes)
            hit = self._c_ports[id(att)] = (att, model, dict(att.electrodes), caps)
        return hit[3]

    def _active_demods(self) -> list[int]:
        enables = _DEMOD_ENABLES(self.nodes.values)
        demods = self.demods
        return [d for d in range(6) if int(enables[d]) == 1 or demods[d].listeners]

    def _running_plls(self) -> list[int]:
        enables = _PLL_ENABLES(self.nodes.values)
        return [p for p in range(2) if int(enables[p]) == 1]

    def _running_pids(self) -> list[int]:
        v = self.nodes.values
        enables = _PID_ENABLES(v)
        return [
            q
            for q in range(4)
            if int(enables[q]) == 1
            and int(v[f"pids/{q}/input"]) in (0, 1, 2, 3)
            and int(v[f"pids/{q}/output"]) in (0, 1)
        ]

    def advance(self, until_s: float | None = None) -> None:
        """Run the physics from the last call up to ``until_s`` (default ``clock.now()``).

        While a PLL runs, time advances in loop steps (1 ms, or a quarter of the PLL's filter
        time constant up to 5 ms) with the loop updating the oscillator between steps. With a
        :attr:`rate_source`, the dies' rate follows it piecewise (pieces of at most
        ``RATE_PIECE_S``, the rate taken at each piece's midpoint).
        """
        t1 = self.clock.now() if until_s is None else min(until_s, self.clock.now())
        if t1 <= self.t_s:
            return
        if self.advance_hooks and not self._hooks_running:
            self.run_advance_hooks(t1)
            if t1 <= self.t_s:
                return
        self._clipped = set()
        try:
            if self.rate_source is None:
                self._advance_to(t1)
            elif not (
                self.fast_loops
                and self.fastloop.advance_with_rate(t1, self.rate_source)  # rate at every step
            ):
                for t_end, rate in self._rate_pieces(self.rate_source, self.t_s, t1):
                    for att in self.attachments:
                        att.die.rate_dps = rate
                    self._advance_to(t_end)
            self._publish_overload()  # (an open-loop advance's held settings still hold)
        finally:
            self._held = self._held_gain = None

    def run_advance_hooks(self, t1: float) -> None:
        """Let every module due before ``t1`` act first (the sweeper writes a point's grid
        value at the point's start, wherever the advance comes from); a hook's own advances
        and writes do not call the hooks again."""
        if self._hooks_running:
            return
        self._hooks_running = True
        try:
            for hook in list(self.advance_hooks):
                hook(t1)
        finally:
            self._hooks_running = False

    # ------------------------------------------------------------------ input range
    def input_peak_v(self, inp: int, motion_scale: float = 1.0) -> float:
        """Peak voltage at signal input ``inp`` now: the HF2TA gain times the sum of the
        port-current lines' peak amplitudes of every die wired there (an upper bound of the
        waveform's peak, reached when the lines align).

        ``motion_scale`` scales the dies' tone envelopes first: the peak the input would
        have were the motion that many times larger (the feedthrough lines unchanged).
        """
        g = self.transimpedance_v_per_a(inp)
        if g == 0.0:
            return 0.0
        total = 0.0
        for att in self.attachments:
            if att.input != inp:
                continue
            # drives, statics, line gains: once per settings change (_derived_state)
            ent = self._derived_state(att)
            key = (id(att), ent.snapshot, ent.freqs, ent.state_key)
            # the lines' magnitudes depend on the envelopes' magnitudes only: reuse the sum
            # while those stay within 1 % (a tracked die at a steady amplitude)
            x = att.die.x if motion_scale == 1.0 else att.die.x * motion_scale
            total += self._cached_peak(ent, key, x)
        return g * total

    def _cached_peak(
        self, ent: _Derived, key: tuple[Any, ...], x: np.ndarray, known: float | None = None
    ) -> float:
        """The port-current lines' peak of envelopes ``x`` under settings ``key``, reused
        while the envelopes' magnitudes keep their level (``round(100 log2 |x|)``).

        The cache holds (key, level) -> peak, at most 512 pairs (then it starts anew:
        :meth:`_forget_peaks`). A key's first pair waits in :attr:`_peak_pending` with the
        magnitudes its level comes from, and its level is made when the key comes back: a
        sweep's points, each under new frequencies, never come back and make none (five
        array passes a point). What is returned is what a (key, level) dict returned.
        ``known``: the lines' peak of ``x`` when the caller computed it (a sweeper batch).
        """
        mag = np.abs(x)
        levels = self._peak_cache.get(key)
        if levels is None:
            pending = self._peak_pending.pop(key, None)
            if pending is None:  # the key's first pair
                first = self._port_peak(ent, x) if known is None else known
                self._room_for_a_peak()
                self._peak_pending[key] = (mag, first)
                self._peak_pairs += 1
                return first
            levels = self._peak_cache[key] = {_level_key(pending[0]): pending[1]}
        level = _level_key(mag)
        hit = levels.get(level)
        if hit is not None:
            return hit
        peak = self._port_peak(ent, x) if known is None else known
        if self._room_for_a_peak():
            levels = self._peak_cache[key] = {}
        levels[level] = peak
        self._peak_pairs += 1
        return peak

    def _room_for_a_peak(self) -> bool:
        """Room for one more (key, level) pair: past 512 the cache starts anew (True)."""
        if self._peak_pairs > 512:
            self._forget_peaks()
            return True
        return False

    def _forget_peaks(self) -> None:
        """Empty the input peaks' cache (:meth:`_cached_peak`)."""
        self._peak_cache.clear()
        self._peak_pending.clear()
        self._peak_pairs = 0

    @staticmethod
    def _port_peak(ent: _Derived, x: np.ndarray) -> float:
        """The lines and their waveform's peak in one compiled pass (line_values and
        _waveform_peak: tests/sim_backend/test_stepping.py)."""
        gains = ent.gains
        if gains is None:
            return 0.0
        return float(
            port_peak(
                gains[0],
                gains[1],
                gains[2],
                gains[3],
                ent.f_osc,
                np.ascontiguousarray(x, dtype=np.complex128),
                _PHASORS,
            )
        )

    def clip_factor(self, inp: int) -> float:
        """What the ADC's clipping leaves of the fundamental at input ``inp`` (1: no clip).

        A sine of peak ``A`` clipped at the range ``L < A`` keeps a fundamental of
        ``A · (2/π)(asin r + r √(1 − r²))``, ``r = L/A``; a clipping input is recorded in
        this advance's overload flags.
        """
        rng = float(self.nodes.values[f"sigins/{inp}/range"])
        if self._last_peak_v.get(inp, math.inf) < 0.25 * rng:
            return 1.0  # far below the range at the last advance (flags are exact there)
        peak = self.input_peak_v(inp)
        if peak <= rng or peak == 0.0:
            return 1.0
        self._clipped.add(inp)
        r = rng / peak
        return (2.0 / math.pi) * (math.asin(r) + r * math.sqrt(1.0 - r * r))

    def _publish_overload(self) -> None:
        """:meth:`_overload_flags` (the drives are read once per settings change anyway)."""
        self._overload_flags()

    def _overload_flags(self, peaks_v: dict[int, float] | None = None) -> None:
        """``status/flags/adcclip/<i>``: set when input ``i`` clipped during an advance (or a
        fault holds it), latched until it is read (a read clears it unless the input still
        clips); ``status/adc<i>max/min``: the input's present peak in ADC counts."""
        v = self.nodes.values
        wired = [a.input for a in self.attachments]  # (an input no die is wired to: 0 V)
        for i, (k_range, k_max, k_min, k_flag) in enumerate(_INPUT_STATUS):
            if peaks_v is not None:  # (a sweeper batch's last point: its peaks, computed)
                peak = self._last_peak_v[i] = peaks_v.get(i, 0.0)
            else:
                peak = self._last_peak_v[i] = self.input_peak_v(i) if i in wired else 0.0
            rng = float(v[k_range])
            if peak > rng:
                self._clipped.add(i)
            counts = round(32767 * min(1.0, peak / rng)) if rng > 0 else 0
            v[k_max] = counts
            v[k_min] = -counts
            if i in self._clipped or i in self.overload_held:  # latched until read
                v[k_flag] = 1

    @staticmethod
    def _rate_pieces(
        source: Callable[[np.ndarray], np.ndarray], t0: float, t1: float
    ) -> list[tuple[float, float]]:
        """(end time, rate) of the pieces of [t0, t1]; equal neighbours merged."""
        edges, mids = rate_piece_times(t0, t1)
        n = edges.size
        rates = np.asarray(source(mids), dtype=float).reshape(n)
        change = np.flatnonzero(rates[1:] != rates[:-1])  # last piece of each run: change
        ends = np.append(change, n - 1)
        return [(float(edges[i]), float(rates[i])) for i in ends]

    def _advance_to(self, t1: float) -> None:
        """:meth:`advance` to ``t1`` with the dies' present rate held."""
        self._held = self._held_gain = None
        if t1 <= self.t_s:
            return
        if not any(_LOOP_ENABLES(self.nodes.values)):  # (every loop off: none runs)
            plls: list[int] = []
            pids: list[int] = []
        else:
            plls, pids = self._running_plls(), self._running_pids()
        if not plls and not pids:
            # no loop writes a node until the advance ends: its settings are read once
            self._held, self._held_gain = {}, {}
            self._advance_open(t1)
            return
        v = self.nodes.values
        for p in plls:
            self._mirror_pll_demod(p)
        loop_demods = {int(v[f"plls/{p}/demodselect"]) for p in plls}
        loop_demods |= {int(v[f"pids/{q}/inputchannel"]) for q in pids}
        demods = sorted(set(self._active_demods()) | loop_demods)
        if self.fast_loops:  # the compiled stepper (ADC clipping included)
            tcs = [float(v[f"demods/{d}/timeconstant"]) for d in demods]
            rates = [float(v[f"demods/{d}/rate"]) for d in demods]
            dt = min(1e-3, min((1.0 / r for r in rates if r > 0), default=1e-3), min(tcs) / 4.0)
            if self.fastloop.advance(t1, demods, dt):
                if self.t_s < t1 - 1e-15:  # a die snapped mid-way: contact from here on
                    self._advance_open(t1)
                return
        # the loop updates every millisecond (a quarter of the filter time constant when
        # that is longer, up to 5 ms): 20x faster than loop bandwidths up to 50 Hz
        tcs_loop = [float(v[f"plls/{p}/timeconstant"]) for p in plls] + [
            float(v[f"demods/{int(v[f'pids/{q}/inputchannel'])}/timeconstant"]) for q in pids
        ]
        step = min(min(5e-3, max(1e-3, tc / 4.0)) for tc in tcs_loop)
        while self.t_s < t1 - 1e-15:
            for p in plls:
                self._mirror_pll_demod(p)
            for q in pids:
                v[f"demods/{int(v[f'pids/{q}/inputchannel'])}/enable"] = 1
            t_prev = self.t_s
            t_next = min(t1, self.t_s + step)
            self._advance_open(t_next)
            for p in plls:
                self._pll_update(p, t_next - t_prev)
            for q in pids:
                self._pid_update(q, t_next - t_prev)

    def _mirror_pll_demod(self, p: int) -> None:
        """The PLL's detector demodulator takes the PLL's input, harmonic and filter."""
        v = self.nodes.values
        d = int(v[f"plls/{p}/demodselect"])
        v[f"demods/{d}/adcselect"] = int(v[f"plls/{p}/adcselect"])
        v[f"demods/{d}/oscselect"] = p
        v[f"demods/{d}/harmonic"] = int(v[f"plls/{p}/harmonic"])
        v[f"demods/{d}/timeconstant"] = float(v[f"plls/{p}/timeconstant"])
        v[f"demods/{d}/order"] = int(v[f"plls/{p}/order"])
        v[f"demods/{d}/enable"] = 1

    def _pll_update(self, p: int, dt_s: float) -> None:
        v = self.nodes.values
        d = int(v[f"plls/{p}/demodselect"])
        order = int(v[f"demods/{d}/order"])
        z = complex(self.demods[d].stages[max(0, order - 1)])
        inp = int(v[f"plls/{p}/adcselect"])
        tc = float(v[f"plls/{p}/timeconstant"])
        floor = math.sqrt(
            self._noise_psd_v2_per_hz(inp, self.demod_freq_hz(d)) * enbw_hz(order, tc)
        )
        f, delta, err, locked = self.plls[p].step(
            math.degrees(math.atan2(z.imag, z.real)),
            abs(z),
            floor,
            dt_s,
            setpoint_deg=float(v[f"plls/{p}/setpoint"]),
            center_hz=float(v[f"plls/{p}/freqcenter"]),
            range_hz=float(v[f"plls/{p}/freqrange"]),
            p=float(v[f"plls/{p}/p"]),
            i=float(v[f"plls/{p}/i"]),
            d=float(v[f"plls/{p}/d"]),
        )
        v[f"oscs/{p}/freq"] = f
        v[f"plls/{p}/freqdelta"] = delta
        v[f"plls/{p}/error"] = err
        v[f"plls/{p}/locked"] = int(locked)

    def _pid_update(self, q: int, dt_s: float) -> None:
        v = self.nodes.values
        d = int(v[f"pids/{q}/inputchannel"])
        order = int(v[f"demods/{d}/order"])
        z = complex(self.demods[d].stages[max(0, order - 1)])
        kind = int(v[f"pids/{q}/input"])
        value = (z.real, z.imag, abs(z), math.degrees(math.atan2(z.imag, z.real)))[kind]
        out, shift, err = self.pids[q].step(
            value,
            dt_s,
            setpoint=float(v[f"pids/{q}/setpoint"]),
            center=float(v[f"pids/{q}/center"]),
            range_=float(v[f"pids/{q}/range"]),
            p=float(v[f"pids/{q}/p"]),
            i=float(v[f"pids/{q}/i"]),
            d=float(v[f"pids/{q}/d"]),
        )
        o = int(v[f"pids/{q}/output"])
        amps, amp_max = self.fastloop._amplitudes()
        del amps
        rng_v = float(v[f"sigouts/{o}/range"])
        amp = min(float(amp_max[o]), max(0.0, out))
        v[f"sigouts/{o}/amplitudes/{self.mixer_channel(o)}"] = amp / rng_v if rng_v else 0.0
        v[f"pids/{q}/shift"] = shift
        v[f"pids/{q}/error"] = err

    def _advance_open(self, t1: float) -> None:
        """Advance with every setting held (no loop running)."""
        if t1 <= self.t_s:
            return
        active, dt, settle, wants = self._open_setup()
        if not active:
            self._skip(t1 - self.t_s)
            self.t_s = t1
            return
        if not wants and t1 - self.t_s > settle + 2 * dt:
            self._skip(t1 - self.t_s - settle, settle_filters=active)
            self.t_s = t1 - settle
        # equal steps no longer than dt: one grid per advance (a sweep point was a grid of
        # whole steps and a second one of the rest, doubling the per-grid cost)
        while self.t_s < t1 - 1e-15:
            n = max(1, math.ceil((t1 - self.t_s) / dt - 1e-9))
            if n > MAX_GRID_POINTS:
                n, step = MAX_GRID_POINTS, dt
            else:
                step = (t1 - self.t_s) / n
            self._run_grid(active, self.t_s, step, n)
            self.t_s = t1 if n * step >= t1 - self.t_s - 1e-15 else self.t_s + step * n

    def _open_setup(self) -> tuple[list[int], float, float, bool]:
        """An open-loop advance's active demodulators, its longest step (the shortest
        sample period and a quarter of the shortest filter time constant), the filters'
        settling time (40 of the longest) and whether any listener wants samples.

        Kept while the nodes and listeners they come from are those they were made for
        (compared by value at every call, as :meth:`_settings` does).
        """
        v = self.nodes.values
        key = (_DEMOD_ENABLES(v), tuple(map(tuple, map(_LISTENERS, self.demods))))
        hit = self._open_cache.get(key)
        if hit is None:
            enables, names = key
            active = [d for d in range(6) if int(enables[d]) == 1 or names[d]]
            wants = any(names[d] and int(enables[d]) == 1 for d in active) or any(
                name.startswith("sweeper") for d in active for name in names[d]
            )
            keys = [f"demods/{d}/{k}" for d in active for k in ("timeconstant", "rate")]
            getter = itemgetter(*keys) if len(keys) > 1 else None
            if len(self._open_cache) > 64:
                self._open_cache.clear()
            hit = self._open_cache[key] = (active, wants, getter, {})
        active, wants, read, steps = hit
        if read is None:  # no active demodulator
            return active, math.inf, 0.0, wants
        vals = read(v)
        step = steps.get(vals)
        if step is None:
            tcs = [float(x) for x in vals[0::2]]
            rates = [float(x) for x in vals[1::2]]
            dt = min(min((1.0 / r for r in rates if r > 0), default=math.inf), min(tcs) / 4.0)
            if len(steps) > 64:
                steps.clear()
            step = steps[vals] = (dt, 40.0 * max(tcs))
        return active, step[0], step[1], wants

    def _skip(self, duration_s: float, settle_filters: list[int] | None = None) -> None:
        """Advance without sampling: dies relax exactly, oscillator phases move on."""
        for att in self.attachments:
            att.die.skip(duration_s, self.die_drives(att), self.rng)
        for o, osc in enumerate(self.oscs):
            f = float(self.nodes.values[f"oscs/{o}/freq"])
            osc.phase_rad = (osc.phase_rad + 2 * math.pi * f * duration_s) % (2 * math.pi)
        for d in settle_filters or []:
            z = self._baseband(d, np.array([0.0]), None)
            inp = int(self.nodes.values[f"demods/{d}/adcselect"])
            clip = self.clip_factor(inp) if inp in (0, 1) else 1.0
            self.demods[d].reset_filter(complex(z[0]) * clip)

    def _baseband(
        self,
        d: int,
        t_rel: np.ndarray,
        states: dict[int, _GridState] | None,
    ) -> np.ndarray:
        """Noise-free input baseband of demod ``d`` at ``t_rel`` after ``self.t_s``.

        ``states`` maps attachment index -> (attachment, envelopes (tones, 2, N), statics,
        the drives of the block); None uses each die's present envelopes (constant over
        ``t_rel``).
        """
        v = self.nodes.values
        inp_v, harm_v, osc_v, tc_v, shift_v = _DEMOD_BASEBAND[d](v)
        inp, harm, osc_ref, tc = int(inp_v), int(harm_v), int(osc_v), float(tc_v)
        out = np.zeros(t_rel.size, dtype=complex)
        g = self.transimpedance_v_per_a(inp)
        if g == 0.0:
            return out
        n_osc = len(self.oscs)  # two: _OSC_FREQS
        ref_arr = np.zeros(n_osc, dtype=np.int64)
        ref_arr[osc_ref] = harm
        w_osc = np.array([2 * math.pi * float(f) for f in _OSC_FREQS(v)])
        phase0 = np.array([osc.phase_rad for osc in self.oscs])
        dt = float(t_rel[1] - t_rel[0]) if t_rel.size > 1 else tc
        for ai, att in enumerate(self.attachments):
            if att.input != inp:
                continue
            model = att.die.model
            if states is not None and ai in states:
                _, x, u, drives = states[ai]
            else:
                drives = self.die_drives(att)
                u, _ = model.static_state(drives, contact=att.die.contact)
                x = np.repeat(att.die.x[:, :, None], t_rel.size, axis=2)
            ent = self._derived_state(att)  # once per settings change
            if u == ent.u and drives == ent.drives:  # (the values: the same objects)
                gains, f_osc = ent.gains, ent.f_osc
            else:  # e.g. the die snapped during the block: its statics in contact
                gains, f_osc = model.line_gains(drives, u, n_osc), model.osc_freqs(drives, n_osc)
            if gains is None:
                continue
            # the lines it sees, evaluated, rotated and summed in one compiled pass
            # (GyroModel.select_lines + LineSelection.evaluate: tests/sim_backend/test_stepping)
            total = baseband_lines(
                gains[0],
                gains[1],
                gains[2],
                gains[3],
                f_osc,
                ref_arr,
                w_osc,
                phase0,
                tc,
                dt,
                np.ascontiguousarray(x, dtype=np.complex128),
                np.ascontiguousarray(t_rel, dtype=float),
            )
            out += g * math.sqrt(2.0) * total
        shift = math.radians(float(shift_v))
        return out * complex(math.cos(shift), -math.sin(shift)) if shift else out

    def _run_grid(self, active: list[int], t0: float, dt: float, n: int) -> None:
        """One grid of ``n`` steps with every setting held (the drives, statics and line
        gains read once per settings change: :meth:`_derived_state`)."""
        self._grid(active, t0, dt, n)

    def _grid(self, active: list[int], t0: float, dt: float, n: int) -> None:
        v = self.nodes.values
        states: dict[int, _GridState] = {}
        wired: list[int] = []
        for ai, att in enumerate(self.attachments):
            drives = self.die_drives(att)  # held over the grid: read once for every demod
            traj, u = att.die.evolve(dt, n, drives, self.rng)
            states[ai] = (att, traj, u, drives)
            wired.append(att.input)
        t_rel = dt * np.arange(1, n + 1)
        # (an input no die is wired to reads 0 V: it cannot clip, its factor is 1)
        clip: dict[int, float] = {i: self.clip_factor(i) for i in (0, 1) if i in wired}
        for d in active:
            z = self._baseband(d, t_rel, states)
            inp_v, order_v, tc_v, rate_v, enable_v = _DEMOD_GRID[d](v)
            inp = int(inp_v)
            if clip.get(inp, 1.0) < 1.0:
                z = z * clip[inp]
            freq = self.demod_freq_hz(d)
            psd = self._noise_psd_v2_per_hz(inp, freq)
            sig = math.sqrt(psd / (2.0 * dt))
            z = z + sig * self.rng.standard_normal((n, 2)).view(np.complex128)[:, 0]
            self.demods[d].run(
                t0,
                dt,
                z,
                order=int(order_v),
                tc_s=float(tc_v),
                rate_hz=float(rate_v),
                freq_hz=freq,
                clockbase_hz=CLOCKBASE_HZ,
                emit=int(enable_v) == 1
                or any(k.startswith("sweeper") for k in self.demods[d].listeners),
            )
        for osc, f_v in zip(self.oscs, _OSC_FREQS(v), strict=True):
            f = float(f_v)
            osc.phase_rad = (osc.phase_rad + 2 * math.pi * f * dt * n) % (2 * math.pi)
