"""PID Advisor module (``pidAdvisor``) of the simulated HF2 data server, with the HF2 PLL model.

The advisor models one loop of the HF2: its controller ``C(s) = P + I/s + D s`` (PLL: in Hz
per degree), the detector demodulator (``demod/order`` RC stages of ``demod/timeconstant``),
a dead time (``dut/delay`` plus half of the HF2 PLL's 1 ms update period) and the device
under test chosen by ``dut/source``:

* 3, resonator frequency: the detected phase follows the drive frequency through the
  mode's amplitude decay time ``τ = dut/q / (π dut/fcenter)``:
  ``G(s) = 360 τ · dut/gain / (1 + s τ)`` degrees per hertz (``dut/gain``: the share of the
  detected phase the motion moves, 1 without feedthrough);
* 4, internal PLL (``pid/type`` ``pll``, the HF2 PLL locking onto a signal at a fixed
  frequency): the phase error integrates the frequency offset, ``G(s) = 360 · dut/gain / s``;
* 1 and 2, first- and second-order low-pass (``dut/bw``, ``dut/damping``), gain ``dut/gain``.

``calculate`` = 1 computes the advice: the PI zero is put on the device's pole (3; on the low
pass's pole for 1, a quarter of the target for 4 and 2), the detector time constant (unless
``pid/autobw`` is 0 and ``demod/timeconstant`` is set, non-zero) is the longest that keeps a
60° phase margin at the target, and the gains are scaled numerically until the open loop
crosses unity gain at ``pid/targetbw``. Results: ``pid/p``, ``pid/i``, ``pid/d``, ``bw`` (the
closed loop's −3 dB bandwidth), ``pm`` and ``pmfreq`` (phase margin, dead time included, and
where), ``stable``, ``targetfail`` (unstable, or no crossover within 10 % of the
target), ``bode`` (closed loop, ``{"grid", "x", "y"}``) and ``step`` (its step response,
``{"grid", "x"}``); ``calculate`` returns to 0. ``todevice`` = 1 writes gains and
detector filter into ``plls/<index>`` (``pid/type`` pll) or ``pids/<index>``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from scipy.optimize import brentq

from sim_backend.zi._modules import SimModule

if TYPE_CHECKING:
    pass

__all__ = ["SimPIDAdvisor", "pll_loop"]

#: Phase margin the advice keeps (degrees).
MARGIN_DEG = 60.0
#: HF2 PLL update period (s): the loop's sampling, half of it a dead time.
UPDATE_PERIOD_S = 1e-3

_NODES: dict[str, tuple[str, Any, str]] = {
    "/device": ("String", "", "None"),
    "/index": ("Integer", 0, "None"),
    "/auto": ("Integer", 0, "None"),
    "/calculate": ("Integer", 0, "None"),
    "/todevice": ("Integer", 0, "None"),
    "/advancedmode": ("Integer", 0, "None"),
    "/pid/type": ("String", "pid", "None"),
    "/pid/mode": ("Integer", 3, "None"),
    "/pid/targetbw": ("Double", 10.0, "Hz"),
    "/pid/p": ("Double", 0.0, "None"),
    "/pid/i": ("Double", 0.0, "None"),
    "/pid/d": ("Double", 0.0, "None"),
    "/pid/rate": ("Double", 1000.0, "Hz"),
    "/pid/autobw": ("Integer", 1, "None"),
    "/pid/autolimit": ("Integer", 1, "None"),
    "/pid/dlimittimeconst": ("Double", 0.0, "s"),
    "/pid/targetfail": ("Integer", 0, "None"),
    "/demod/timeconstant": ("Double", 0.0, "s"),
    "/demod/order": ("Integer", 4, "None"),
    "/demod/harmonic": ("Integer", 1, "None"),
    "/dut/source": ("Integer", 4, "None"),
    "/dut/fcenter": ("Double", 100e3, "Hz"),
    "/dut/q": ("Double", 1000.0, "None"),
    "/dut/gain": ("Double", 1.0, "None"),
    "/dut/bw": ("Double", 1000.0, "Hz"),
    "/dut/damping": ("Double", 0.1, "None"),
    "/dut/delay": ("Double", 0.0, "s"),
    "/display/freq1": ("Double", 0.0, "Hz"),
    "/display/freq2": ("Double", 0.0, "Hz"),
    "/display/timestart": ("Double", 0.0, "s"),
    "/display/timeend": ("Double", 0.0, "s"),
    "/bw": ("Double", 0.0, "Hz"),
    "/pm": ("Double", 0.0, "deg"),
    "/pmfreq": ("Double", 0.0, "Hz"),
    "/stable": ("Integer", 0, "None"),
    "/targetfail": ("Integer", 0, "None"),
    "/progress": ("Double", 0.0, "None"),
    "/bode": ("ZIAdvisorWave", {}, "None"),
    "/step": ("ZIAdvisorWave", {}, "None"),
    "/impulse": ("ZIAdvisorWave", {}, "None"),
    "/response": ("Integer", 0, "None"),
    "/tf/closedloop": ("Integer", 1, "None"),
    "/tf/input": ("Integer", 0, "None"),
    "/tf/output": ("Integer", 0, "None"),
}


def _plant(source: int, v: dict[str, Any]) -> tuple[list[float], list[float], float | None]:
    """(numerator, denominator, pole to cancel in rad/s or None) of the device model."""
    gain = float(v["/dut/gain"])
    if source == 3:
        tau = float(v["/dut/q"]) / (math.pi * float(v["/dut/fcenter"]))
        return [360.0 * tau * gain], [tau, 1.0], 1.0 / tau
    if source == 4:
        return [360.0 * gain], [1.0, 0.0], None
    wb = 2 * math.pi * float(v["/dut/bw"])
    if source == 1:
        return [gain], [1.0 / wb, 1.0], wb
    if source == 2:
        z = float(v["/dut/damping"])
        return [gain], [1.0 / wb**2, 2 * z / wb, 1.0], None
    raise RuntimeError(f"ZIAPIException: pidAdvisor: dut/source {source} is not modelled")


def pll_loop(
    p: float, i: float, d: float, plant: tuple[list[float], list[float]], order: int, tc_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Open loop ``C·G·F`` as (numerator, denominator) polynomials in ``s`` (no delay)."""
    num = np.polymul([d, p, i], plant[0])
    den = np.polymul([1.0, 0.0], plant[1])
    for _ in range(order):
        den = np.polymul(den, [tc_s, 1.0])
    return np.asarray(num, dtype=float), np.asarray(den, dtype=float)


