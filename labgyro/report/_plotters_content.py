"""Plots recognised by content, for every procedure (registered under ``"*"``).

=========================  =============================================================
NXdata holding             plot
=========================  =============================================================
a ``tau``/``tau_s`` axis   Allan deviation (log-log) with its confidence band
and an ``adev``-like       (``<signal>_lower``/``_upper`` or ``adev_lower``/``_upper``)
signal                     and the IEEE 952 terms found in the results (``fit_<term>``
                           first, else ``<term>``: ``quantization_deg``,
                           ``arw_deg_per_sqrt_h``, ``bias_instability_deg_per_h``,
                           ``rrw_deg_per_h_per_sqrt_h``, ``rate_ramp_deg_per_h2``)
``rate_dps`` and           frequency vs rate with a weighted straight line (scale
``f_drive_hz`` and/or      factor) and its residuals; errors from ``<name>_err``
``f_sense_hz``
``temp_c`` and ``f0_hz``   f0 vs temperature with a straight line (df/dT, TCF in
and/or ``q``               ppm/°C) and residuals, Q vs temperature; heating and cooling
                           legs told apart
=========================  =============================================================

The rate-table, thermal and zero-rate procedures can register nicer plotters of their own
with :func:`~labgyro.report.register_plotter`; these stay as the fallback.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from labgyro.report._format import format_quantity
from labgyro.report._plots import (
    ANY_PROCEDURE,
    PlotSpec,
    finite,
    new_figure,
    per_die_views,
    register_plotter,
    set_log_scale,
    text_box,
    thin_log_minor_ticks,
)
from labgyro.report._view import FloatArray, RunView

__all__ = ["allan_plots", "linear_fit", "rate_plots", "thermal_plots"]

#: ``σ_min = 0.664 B`` on a flicker floor (IEEE 952), ``sqrt(2 ln2 / π)``
IEEE952_BI_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)


def linear_fit(
    x: FloatArray, y: FloatArray, err: FloatArray | None = None
) -> tuple[float, float, float, FloatArray]:
    """Weighted straight line: ``(slope, intercept, slope_err, residuals)``.

    With ``err`` the covariance is scaled by the reduced chi-square when it exceeds 1;
    without, by the residual variance.
    """
    use_err = err is not None and bool(np.all(np.isfinite(err) & (err > 0)))
    w = 1.0 / err if use_err and err is not None else np.ones_like(x)
    a = np.column_stack([x, np.ones_like(x)]) * w[:, None]
    coef, *_ = np.linalg.lstsq(a, y * w, rcond=None)
    resid = y - (coef[0] * x + coef[1])
    dof = x.size - 2
    slope_err = math.nan
    if dof > 0:
        chi2 = float(np.sum((resid * w) ** 2)) / dof
        s2 = max(1.0, chi2) if use_err else chi2
        cov = np.linalg.pinv(a.T @ a) * s2
        slope_err = math.sqrt(max(float(cov[0, 0]), 0.0))
    return float(coef[0]), float(coef[1]), slope_err, np.asarray(resid, dtype=np.float64)


# --------------------------------------------------------------------------- Allan

_TAU_NAMES = ("tau", "tau_s")
_DEV_HINTS = ("adev", "dev", "sigma")
_BAND_NAMES = (("{s}_lower", "{s}_upper"), ("adev_lower", "adev_upper"), ("lower", "upper"))
#: units of an Allan-deviation field -> factor from deg/s
_RATE_UNITS = {"deg/s": 1.0, "°/s": 1.0, "dps": 1.0, "deg/h": 3600.0, "°/h": 3600.0}
#: result key, label, sigma(tau) in deg/s for a term value in the key's units
_TERMS: tuple[tuple[str, str, Callable[[np.ndarray, float], np.ndarray]], ...] = (
    ("quantization_deg", "Q", lambda t, v: math.sqrt(3.0) * v / t),
    ("arw_deg_per_sqrt_h", "N (ARW)", lambda t, v: (v / 60.0) / np.sqrt(t)),
    (
        "bias_instability_deg_per_h",
        "B (bias instability)",
        lambda t, v: np.full_like(t, IEEE952_BI_FACTOR * v / 3600.0),
    ),
    ("rrw_deg_per_h_per_sqrt_h", "K (RRW)", lambda t, v: v / 216000.0 * np.sqrt(t / 3.0)),
    ("rate_ramp_deg_per_h2", "R (rate ramp)", lambda t, v: v / 3600.0**2 * t / math.sqrt(2.0)),
)


def _term(view: RunView, key: str) -> tuple[str, float, float | None] | None:
    for name in (f"fit_{key}", key):
        value = view.result(name)
        if value is not None and value > 0:
            return name, value, view.result_error(name)
    return None


def _allan_series(
    view: RunView, g: str
) -> tuple[str, str, FloatArray, FloatArray, tuple[FloatArray, FloatArray] | None] | None:
    """(signal, tau axis, tau, deviation, confidence band) of a group that holds an Allan
    deviation, or None."""
    sig = view.run.signals.get(g, "")
    tau_name = next(
        (a for a in [*view.run.axes.get(g, []), *_TAU_NAMES] if a in _TAU_NAMES),
        None,
    )
    if tau_name is None or not view.has(g, tau_name, sig):
        return None
    if not any(h in sig.lower() for h in _DEV_HINTS):
        return None
    tau, dev = view.numeric(g, tau_name), view.numeric(g, sig)
    if tau is None or dev is None or tau.size != dev.size:
        return None
    keep = finite(tau, dev) & (tau > 0) & (dev > 0)
    if not keep.any():
        return None
    band = next(
        (
            (lo[keep], hi[keep])
            for lo_p, hi_p in _BAND_NAMES
            if (lo := view.numeric(g, lo_p.format(s=sig))) is not None
            and (hi := view.numeric(g, hi_p.format(s=sig))) is not None
            and lo.size == keep.size
            and hi.size == keep.size
        ),
        None,
    )
    return sig, tau_name, tau[keep], dev[keep], band


def _allan_terms(
    ax: Any, view: RunView, tau: FloatArray, dev: FloatArray, factor: float
) -> list[str]:
    """Draw the IEEE 952 noise terms of the results and their sum; their text lines."""
    grid = np.geomspace(float(tau.min()), float(tau.max()), 200)
    total = np.zeros_like(grid)
    lines: list[str] = []
    for k, (key, label, sigma) in enumerate(_TERMS):
        found = _term(view, key)
        if found is None:
            continue
        name, value, error = found
        curve = sigma(grid, value) * factor
        total += curve**2
        ax.plot(grid, curve, "--", lw=1, color=f"C{k + 1}", label=label)
        res = view.run.results[name]
        lines.append(f"{label}: {format_quantity(value, res.units, error)}")
    if lines:
        ax.plot(grid, np.sqrt(total), "-", lw=1.5, color="k", label="sum of terms")
        ax.set_ylim(float(dev.min()) / 3.0, float(dev.max()) * 3.0)
    return lines


@register_plotter(ANY_PROCEDURE)
def allan_plots(view: RunView) -> list[PlotSpec]:
    """Allan deviation vs tau with its confidence band and the fitted noise terms."""
    out: list[PlotSpec] = []
    for g in view.run.data:
        series = _allan_series(view, g)
        if series is None:
            continue
        sig, tau_name, tau, dev, band = series
        # a rate deviation is drawn in °/h, the units the results are quoted in
        units = view.units(g, sig)
        per_s = _RATE_UNITS.get(units) == 1.0
        scale, shown = (3600.0, "°/h") if per_s else (1.0, units)
        dev = dev * scale
        band = (band[0] * scale, band[1] * scale) if band is not None else None
        fig, (ax,) = new_figure(1, size=(7.5, 5.2))
        if band is not None:
            conf = view.result("confidence")
            pct = f" ({100 * conf:.3g} %)" if conf is not None and 0 < conf < 1 else ""
            ax.fill_between(
                tau, band[0], band[1], color="C0", alpha=0.22, label=f"confidence interval{pct}"
            )
        ax.plot(tau, dev, "o-", ms=3.5, lw=1, color="C0", label="Allan deviation")
        set_log_scale(ax, "x")
        set_log_scale(ax, "y")
        thin_log_minor_ticks(ax, "x", tau)
        factor = _RATE_UNITS.get(units)
        factor = factor * scale if factor is not None else None
        lines = _allan_terms(ax, view, tau, dev, factor) if factor is not None else []
        thin_log_minor_ticks(ax, "y", np.asarray(ax.get_ylim(), dtype=np.float64))
        text_box(ax, lines, loc="upper right")
        ax.legend(fontsize=8, loc="lower left")
        ax.set_xlabel(view.label(g, tau_name))
        ax.set_ylabel(view.label(g, sig, units=shown))
        ax.set_title(f"/entry/{g}: {view.title(g)}" if view.title(g) != g else "Allan deviation")
        out.append(
            PlotSpec(
                name=f"allan-{g}",
                title="Allan deviation",
                figure=fig,
                caption=(
                    f"Overlapping Allan deviation of /entry/{g}"
                    + (" with its confidence band" if band is not None else "")
                    + (" and the IEEE 952 noise terms from the results" if lines else "")
                    + (" (stored in °/s, drawn in °/h)" if per_s else "")
                    + "."
                ),
                kind="allan",
                covers=(f"data-{g}",) if view.run.axes.get(g, [])[:1] == [tau_name] else (),
            )
        )
    return out


# --------------------------------------------------------------------------- rate table

_RATE_SIGNALS = ("f_drive_hz", "f_sense_hz")


def _errors_of(view: RunView, g: str, name: str, n: int) -> FloatArray | None:
    stem = name.removesuffix("_hz")
    for cand in (f"{name}_err", f"{name}_error", f"{stem}_err_hz", f"{name}_errors"):
        arr = view.numeric(g, cand)
        if arr is not None and arr.size == n:
            return arr
    return None


@register_plotter(ANY_PROCEDURE)
def rate_plots(view: RunView) -> list[PlotSpec]:
    """Frequency vs input rate with the least-squares scale factor and its residuals."""
    out: list[PlotSpec] = []
    for g in view.run.data:
        rate = view.numeric(g, "rate_dps")
        names = [n for n in _RATE_SIGNALS if view.has(g, n)]
        if rate is None and view.run.procedure == "rate-table" and g == "steps":
            # the rate-table procedure's per-step means: rate, frequency(_sense), *_err
            rate = view.numeric(g, "rate")
            names = [n for n in ("frequency", "frequency_sense") if view.has(g, n)]
        if rate is None or not names or rate.size < 2:
            continue
        series: list[tuple[str, FloatArray, FloatArray | None]] = []
        for n in names:
            y = view.numeric(g, n)
            if y is not None and y.size == rate.size:
                series.append((n, y, _errors_of(view, g, n, y.size)))
        split = view.numeric(g, "split_hz")
        if split is None and g == "steps":
            split = view.numeric(g, "split")
        if split is not None and split.size == rate.size:
            series.append(("split_hz", split, _errors_of(view, g, "split_hz", split.size)))
        elif len(series) == 2:
            (_, yd, ed), (_, ys, es) = series
            e_split = np.hypot(ed, es) if ed is not None and es is not None else None
            series.append(("split (sense − drive)", ys - yd, e_split))
        fig, (a1, a2) = new_figure(2, height_ratios=[3, 1.5], size=(7.5, 5.6))
        lines: list[str] = []
        for k, (n, y, err) in enumerate(series):
            keep = finite(rate, y) if err is None else finite(rate, y, err)
            x, yy = rate[keep], y[keep]
            e = err[keep] if err is not None else None
            if x.size < 2:
                continue
            slope, icpt, slope_err, resid = linear_fit(x, yy, e)
            color = f"C{2 * k}"
            a1.errorbar(x, yy - icpt, yerr=e, fmt="o", ms=4, capsize=2, color=color, label=n)
            xs = np.linspace(float(x.min()), float(x.max()), 50)
            a1.plot(xs, slope * xs, "-", lw=1, color=color)
            a2.errorbar(x, resid, yerr=e, fmt="o", ms=4, capsize=2, color=color)
            lines.append(f"{n}: {format_quantity(slope, 'Hz/(deg/s)', slope_err)}")
            lines.append(
                f"  f(0) = {icpt:.4f} Hz, residual rms {np.sqrt(np.mean(resid**2)):.3g} Hz"
            )
        if not lines:
            continue
        a1.set_ylabel("frequency − f(0) (Hz)")
        a1.legend(fontsize=8, loc="upper left")
        text_box(a1, lines, loc="lower right")
        a2.axhline(0.0, color="k", lw=1)
        a2.set_ylabel("residual (Hz)")
        a2.set_xlabel(view.label(g, "rate_dps"))
        a1.set_title(f"/entry/{g}: frequency vs rate")
        out.append(
            PlotSpec(
                name=f"rate-{g}",
                title="Frequency vs rate",
                figure=fig,
                caption=(
                    f"Mode frequencies (and their split) of /entry/{g} vs the table rate, "
                    "each with a weighted straight-line fit (slope: scale factor, offset "
                    "f(0) removed); residuals of the fits below."
                ),
                kind="rate",
                covers=(f"data-{g}",) if _draws_signal(view, g, [n for n, _, _ in series]) else (),
            )
        )
    return out


def _draws_signal(view: RunView, g: str, drawn: Sequence[str]) -> bool:
    """Whether the rate plot of ``g`` draws its signal against its first axis (the rate)."""
    axes = view.run.axes.get(g, [])
    return view.run.signals.get(g) in drawn and bool(axes) and axes[0] in ("rate", "rate_dps")


# --------------------------------------------------------------------------- thermal


@register_plotter(ANY_PROCEDURE)
def thermal_plots(view: RunView) -> list[PlotSpec]:
    """f0 vs temperature with a straight-line fit (TCF), residuals, and Q vs temperature,
    one figure per die."""
    out: list[PlotSpec] = []
    for g in view.run.data:
        for die, die_view in per_die_views(view, g):
            spec = _thermal_plot(die_view, g, die)
            if spec is not None:
                out.append(spec)
    return out


def _thermal_plot(view: RunView, g: str, die: str) -> PlotSpec | None:
    """The f(T)/Q(T) figure of one die's rows of group ``g`` (None: not a thermal group)."""
    temp = view.numeric(g, "temp_c")
    f0 = view.numeric(g, "f0_hz")
    q = view.numeric(g, "q")
    if temp is None or (f0 is None and q is None) or temp.size < 2:
        return None
    rows = (2 if f0 is not None else 0) + (1 if q is not None else 0)
    ratios: list[float] = ([3.0, 1.3] if f0 is not None else []) + ([2.0] if q is not None else [])
    fig, axes = new_figure(rows, height_ratios=ratios, size=(7.5, 6.0 if rows > 2 else 4.8))
    segs = _monotonic_runs(temp)
    seg_label = _up_down(temp, segs)
    k_ax = 0
    if f0 is not None:
        _thermal_f0_panels(axes[0], axes[1], view, g, (temp, f0), segs, seg_label, die)
        k_ax = 2
    if q is not None:
        labels = seg_label if f0 is None else [None] * len(segs)
        _thermal_q_panel(axes[k_ax], view, g, (temp, q), segs, labels)
    axes[-1].set_xlabel(view.label(g, "temp_c"))
    on = f", {die}" if die else ""
    axes[0].set_title(f"/entry/{g}: resonance vs temperature{on}")
    return PlotSpec(
        name=f"thermal-{g}" + (f"-{die}" if die else ""),
        title=f"Resonance vs temperature{on}",
        figure=fig,
        caption=(
            f"/entry/{g}: "
            + (
                "f0 vs temperature with a straight-line fit (TCF), residuals"
                if f0 is not None
                else ""
            )
            + ("; " if f0 is not None and q is not None else "")
            + ("Q vs temperature" if q is not None else "")
            + (f"; die {die} only (each die has its own fit)" if die else "")
            + "."
        ),
        kind="thermal",
        covers=(f"data-{g}" + (f"-{die}" if die else ""),)
        if view.run.signals.get(g) in ("f0_hz", "q") and "temp_c" in view.run.axes.get(g, [])[:1]
        else (),
    )


