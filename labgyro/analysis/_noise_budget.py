"""Noise budget of an FM gyroscope at its operating point: which term limits the Allan curve.

A PLL holds the detected phase of the tracked mode at its setpoint; any phase noise ``δφ`` on
the detected current is turned into a frequency error ``δω = Γ δφ`` (``Γ = ω0 / 2Q``, the
inverse slope of the resonance phase) within the loop bandwidth. Three kinds of noise reach
the tracked frequency (all one-sided densities; ``y = δf / f0``; docs/physics.md, noise
budget):

* **thermomechanical** — the force noise ``S_F = 4 kB T c`` moves the resonator's phase:
  ``h0 = 2 kB T / (m ω0³ Q X²)`` at motion amplitude ``X`` (peak), i.e.
  ``σ_y²(τ) = kB T / (m ω0³ Q X² τ)`` (Cleland & Roukes, J. Appl. Phys. 92, 2758 (2002));
* **readout** — an additive current noise ``S_i`` (A²/Hz) at the detection frequency on a
  motional current of rms ``I``: ``S_φ = S_i / I²`` and ``h0 = S_i / (4 Q² I²)``. ``S_i`` sums
  the HF2TA feedback resistor's Johnson noise ``4 kB T / R``, its input voltage noise through
  the port capacitance ``(e_TA ω C)²``, the HF2 input noise referred to the input
  ``(e_HF2 / G)²`` and, when given, the Tabor's output noise through the driven electrode's
  capacitance ``(e_Tabor ω C_drive)²``;
* **the die's own frequency noise** — ``σ²(τ) = A/τ + F + Cτ`` (white, flicker, random-walk
  FM), the levels of the die.

The first two are white FM: they add to the die's ``A``. All figures hold for
``τ ≳ 3 / bandwidth`` (below, the loop filters the noise) and for small departures from the
lock point.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "BOLTZMANN_J_PER_K",
    "EPSILON_0_F_PER_M",
    "DieFrequencyNoise",
    "DriveResponse",
    "NoiseBudget",
    "ReadoutChain",
    "calibrated_die_noise",
    "half_frequency_drive",
    "noise_budget",
    "readout_current_psd_a2_per_hz",
    "readout_white_fm_h0",
    "thermomechanical_white_fm_h0",
]

BOLTZMANN_J_PER_K = 1.380649e-23
EPSILON_0_F_PER_M = 8.8541878128e-12
_TWO_LN2 = 2.0 * math.log(2.0)


@dataclass(frozen=True)
class ReadoutChain:
    """The detection chain's noise sources (one-sided densities) and settings.

    Attributes
    ----------
    current_gain_v_per_a : float
        HF2TA feedback resistance (its current gain, V/A).
    voltage_gain : float
        HF2TA voltage gain after the current stage.
    port_capacitance_f : float
        Capacitance at the HF2TA input (every electrode wired to it).
    ta_voltage_noise_v_per_rthz, hf2_input_noise_v_per_rthz : float
        HF2TA op-amp input voltage noise and HF2 input noise (the simulated bench's values
        by default: 3 nV/√Hz, 8 nV/√Hz).
    tabor_noise_v_per_rthz : float or None
        Tabor output voltage noise at the detection frequency, at the die. None: not known
        (no public datasheet; the simulated Tabor is noiseless) — the budget then says so.
    drive_capacitance_f : float
        Capacitance of the driven electrode(s) through which the Tabor noise flows.
    temp_k : float
        Temperature of the feedback resistor.
    """

    current_gain_v_per_a: float
    port_capacitance_f: float
    voltage_gain: float = 1.0
    ta_voltage_noise_v_per_rthz: float = 3e-9
    hf2_input_noise_v_per_rthz: float = 8e-9
    tabor_noise_v_per_rthz: float | None = None
    drive_capacitance_f: float = 0.0
    temp_k: float = 295.15

    def __post_init__(self) -> None:
        if not self.current_gain_v_per_a > 0:
            raise ValueError(f"current_gain_v_per_a must be > 0, got {self.current_gain_v_per_a}")
        if not self.port_capacitance_f >= 0:
            raise ValueError("port_capacitance_f must be >= 0")


def readout_current_psd_a2_per_hz(chain: ReadoutChain, detect_hz: float) -> dict[str, float]:
    """Input-referred current noise of each readout source at ``detect_hz`` (A²/Hz)."""
    omega = 2.0 * math.pi * detect_hz
    gain = chain.current_gain_v_per_a * chain.voltage_gain
    terms = {
        "hf2ta_johnson": 4.0 * BOLTZMANN_J_PER_K * chain.temp_k / chain.current_gain_v_per_a,
        "hf2ta_voltage": (chain.ta_voltage_noise_v_per_rthz * omega * chain.port_capacitance_f)
        ** 2,
        "hf2_input": (chain.hf2_input_noise_v_per_rthz / gain) ** 2,
    }
    if chain.tabor_noise_v_per_rthz is not None:
        terms["tabor"] = (chain.tabor_noise_v_per_rthz * omega * chain.drive_capacitance_f) ** 2
    return terms


def readout_white_fm_h0(current_psd_a2_per_hz: float, signal_rms_a: float, q: float) -> float:
    """White FM level ``h0 = S_i / (4 Q² I²)`` a current noise puts on the tracked frequency."""
    if not (signal_rms_a > 0 and q > 0):
        raise ValueError("signal_rms_a and q must be > 0")
    return current_psd_a2_per_hz / (4.0 * q * q * signal_rms_a**2)


def thermomechanical_white_fm_h0(
    *, mass_kg: float, f0_hz: float, q: float, motion_m: float, temp_k: float = 295.15
) -> float:
    """White FM level ``h0 = 2 kB T / (m ω0³ Q X²)`` of the thermomechanical force noise."""
    if not (mass_kg > 0 and f0_hz > 0 and q > 0 and motion_m > 0):
        raise ValueError("mass_kg, f0_hz, q and motion_m must be > 0")
    w0 = 2.0 * math.pi * f0_hz
    return 2.0 * BOLTZMANN_J_PER_K * temp_k / (mass_kg * w0**3 * q * motion_m**2)


@dataclass(frozen=True)
class DriveResponse:
    """Small-motion response of a parallel-plate electrode to a pure AC half-frequency drive."""

    vac_pk_v: float
    motion_m: float
    gap_fraction: float
    current_3w_rms_a: float
    detect_hz: float


def half_frequency_drive(
    *,
    vac_pk_v: float,
    mass_kg: float,
    f0_hz: float,
    q: float,
    gap_m: float,
    area_m2: float,
    dcdx_f_per_m: float | None = None,
) -> DriveResponse:
    """Motion and 3ω current of ``V = A sin(ω0 t / 2)`` on a parallel plate (docs/physics.md).

    Force at 2ω_a: ``ε0 A_e A² / (4 g²)``; motion at resonance ``X = Q F / k``; 3ω current
    ``(3/2) A ω_a C0 (X/g)`` (peak), returned rms. Small motion (``X/g ≲ 0.2``: beyond, the
    amplitude spring and the cubic terms shift it by a few per cent); no DC bias. With
    ``dcdx_f_per_m`` the electrode is a comb (``area_m2`` unused): force ``(dC/dx) A²/4``,
    3ω current ``(3/2) A ω_a (dC/dx) X``, exact at any motion within the comb's travel
    (``gap_fraction`` is still ``X/g``).
    """
    coupling = area_m2 if dcdx_f_per_m is None else dcdx_f_per_m
    if min(vac_pk_v, mass_kg, f0_hz, q, gap_m, coupling) <= 0:
        raise ValueError("every argument of half_frequency_drive must be > 0")
    w0 = 2.0 * math.pi * f0_hz
    if dcdx_f_per_m is not None:
        force = dcdx_f_per_m * vac_pk_v**2 / 4.0
        motion = q * force / (mass_kg * w0**2)
        i3_pk = 1.5 * vac_pk_v * (w0 / 2.0) * dcdx_f_per_m * motion
        return DriveResponse(vac_pk_v, motion, motion / gap_m, i3_pk / math.sqrt(2.0), 1.5 * f0_hz)
    force = EPSILON_0_F_PER_M * area_m2 * vac_pk_v**2 / (4.0 * gap_m**2)
    motion = q * force / (mass_kg * w0**2)
    c0 = EPSILON_0_F_PER_M * area_m2 / gap_m
    i3_pk = 1.5 * vac_pk_v * (w0 / 2.0) * c0 * motion / gap_m
    return DriveResponse(vac_pk_v, motion, motion / gap_m, i3_pk / math.sqrt(2.0), 1.5 * f0_hz)


@dataclass(frozen=True)
class DieFrequencyNoise:
    """The die's own fractional-frequency noise: one-sided levels h0, h_-1, h_-2 (drift 0)."""

    white_fm_h0: float
    flicker_fm_h_1: float
    random_walk_fm_h_2: float

    def avar(self, tau_s: np.ndarray) -> np.ndarray:
        """Allan variance of y: ``h0/(2τ) + 2 ln2 h_-1 + (2π²/3) h_-2 τ``."""
        t = np.asarray(tau_s, dtype=float)
        return (
            self.white_fm_h0 / (2.0 * t)
            + _TWO_LN2 * self.flicker_fm_h_1
            + (2.0 * math.pi**2 / 3.0) * self.random_walk_fm_h_2 * t
        )