class SimPIDAdvisor(SimModule):
    """The PID Advisor (see the module doc)."""

    NAME = "pidAdvisor"
    NODES: ClassVar[dict[str, tuple[str, Any, str]]] = _NODES

    def _on_set(self, key: str) -> None:
        if key == "/calculate" and int(self._values[key]) == 1:
            self._calculate()
            self._values[key] = 0
        elif key == "/todevice" and int(self._values[key]) == 1:
            self._to_device()
            self._values[key] = 0

    def execute(self) -> None:
        """Start the module (the advice itself runs on ``calculate``)."""
        self._running = True
        if int(self._values["/auto"]):
            self._calculate()

    def progress(self) -> np.ndarray:
        """1 once an advice is there."""
        return np.array([float(self._values["/progress"])])

    def finished(self) -> bool:
        """No calculation is pending."""
        return int(self._values["/calculate"]) == 0

    # ---------------------------------------------------------------- advice
    def _delay_s(self) -> float:
        return float(self._values["/dut/delay"]) + UPDATE_PERIOD_S / 2.0

    def _calculate(self) -> None:
        v = self._values
        bw_hz = float(v["/pid/targetbw"])
        if not (math.isfinite(bw_hz) and bw_hz > 0):
            raise RuntimeError("ZIAPIException: pidAdvisor: pid/targetbw must be > 0")
        num_g, den_g, pole = _plant(int(v["/dut/source"]), v)
        order = max(1, min(8, int(v["/demod/order"])))
        wc = 2 * math.pi * bw_hz
        zero = pole if pole is not None else wc / 4.0
        lead = math.degrees(math.atan(wc / zero)) if pole is None else 0.0
        # phase left for the detector filter at the crossover: the loop's integrators cost
        # 90° each (the controller's; the internal PLL's oscillator adds one), the zero's
        # lead gives some back
        base = 0.0 if int(v["/dut/source"]) == 4 else 90.0
        budget = base + lead - MARGIN_DEG - math.degrees(wc * self._delay_s())
        tc = float(v["/demod/timeconstant"])
        if tc <= 0 or int(v["/auto"]) or int(v["/pid/autobw"]):
            tc = math.tan(math.radians(max(budget, 1.0) / order)) / wc
        mode = int(v["/pid/mode"])
        ratio_p = 1.0 / zero if mode & 1 else 0.0

        def mag(k: float) -> float:
            num, den = pll_loop(k * ratio_p, k if mode & 2 else 0.0, 0.0, (num_g, den_g), order, tc)
            s = 1j * wc
            return float(abs(np.polyval(num, s) / np.polyval(den, s))) - 1.0

        k_lo, k_hi = 1e-12, 1.0
        while mag(k_hi) < 0 and k_hi < 1e15:
            k_hi *= 10.0
        k = brentq(mag, k_lo, k_hi, rtol=1e-10) if mag(k_hi) >= 0 else float("nan")
        p, i = k * ratio_p, (k if mode & 2 else 0.0)
        v["/pid/p"], v["/pid/i"], v["/pid/d"] = p, i, 0.0
        v["/demod/timeconstant"] = tc
        v["/demod/order"] = order
        self._results(p, i, (num_g, den_g), order, tc, bw_hz)
        v["/progress"] = 1.0

    def _results(
        self,
        p: float,
        i: float,
        plant: tuple[list[float], list[float]],
        order: int,
        tc: float,
        bw_hz: float,
    ) -> None:
        v = self._values
        num, den = pll_loop(p, i, 0.0, plant, order, tc)
        f = np.logspace(-2, 2, 801) * bw_hz
        s = 2j * math.pi * f
        loop = np.polyval(num, s) / np.polyval(den, s) * np.exp(-s * self._delay_s())
        closed = loop / (1.0 + loop)
        cross = int(np.argmin(np.abs(np.abs(loop) - 1.0)))
        phase = np.unwrap(np.angle(loop))  # the dead time's lag keeps growing: no wrap
        pm = 180.0 + math.degrees(float(phase[cross]))
        below = np.flatnonzero(np.abs(closed) < 1 / math.sqrt(2))
        v["/bw"] = float(f[below[0]]) if below.size else float(f[-1])
        v["/pm"], v["/pmfreq"] = pm, float(f[cross])
        poles = np.roots(np.polyadd(den, num))
        v["/stable"] = int(bool(np.all(poles.real < 0)) and pm > 0)
        missed = abs(v["/pmfreq"] / bw_hz - 1.0) > 0.1 or not v["/stable"]
        v["/targetfail"] = v["/pid/targetfail"] = int(missed)
        v["/bode"] = {"grid": f, "x": closed.real.copy(), "y": closed.imag.copy()}
        from scipy.signal import lti  # here: a simulated run that never asks the advisor skips it

        t = np.linspace(0.0, 10.0 / bw_hz, 2001)
        _, y = lti(num, np.polyadd(den, num)).step(T=t)
        v["/step"] = {"grid": t, "x": np.asarray(y)}

    def _to_device(self) -> None:
        v = self._values
        hf2 = self._server.hf2
        if str(v["/device"]).lower().strip("/") != hf2.serial:
            raise RuntimeError("ZIAPIException: pidAdvisor: set device before todevice")
        idx = int(v["/index"])
        branch = "plls" if str(v["/pid/type"]).lower() == "pll" else "pids"
        hf2.set(f"{branch}/{idx}/p", float(v["/pid/p"]))
        hf2.set(f"{branch}/{idx}/i", float(v["/pid/i"]))
        hf2.set(f"{branch}/{idx}/d", float(v["/pid/d"]))
        if branch == "plls":
            hf2.set(f"plls/{idx}/timeconstant", float(v["/demod/timeconstant"]))
            hf2.set(f"plls/{idx}/order", int(v["/demod/order"]))
            hf2.set(f"plls/{idx}/harmonic", int(v["/demod/harmonic"]))