def _monotonic_runs(x: FloatArray) -> list[slice]:
    """Split ``x`` at its turning points (heating, then cooling, ...); a turning point belongs
    to both runs."""
    d = np.sign(np.diff(x))
    edges = [0]
    last = 0.0
    for i, s in enumerate(d.tolist()):
        if s == 0 or not math.isfinite(s):
            continue
        if last and s != last:
            edges.append(i)
        last = s
    edges.append(x.size - 1)
    return [slice(a, b + 1) for a, b in itertools.pairwise(edges) if b >= a]


def _up_down(temp: FloatArray, segs: Sequence[slice]) -> list[str]:
    """Legend labels of temperature segments: ``heating``/``cooling`` (numbered if repeated)."""
    labels: list[str] = []
    for sl in segs:
        seg = temp[sl]
        rising = seg.size < 2 or float(seg[-1]) >= float(seg[0])
        labels.append("heating" if rising else "cooling")
    if len(set(labels)) < len(labels):
        labels = [f"{lab} {k + 1}" for k, lab in enumerate(labels)]
    return labels


def _thermal_f0_panels(
    a1: Any,
    a2: Any,
    view: RunView,
    g: str,
    data: tuple[FloatArray, FloatArray],
    segs: Sequence[slice],
    seg_label: Sequence[str],
    die: str = "",
) -> None:
    """f0 vs temperature with its straight-line fit (df/dT, TCF) and the residuals; the run's
    stored TCF of the die beside the line's."""
    temp, f0 = data
    err = _errors_of(view, g, "f0_hz", f0.size)
    keep = finite(temp, f0)
    slope, icpt, slope_err, _ = linear_fit(
        temp[keep], f0[keep], err[keep] if err is not None else None
    )
    for k, sl in enumerate(segs):
        e = err[sl] if err is not None else None
        style = {"yerr": e, "fmt": "o", "ms": 4, "capsize": 2, "color": f"C{k % 10}"}
        a1.errorbar(temp[sl], f0[sl], label=seg_label[k], **style)
        a2.errorbar(temp[sl], f0[sl] - (slope * temp[sl] + icpt), **style)
    ts = np.linspace(float(np.nanmin(temp)), float(np.nanmax(temp)), 50)
    a1.plot(ts, slope * ts + icpt, "-", lw=1, color="k", label="linear fit")
    f_mid = slope * float(np.nanmean(temp[keep])) + icpt
    tcf = slope / f_mid * 1e6
    tcf_err = slope_err / f_mid * 1e6 if math.isfinite(slope_err) else None
    lines = [
        f"df/dT = {format_quantity(slope, 'Hz/°C', slope_err)}",
        f"TCF (this line, at mean T) = {format_quantity(tcf, 'ppm/°C', tcf_err)}",
    ]
    stored = view.run.results.get(f"{die}.tcf_ppm_per_c" if die else "tcf_ppm_per_c")
    if stored is not None and isinstance(stored.value, int | float):
        err_res = view.run.results.get(f"{die}.tcf_err_ppm_per_c" if die else "tcf_err_ppm_per_c")
        err_v = err_res.value if err_res is not None else stored.error
        err_f = float(err_v) if isinstance(err_v, int | float) else None
        lines.append(
            f"stored result TCF (at T_ref) = {format_quantity(stored.value, 'ppm/°C', err_f)}"
        )
    text_box(a1, lines)
    a1.ticklabel_format(axis="y", useOffset=False)
    a1.set_ylabel(view.label(g, "f0_hz"))
    a1.legend(fontsize=8, loc="lower left")
    a2.axhline(0.0, color="k", lw=1)
    a2.set_ylabel("residual (Hz)")


def _thermal_q_panel(
    aq: Any,
    view: RunView,
    g: str,
    data: tuple[FloatArray, FloatArray],
    segs: Sequence[slice],
    labels: Sequence[str | None],
) -> None:
    """Q vs temperature, one line per heating/cooling segment."""
    temp, q = data
    q_err = view.numeric(g, "q_err")
    for k, sl in enumerate(segs):
        e = q_err[sl] if q_err is not None and q_err.size == q.size else None
        aq.errorbar(
            temp[sl], q[sl], yerr=e, fmt="o-", ms=4, capsize=2, color=f"C{k % 10}",
            label=labels[k],
        )  # fmt: skip
    aq.set_ylabel("Q")