@dataclass(frozen=True)
class NoiseBudget:
    """Allan deviation of each term at each τ, in rate units (°/h), and what limits it.

    ``terms_deg_per_h`` maps a term (``thermomechanical``, ``readout``, ``die_white``,
    ``die_flicker``, ``die_random_walk``) to its Allan deviation at ``tau_s``; ``total``
    is their root sum of squares. ``readout_sources`` splits the readout's white level into
    its sources (fraction of the readout current noise). ``notes`` carries the conditions
    and what the budget cannot say.
    """

    tau_s: np.ndarray
    terms_deg_per_h: dict[str, np.ndarray]
    total_deg_per_h: np.ndarray
    sigma_min_deg_per_h: float
    tau_min_s: float
    limiting_term: str
    arw_deg_per_sqrt_h: dict[str, float]
    readout_sources: dict[str, float]
    conditions: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def at(self, tau_s: float) -> dict[str, float]:
        """Each term's and the total's Allan deviation (°/h) at the grid point nearest ``tau_s``."""
        i = int(np.argmin(np.abs(np.log(self.tau_s / tau_s))))
        out = {k: float(v[i]) for k, v in self.terms_deg_per_h.items()}
        out["total"] = float(self.total_deg_per_h[i])
        out["tau_s"] = float(self.tau_s[i])
        return out

    def compare(self, tau_s: np.ndarray, adev_deg_per_h: np.ndarray) -> np.ndarray:
        """Ratio of a measured Allan deviation to the budget's total at the same τ."""
        t = np.asarray(tau_s, dtype=float)
        total = np.interp(np.log(t), np.log(self.tau_s), self.total_deg_per_h)
        return np.asarray(adev_deg_per_h, dtype=float) / total

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready summary (no per-τ arrays except at the decades and at the minimum)."""
        picks = sorted({*(10.0 ** np.arange(0, 5)), self.tau_min_s})
        return {
            "sigma_min_deg_per_h": self.sigma_min_deg_per_h,
            "tau_min_s": self.tau_min_s,
            "limiting_term": self.limiting_term,
            "arw_deg_per_sqrt_h": dict(self.arw_deg_per_sqrt_h),
            "readout_sources": dict(self.readout_sources),
            "at_tau": [self.at(t) for t in picks if self.tau_s[0] <= t <= self.tau_s[-1]],
            "conditions": dict(self.conditions),
            "notes": list(self.notes),
        }


def noise_budget(
    *,
    f0_hz: float,
    q: float,
    mass_kg: float,
    motion_m: float,
    signal_rms_a: float,
    detect_hz: float,
    chain: ReadoutChain,
    scale_factor_hz_per_dps: float,
    die: DieFrequencyNoise | None = None,
    temp_k: float = 295.15,
    bandwidth_hz: float | None = None,
    tau_s: np.ndarray | None = None,
    thermomechanical: bool = True,
) -> NoiseBudget:
    """The budget of a PLL-tracked mode at one operating point (see the module docs).

    Parameters
    ----------
    f0_hz, q, mass_kg
        The tracked mode's frequency, quality factor and modal mass.
    motion_m
        Motion amplitude at the electrode (m, peak).
    signal_rms_a
        Motional current at the detection frequency (A rms), measured or from the model.
    detect_hz
        Detection frequency (1ω: f0; 3ω of a half-frequency drive: 1.5 f0).
    chain
        The readout chain.
    scale_factor_hz_per_dps
        Frequency shift per °/s, to express the budget as a rate.
    die
        The die's own frequency noise (None: not known, the budget is the chain's only).
    temp_k
        Temperature of the die (thermomechanical term).
    bandwidth_hz
        PLL bandwidth; the grid starts at ``3 / bandwidth`` (the validity of white FM).
    tau_s
        Averaging times (default log-spaced from the validity limit to 10⁴ s).
    thermomechanical
        Include the thermomechanical term.
    """
    if not scale_factor_hz_per_dps > 0:
        raise ValueError("scale_factor_hz_per_dps must be > 0")
    t_lo = 3.0 / bandwidth_hz if bandwidth_hz else 0.1
    taus = np.logspace(math.log10(t_lo), 4.0, 161) if tau_s is None else np.asarray(tau_s)
    to_dph = f0_hz / scale_factor_hz_per_dps * 3600.0
    sources = readout_current_psd_a2_per_hz(chain, detect_hz)
    s_i = sum(sources.values())
    h0 = {"readout": readout_white_fm_h0(s_i, signal_rms_a, q)}
    if thermomechanical:
        h0["thermomechanical"] = thermomechanical_white_fm_h0(
            mass_kg=mass_kg, f0_hz=f0_hz, q=q, motion_m=motion_m, temp_k=temp_k
        )
    terms = {k: np.sqrt(v / (2.0 * taus)) * to_dph for k, v in h0.items()}
    if die is not None:
        terms.update(_die_terms(die, taus, to_dph))
    total = np.sqrt(sum(v**2 for v in terms.values()))
    i_min = int(np.argmin(total))
    limiting = max(terms, key=lambda k: float(terms[k][i_min]))
    arw = {k: math.sqrt(v / 2.0) * to_dph / 60.0 for k, v in h0.items()}
    if die is not None:
        arw["die"] = math.sqrt(die.white_fm_h0 / 2.0) * to_dph / 60.0
    arw["total_white"] = math.sqrt(sum(a * a for a in arw.values()))
    notes = _notes(chain, s_i, detect_hz, t_lo, edge=i_min in (0, len(taus) - 1))
    conditions = {
        "f0_hz": f0_hz,
        "q": q,
        "mass_kg": mass_kg,
        "motion_m": motion_m,
        "signal_rms_a": signal_rms_a,
        "detect_hz": detect_hz,
        "scale_factor_hz_per_dps": scale_factor_hz_per_dps,
        "temp_k": temp_k,
        "bandwidth_hz": bandwidth_hz,
        "chain": asdict(chain),
        "white_fm_h0": h0,
    }
    share = {k: v / s_i for k, v in sources.items()} if s_i > 0 else {}
    return NoiseBudget(
        tau_s=taus,
        terms_deg_per_h=terms,
        total_deg_per_h=total,
        sigma_min_deg_per_h=float(total[i_min]),
        tau_min_s=float(taus[i_min]),
        limiting_term=limiting,
        arw_deg_per_sqrt_h=arw,
        readout_sources=share,
        conditions=conditions,
        notes=notes,
    )


def _die_terms(die: DieFrequencyNoise, taus: np.ndarray, to_dph: float) -> dict[str, np.ndarray]:
    """The die's white, flicker and random-walk Allan deviations (°/h) on ``taus``."""
    return {
        "die_white": np.sqrt(die.white_fm_h0 / (2.0 * taus)) * to_dph,
        "die_flicker": np.full_like(taus, math.sqrt(_TWO_LN2 * die.flicker_fm_h_1)) * to_dph,
        "die_random_walk": np.sqrt((2.0 * math.pi**2 / 3.0) * die.random_walk_fm_h_2 * taus)
        * to_dph,
    }


