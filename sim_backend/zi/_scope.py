"""The HF2's scope: scope waves (``/devN/scopes/0/wave``) and the Scope module (``scopeModule``).

A scope shot is 2048 samples at ``210 MHz / 2**scopes/0/time`` of the channel
``scopes/0/channel`` (0, 1: signal inputs; 2, 3: signal outputs). An input's wave is the
port current's spectral lines of every die wired there (the lines the demodulators see,
:meth:`~sim_backend.SimHF2LI.input_peak_v`'s), times the HF2TA gain, plus the detection
chain's white noise over the scope's bandwidth, clipped at the input range (what the ADC
does); an output's wave is its offset plus its mixer channel's sine. With a trigger channel
(``scopes/0/trigchannel`` >= 0) a shot starts where the wave rises through
``scopes/0/triglevel`` (a fraction of the range, in 1/32768); ``trigholdoff`` separates
shots. Values are volts.

The Scope module (``mode`` 1 time domain, 3 FFT of each shot, ``fft/window`` 1 Hann) reads
shots while ``scopes/0/enable`` is 1: ``records`` counts them since ``execute``, ``read()``
returns the last ``historylength`` records as ``{"/devN/scopes/0/wave": [[record], ...]}``,
each record ``{"timestamp", "dt", "flags", "totalsamples", "wave" (channels, N),
"channelscaling", ...}``. ``averager/weight`` > 1 averages records exponentially.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from sim_backend.zi._modules import SimModule

if TYPE_CHECKING:
    from sim_backend.zi._hf2 import SimHF2LI
    from sim_backend.zi._server import SimHF2Connection

__all__ = ["SCOPE_SAMPLES", "SimScopeModule", "scope_shot"]

SCOPE_SAMPLES = 2048
CLOCKBASE_HZ = 210e6
#: Shots one read or poll delivers at most (the USB link's limit; ``scopeskipped`` beyond).
MAX_SHOTS = 50


def _input_wave(hf2: SimHF2LI, inp: int, t: np.ndarray) -> np.ndarray:
    g = hf2.transimpedance_v_per_a(inp)
    out = np.zeros(t.size)
    if g == 0.0:
        return out
    for att in hf2.attachments:
        if att.input != inp:
            continue
        drives = hf2.die_drives(att)
        model = att.die.model
        lines = model.current_lines(drives, len(hf2.oscs))
        if not lines:
            continue
        u, _ = model.static_state(drives, contact=att.die.contact)
        vals = model.evaluate_lines(lines, att.die.x, u)
        for ln, c in zip(lines, vals, strict=True):
            phase = sum(k * o.phase_rad for k, o in zip(ln.phase_vector, hf2.oscs, strict=False))
            out += (
                2.0 * g * np.real(complex(c) * np.exp(1j * (2 * math.pi * ln.freq_hz * t + phase)))
            )
    return out


def _output_wave(hf2: SimHF2LI, o: int, t: np.ndarray) -> np.ndarray:
    drive, _ = hf2.output_drive(o, None)
    osc = hf2.oscs[drive.osc]
    return drive.vdc_v + drive.vac_pk_v * np.cos(
        2 * math.pi * drive.freq_hz * t + osc.phase_rad + drive.phase_rad
    )


def scope_shot(hf2: SimHF2LI, t0_s: float) -> dict[str, Any]:
    """One scope record of the present channel, starting at bench time ``t0_s``."""
    v = hf2.nodes.values
    ch = int(v["scopes/0/channel"])
    fs = CLOCKBASE_HZ / 2 ** int(v["scopes/0/time"])
    n = 2 * SCOPE_SAMPLES  # twice the shot: room for the trigger to find its edge
    t = np.arange(n) / fs
    if ch in (0, 1):
        wave = _input_wave(hf2, ch, t)
        psd = hf2._noise_psd_v2_per_hz(ch, float(v[f"oscs/{0}/freq"]))
        wave = wave + math.sqrt(psd * fs / 2.0) * hf2.rng.standard_normal(n)
        rng = float(v[f"sigins/{ch}/range"])
        wave = np.clip(wave, -rng, rng)
    elif ch in (2, 3):
        wave = _output_wave(hf2, ch - 2, t)
        rng = float(v[f"sigouts/{ch - 2}/range"])
    else:
        raise RuntimeError(f"ZIAPIException: scopes/0/channel {ch} is not simulated (0..3)")
    start, flags = 0, 0
    trig = int(v["scopes/0/trigchannel"])
    if trig >= 0:
        level = float(v["scopes/0/triglevel"]) / 32768.0 * rng
        rising = np.flatnonzero((wave[:-1] < level) & (wave[1:] >= level))
        rising = rising[rising < n - SCOPE_SAMPLES]
        if rising.size:
            start = int(rising[0]) + 1
        else:
            flags |= 2  # missed trigger
    wave = wave[start : start + SCOPE_SAMPLES]
    return {
        "timestamp": np.uint64(round((t0_s + start / fs) * CLOCKBASE_HZ)),
        "triggertimestamp": np.uint64(round((t0_s + start / fs) * CLOCKBASE_HZ)),
        "dt": 1.0 / fs,
        "flags": flags,
        "totalsamples": SCOPE_SAMPLES,
        "wave": wave.reshape(1, -1),
        "channelenable": np.array([1]),
        "channelinput": np.array([ch]),
        "channelscaling": np.array([1.0]),
        "channeloffset": np.array([0.0]),
        "channelbwlimit": np.array([int(v["scopes/0/bwlimit"])]),
    }


def shots_due(hf2: SimHF2LI, t_from_s: float, t_to_s: float) -> list[dict[str, Any]]:
    """Shots the enabled scope takes between two bench times (at most :data:`MAX_SHOTS`)."""
    v = hf2.nodes.values
    if int(v["scopes/0/enable"]) != 1 or t_to_s <= t_from_s:
        return []
    fs = CLOCKBASE_HZ / 2 ** int(v["scopes/0/time"])
    period = SCOPE_SAMPLES / fs + max(float(v["scopes/0/trigholdoff"]), 1e-3)
    n = min(MAX_SHOTS, int((t_to_s - t_from_s) / period))
    return [scope_shot(hf2, t_from_s + k * period) for k in range(n)]


class SimScopeModule(SimModule):
    """The Scope module (see the module doc)."""

    NAME = "scopeModule"
    NODES: ClassVar[dict[str, tuple[str, Any, str]]] = {
        "/mode": ("Integer", 1, "None"),
        "/averager/weight": ("Integer", 1, "None"),
        "/averager/restart": ("Integer", 0, "None"),
        "/historylength": ("Integer", 20, "None"),
        "/externalscaling": ("Double", 1.0, "None"),
        "/records": ("Integer", 0, "None"),
        "/lastreplace": ("Integer", 1, "None"),
        "/clearhistory": ("Integer", 0, "None"),
        "/fft/window": ("Integer", 1, "None"),
        "/fft/power": ("Integer", 0, "None"),
        "/fft/spectraldensity": ("Integer", 0, "None"),
        "/channel": ("Integer", 1, "None"),
    }

    def __init__(self, server: SimHF2Connection) -> None:
        super().__init__(server)
        self._history: list[dict[str, Any]] = []
        self._t_last = 0.0
        self._avg: np.ndarray | None = None

    def execute(self) -> None:
        """Start reading shots."""
        hf2 = self._server.hf2
        hf2.advance()
        self._t_last = hf2.clock.now()
        self._values["/records"] = 0
        self._avg = None
        self._running = True

    def _update(self) -> None:
        if not self._running or not self._subs:
            return
        hf2 = self._server.hf2
        hf2.advance()
        now = hf2.clock.now()
        shots = shots_due(hf2, self._t_last, now)
        if shots or int(hf2.nodes.values["scopes/0/enable"]) != 1:
            self._t_last = now
        for rec in shots:
            self._history.append(self._process(rec))
            self._values["/records"] = int(self._values["/records"]) + 1
        del self._history[: -max(1, int(self._values["/historylength"]))]

    def _process(self, rec: dict[str, Any]) -> dict[str, Any]:
        wave = np.asarray(rec["wave"], dtype=float)
        if int(self._values["/mode"]) == 3:
            n = wave.shape[1]
            win = np.hanning(n) if int(self._values["/fft/window"]) == 1 else np.ones(n)
            spec = np.abs(np.fft.rfft(wave * win, axis=1)) * 2.0 / win.sum()
            if int(self._values["/fft/power"]):
                spec = spec**2
            rec = dict(rec, wave=spec, dt=1.0 / (n * rec["dt"]), totalsamples=spec.shape[1])
            wave = spec
        weight = max(1, int(self._values["/averager/weight"]))
        if weight > 1:
            self._avg = wave if self._avg is None else self._avg + (wave - self._avg) / weight
            rec = dict(rec, wave=self._avg.copy())
        return rec

    def progress(self) -> np.ndarray:
        """1 once the current record is complete (a shot is there)."""
        self._update()
        return np.array([1.0 if self._history else 0.0])

    def read(self, flat: bool = False) -> dict[str, Any]:
        """The last ``historylength`` records of every subscribed wave."""
        self._update()
        return {p: [[r] for r in self._history] for p in self._subs if self._history}

    def subscribe(self, path: str | list[str] | tuple[str, ...]) -> None:
        """Record ``/devN/scopes/0/wave`` (a list: each of its nodes)."""
        if isinstance(path, list | tuple):
            for one in path:
                self.subscribe(one)
            return
        rel = self._server.relative(str(path))
        if rel != "scopes/0/wave":
            raise RuntimeError(f"ZIAPIException: scopeModule: cannot subscribe {path}")
        super().subscribe(str(path).lower())