def _notes(
    chain: ReadoutChain, s_i: float, detect_hz: float, t_lo: float, *, edge: bool
) -> list[str]:
    """The budget's conditions and what it leaves out, in words."""
    notes = [f"valid for tau >= {t_lo:.3g} s (white FM past the loop bandwidth) and small noise"]
    if chain.tabor_noise_v_per_rthz is None:
        omega = 2.0 * math.pi * detect_hz
        c = chain.drive_capacitance_f
        equal = math.sqrt(s_i) / (omega * c) if c > 0 else math.inf
        notes.append(
            "Tabor output noise not included (not known; the simulated Tabor is noiseless): "
            f"it would equal the rest of the readout at {equal:.3g} V/sqrt(Hz) at the die"
        )
    if edge:
        notes.append("the total has no minimum inside the tau grid: sigma_min is at its edge")
    return notes


def calibrated_die_noise(
    *,
    sigma_min_y: float,
    tau_min_s: float,
    chain_white_fm_h0: float,
    flicker_fraction: float = 0.5,
) -> tuple[DieFrequencyNoise, bool]:
    """The die's levels that make the *total* Allan curve reach ``σ_min`` at ``τ*``.

    With ``σ²(τ) = A/τ + F + Cτ`` the target (flicker share ``φ``) needs
    ``A = (1 − φ) σ²_min τ*/2`` of white FM in all; the chain (readout, thermomechanical)
    already brings ``h0_chain / 2``, so the die keeps ``A − h0_chain/2``. Returns the die's
    levels and whether the target is reachable (False when the chain alone exceeds ``A``: the
    die's white level is then 0 and the total's minimum is higher and later than the target).
    """
    if not (sigma_min_y > 0 and tau_min_s > 0 and 0.0 <= flicker_fraction < 1.0):
        raise ValueError("sigma_min_y, tau_min_s > 0 and flicker_fraction in [0, 1) required")
    var_min = sigma_min_y**2
    a_total = (1.0 - flicker_fraction) * var_min * tau_min_s / 2.0
    c_rw = (1.0 - flicker_fraction) * var_min / (2.0 * tau_min_s)
    a_die = a_total - chain_white_fm_h0 / 2.0
    die = DieFrequencyNoise(
        white_fm_h0=2.0 * max(a_die, 0.0),
        flicker_fm_h_1=flicker_fraction * var_min / _TWO_LN2,
        random_walk_fm_h_2=c_rw * 3.0 / (2.0 * math.pi**2),
    )
    return die, a_die >= 0.0
