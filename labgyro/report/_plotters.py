"""The specific plots of the procedures, registered on their names.

=================  ==================================================================
procedure          plot
=================  ==================================================================
sweep              resonance: |Z| and phase with the fitted complex Lorentzian, residuals
ringdown, track    the same for the locating sweep (group ``sweep``)
three-omega        3ω spectrum per mode, both drive levels, fits and residuals
softening          resonance vs DC bias with the softening law and the pull-in estimate
ringdown           decay envelopes (log scale) with the fitted exponentials, residuals
track              tracked frequency vs time, unlocked spans shaded, detector amplitude
=================  ==================================================================

Fits shown on the plots are the run's own fits, drawn from the model parameters it stored
with its results (``model_<group>_*`` of a resonance sweep, ``<mode>_model_3w[_low]_*`` of a 3ω
sweep, ``model_ringdown<k>_*`` of a decay):
no refit, no SciPy. A file written before those were stored (or whose stored fit does not
match the group's points) is refitted from its raw data with the analysis the run used
(:func:`labgyro.analysis.fit_resonance`, :func:`labgyro.analysis.fit_ringdown`). The boxes
quote the results stored by the run. The plots recognised by their content for any
procedure (Allan deviation, frequency vs rate, vs temperature) are in
:mod:`labgyro.report._plotters_content`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from labgyro.analysis import ResonanceFit, RingdownFit, fit_resonance, fit_ringdown
from labgyro.report._format import format_quantity
from labgyro.report._plots import (
    PlotSpec,
    envelope,
    finite,
    new_figure,
    register_plotter,
    segments,
    set_log_scale,
    si_scale,
    text_box,
    thin_log_minor_ticks,
)
from labgyro.report._view import FloatArray, RunView

__all__ = [
    "locating_sweep_plots",
    "resonance_plot",
    "ringdown_plot",
    "softening_plot",
    "sweep_plots",
    "three_omega_plots",
    "track_plot",
]


def _stored(view: RunView, key: str, label: str) -> str | None:
    res = view.run.results.get(key)
    if res is None:
        return None
    return f"{label} = {format_quantity(res.value, res.units, res.error)}"


def _covers(view: RunView, group: str, signals: tuple[str, ...], axis: str) -> tuple[str, ...]:
    """``("data-<group>",)`` when the group's signal is one of ``signals`` (drawn in full by
    the calling plot) against first axis ``axis``: its generic plot would draw it again."""
    axes = view.run.axes.get(group, [])
    if view.run.signals.get(group) in signals and axes[:1] == [axis]:
        return (f"data-{group}",)
    return ()


def _complex(view: RunView, group: str, axis: str) -> tuple[FloatArray, np.ndarray] | None:
    f = view.numeric(group, axis)
    x = view.numeric(group, "x")
    y = view.numeric(group, "y")
    if f is None or x is None or y is None:
        return None
    keep = finite(f, x, y)
    return f[keep], x[keep] + 1j * y[keep]


def _complex_result(results: Any, key_re: str, key_im: str) -> complex:
    return complex(float(results[key_re].value), float(results[key_im].value))


def stored_resonance_fit(view: RunView, prefix: str, n_points: int) -> ResonanceFit | None:
    """The resonance fit the run stored as results ``<prefix>*`` (``model_sweep_``), or None
    when the file has none or it was not fitted to ``n_points`` points (then the caller
    refits). Its covariance is not stored (NaN): the errors of f0 and Q are."""
    r, p = view.run.results, prefix
    try:
        if int(r[f"{p}n_points"].value) != n_points:
            return None
        f0, q = r[f"{p}f0_hz"], r[f"{p}q"]
        return ResonanceFit(
            f0_hz=float(f0.value),
            f0_err_hz=float(f0.error if f0.error is not None else math.nan),
            q=float(q.value),
            q_err=float(q.error if q.error is not None else math.nan),
            amplitude=_complex_result(r, f"{p}amplitude_re_v", f"{p}amplitude_im_v"),
            background=_complex_result(r, f"{p}background_re_v", f"{p}background_im_v"),
            background_slope_per_hz=_complex_result(
                r, f"{p}background_slope_re_v_per_hz", f"{p}background_slope_im_v_per_hz"
            ),
            f_ref_hz=float(r[f"{p}f_ref_hz"].value),
            residual_rms=float(r[f"{p}residual_rms_v"].value),
            n_points=n_points,
            covariance=np.full((8, 8), math.nan),
        )
    except KeyError:
        return None


def stored_ringdown_fit(
    view: RunView, repeat: int, f_ref_hz: float
) -> tuple[RingdownFit, float] | None:
    """The decay fit the run stored for ``repeat`` (1-based; results ``model_ringdown<k>_*``,
    relative to ``f_ref_hz``) and the time its fit starts (s), or None when the file has
    none (the caller refits)."""
    r, p = view.run.results, f"model_ringdown{repeat}_"
    try:
        tau, df = r[f"{p}tau_s"], r[f"{p}freq_offset_hz"]
        fit = RingdownFit(
            tau_s=float(tau.value),
            tau_err_s=float(tau.error if tau.error is not None else math.nan),
            freq_offset_hz=float(df.value),
            freq_offset_err_hz=float(df.error if df.error is not None else math.nan),
            f_ref_hz=f_ref_hz,
            amplitude=_complex_result(r, f"{p}amplitude_re_v", f"{p}amplitude_im_v"),
            offset=_complex_result(r, f"{p}offset_re_v", f"{p}offset_im_v"),
            residual_rms=math.nan,
            n_points=0,
        )
        return fit, float(r[f"{p}t0_s"].value)
    except KeyError:
        return None


# --------------------------------------------------------------------------- resonance


def resonance_plot(
    view: RunView,
    group: str = "sweep",
    *,
    f0_key: str = "f0_hz",
    q_key: str = "q",
    name: str | None = None,
    title: str = "Resonance sweep and fit",
) -> PlotSpec | None:
    """|Z| and phase of the sweep in NXdata ``group`` with its refitted Lorentzian, residuals.

    Needs fields ``frequency``, ``x``, ``y`` (>= 10 points); returns None otherwise.
    """
    got = _complex(view, group, "frequency")
    if got is None or got[0].size < 10:
        return None
    order = np.argsort(got[0], kind="stable")
    f, z = got[0][order], got[1][order]
    fit = stored_resonance_fit(view, f"model_{group}_", f.size) or fit_resonance(f, z)
    dense = np.linspace(float(f[0]), float(f[-1]), 1200)
    model = fit.model(dense)
    df, ddense = f - fit.f0_hz, dense - fit.f0_hz

    fig, (a1, a2, a3) = new_figure(3, height_ratios=[3, 1.6, 1.4], size=(7.5, 6.8))
    sc, u = si_scale(np.abs(z), "V")
    a1.plot(df, np.abs(z) * sc, "o", ms=2.5, color="C0", label="measured |X + jY|")
    a1.plot(ddense, np.abs(model) * sc, "-", lw=1.5, color="C3", label="fit: Lorentzian + bkg")
    a1.axvline(0.0, color="0.5", lw=0.8, ls=":")
    a1.set_ylabel(f"demodulator |Z| ({u})")
    a1.legend(fontsize=8, loc="upper left")
    ph = np.degrees(np.unwrap(np.angle(z)))
    ph_model = np.degrees(np.unwrap(np.angle(model)))
    ph_model += 360.0 * round((ph[0] - ph_model[0]) / 360.0)
    a2.plot(df, ph, "o", ms=2.5, color="C0")
    a2.plot(ddense, ph_model, "-", lw=1.5, color="C3")
    a2.set_ylabel("phase (deg)")
    r = fit.residuals(f, z)
    rs, ru = si_scale(np.concatenate([r.real, r.imag]), "V")
    a3.plot(df, r.real * rs, ".", ms=3, color="C0", label="X − fit")
    a3.plot(df, r.imag * rs, ".", ms=3, color="C2", label="Y − fit")
    a3.axhline(0.0, color="C3", lw=1)
    a3.set_ylabel(f"residual ({ru})")
    a3.set_xlabel(f"frequency − f0 (Hz), f0 = {fit.f0_hz:.4f} Hz")
    a3.legend(fontsize=8, loc="upper right", ncol=2)
    text_box(
        a1,
        [
            f"f0 = {format_quantity(fit.f0_hz, 'Hz', fit.f0_err_hz)}",
            f"Q = {format_quantity(fit.q, '1', fit.q_err)}",
            f"linewidth = {format_quantity(fit.linewidth_hz, 'Hz')}",
            f"residual rms = {format_quantity(fit.residual_rms, 'V')}",
        ],
    )
    a1.set_title(f"/entry/{group}: {view.title(group)}")
    stored = [s for s in (_stored(view, f0_key, "f0"), _stored(view, q_key, "Q")) if s]
    caption = (
        f"Complex Lorentzian with a linear complex background refitted to X + jY of "
        f"/entry/{group} ({f.size} points); residuals per quadrature below."
    )
    if stored:
        caption += " Stored results: " + ", ".join(stored) + "."
    return PlotSpec(
        name=name or f"resonance-{group}",
        title=title,
        figure=fig,
        caption=caption,
        kind="resonance",
        covers=_covers(view, group, ("r", "phase"), "frequency"),
    )


@register_plotter("sweep")
def sweep_plots(view: RunView) -> list[PlotSpec]:
    """The fine sweep of a ``sweep`` run with its fit."""
    spec = resonance_plot(view, "sweep", f0_key="f0_hz", q_key="q")
    return [spec] if spec else []


@register_plotter("ringdown", "track")
def locating_sweep_plots(view: RunView) -> list[PlotSpec]:
    """The sweep(s) that located the mode(s) before a ring-down or a PLL track."""
    out: list[PlotSpec] = []
    for group, f0_key, title in (
        ("sweep", "f0_sweep_hz", "Locating sweep and fit"),
        ("sweep_sense", "f0_sweep_sense_hz", "Locating sweep and fit, sense mode"),
    ):
        spec = resonance_plot(view, group, f0_key=f0_key, q_key="q_sweep", title=title)
        if spec is not None:
            out.append(spec)
    return out


# --------------------------------------------------------------------------- three-omega


@register_plotter("three-omega")
def three_omega_plots(view: RunView) -> list[PlotSpec]:
    """Per mode: the 3ω response at both drive levels with the fits, magnitude residuals."""
    out: list[PlotSpec] = []
    for mode in ("drive", "sense"):
        levels = [
            (group, label, vpp)
            for group, label, vpp in (
                (f"{mode}_3w_low", "low drive", f"{mode}_drive_low_vpp"),
                (f"{mode}_3w", "high drive", f"{mode}_drive_vpp"),
            )
            if view.has(group, "frequency", "x", "y")
        ]
        if not levels:
            continue
        f0_ref = view.result(f"{mode}_f0_hz")
        fig, (a1, a2) = new_figure(2, height_ratios=[3, 1.4], size=(7.5, 5.6))
        lines: list[str] = []
        scale: tuple[float, str] | None = None
        drawn = 0
        for k, (group, label, vpp_key) in enumerate(levels):
            got = _complex(view, group, "frequency")
            if got is None or got[0].size < 10:
                continue
            order = np.argsort(got[0], kind="stable")
            f, z = got[0][order], got[1][order]
            kept = stored_resonance_fit(view, f"{mode}_model_{group[len(mode) + 1 :]}_", f.size)
            fit = kept or fit_resonance(f, z)
            ref = f0_ref if f0_ref is not None else fit.f0_hz
            if scale is None:
                scale = si_scale(np.abs(z), "V")
            sc, _u = scale
            vpp = view.result(vpp_key)
            tag = f"{label} ({vpp:.3g} Vpp)" if vpp is not None else label
            color = f"C{2 * k}"
            dense = np.linspace(float(f[0]), float(f[-1]), 1200)
            a1.plot(f - ref, np.abs(z) * sc, "o", ms=2.5, color=color, label=f"3ω, {tag}")
            a1.plot(dense - ref, np.abs(fit.model(dense)) * sc, "-", lw=1.3, color="C3")
            resid = np.abs(z) - np.abs(fit.model(f))
            a2.plot(f - ref, resid * sc, ".", ms=3, color=color)
            lines.append(
                f"{label}: f0 = {format_quantity(fit.f0_hz, 'Hz', fit.f0_err_hz)}, "
                f"Q = {format_quantity(fit.q, '1', fit.q_err)}"
            )
            drawn += 1
        if not drawn or scale is None:
            continue
        stored = [
            s
            for s in (
                _stored(view, f"{mode}_f0_hz", "f0 (zero drive)"),
                _stored(view, f"{mode}_q", "Q"),
                _stored(view, f"{mode}_cp_f", "Cp"),
            )
            if s
        ]
        a1.set_ylabel(f"3rd-harmonic current signal |Z| ({scale[1]})")
        a1.legend(fontsize=8, loc="upper left")
        a2.axhline(0.0, color="C3", lw=1)
        a2.set_ylabel(f"|Z| − fit ({scale[1]})")
        ref_txt = f"{f0_ref:.4f} Hz" if f0_ref is not None else "the fitted f0"
        a2.set_xlabel(f"mechanical frequency − {ref_txt} (Hz)")
        text_box(a1, [*lines, *stored])
        a1.set_title(f"3ω spectrum, {mode} mode")
        out.append(
            PlotSpec(
                name=f"three-omega-{mode}",
                title=f"3ω spectrum, {mode} mode",
                figure=fig,
                caption=(
                    f"Single-port 3ω response of the {mode} mode (drive at f/2, current at "
                    "3× the drive frequency) at both drive levels, each with its refitted "
                    "complex Lorentzian; the shift between them is the electrostatic "
                    "softening the run extrapolated to zero drive."
                ),
                kind="three-omega",
                covers=tuple(
                    c for group, _, _ in levels for c in _covers(view, group, ("r",), "frequency")
                ),
            )
        )
    return out


# --------------------------------------------------------------------------- softening


@register_plotter("softening")
def softening_plot(view: RunView) -> list[PlotSpec]:
    """Resonance vs DC bias with the fitted softening law, residuals and Q."""
    g = "softening"
    v, f = view.numeric(g, "vdc"), view.numeric(g, "f0")
    if v is None or f is None or v.size == 0:
        return []
    err = view.numeric(g, "f0_err")
    model = view.numeric(g, "f_model")
    q = view.numeric(g, "q")
    rows = 2 + (model is not None)
    ratios = [3.0, 1.3, 1.3][:rows] if model is not None else [3.0, 1.3]
    fig, axes = new_figure(rows, height_ratios=ratios, size=(7.5, 6.5))
    a1 = axes[0]
    a1.errorbar(v, f, yerr=err, fmt="o", ms=4, capsize=2, color="C0", label="resonance per step")
    pull = view.result("pull_in_estimate_v")
    f0u = view.result("f0_unbiased_hz")
    from procedures import softened_frequency_hz  # the softening protocol's law, on use

    law = softened_frequency_hz
    if pull is not None and f0u is not None and pull > 0:
        vac_list = view.run.settings.get("vac_list_pk_v")
        vac = np.zeros_like(v)
        if isinstance(vac_list, list) and len(vac_list) >= v.size:
            vac = np.asarray(vac_list[: v.size], dtype=np.float64)
        vd = np.linspace(0.0, 0.999 * pull, 500)
        vac_d = np.interp(vd, v, vac) if v.size > 1 else np.full_like(vd, float(vac[0]))
        a1.plot(
            vd,
            law(np.sqrt(vd**2 + 0.5 * vac_d**2), f0u, pull),
            "-",
            lw=1.5,
            color="C3",
            label="softening law (fit)",
        )
        a1.axvline(pull, ls="--", color="C3", lw=1, label="pull-in estimate")
    elif model is not None:
        a1.plot(v, model, "-", lw=1.5, color="C3", label="softening law (fit)")
    a1.ticklabel_format(axis="y", useOffset=False)
    a1.set_ylabel(view.label(g, "f0"))
    a1.legend(fontsize=8, loc="lower left")
    lines = [
        s
        for s in (
            _stored(view, "pull_in_estimate_v", "pull-in"),
            _stored(view, "f0_unbiased_hz", "f0 (0 V)"),
            _stored(view, "max_vdc_v", "largest bias"),
        )
        if s
    ]
    text_box(a1, lines)
    a1.set_title("Electrostatic spring softening")
    k = 1
    if model is not None:
        axes[k].errorbar(v, f - model, yerr=err, fmt="o", ms=4, capsize=2, color="C0")
        axes[k].axhline(0.0, color="C3", lw=1)
        axes[k].set_ylabel("f0 − law (Hz)")
        k += 1
    if q is not None:
        axes[k].plot(v, q, "o-", ms=4, color="C2")
        axes[k].set_ylabel("Q")
    axes[-1].set_xlabel(view.label(g, "vdc"))
    return [
        PlotSpec(
            name="softening",
            title="Softening curve",
            figure=fig,
            caption=(
                "Resonance frequency fitted at each DC bias (error bars 1σ) with the "
                "parallel-plate softening law fitted by the run, extrapolated to the "
                "pull-in estimate; residuals and Q per step below."
            ),
            kind="softening",
            covers=_covers(view, g, ("f0",), "vdc"),
        )
    ]


# --------------------------------------------------------------------------- ringdown


@register_plotter("ringdown")
def ringdown_plot(view: RunView) -> list[PlotSpec]:
    """Decay envelopes of every repeat with the refitted exponentials, residuals."""
    g = "ringdown"
    got = _complex(view, g, "time")
    if got is None or got[0].size < 20:
        return []
    t, z = got
    f_ref = view.result("f_ref_hz") or view.result("f0_sweep_hz") or 0.0
    fit_start = view.result("fit_start_s") or 0.0
    tc = view.result("filter_tc_s") or 0.0
    segs, _ = segments(t)
    fig, (a1, a2) = new_figure(2, height_ratios=[3, 1.4], size=(7.5, 5.6))
    sc, u = si_scale(np.abs(z), "V")
    fits: list[str] = []
    for k, sl in enumerate(segs):
        tt, zz = t[sl], z[sl]
        color = f"C{k % 10}"
        a1.plot(tt, np.abs(zz) * sc, ".", ms=1.5, alpha=0.45, color=color, label=f"repeat {k + 1}")
        if tt.size < 20:
            continue
        dt = float(np.median(np.diff(tt)))
        step = max(1, round(2.0 * tc / dt)) if tc > 0 and dt > 0 else 1
        sel = np.flatnonzero(tt >= fit_start)[::step]
        if sel.size < 20:
            continue
        kept = stored_ringdown_fit(view, k + 1, f_ref)
        fit, t0 = kept or (fit_ringdown(tt[sel], zz[sel], f_ref), float(tt[sel[0]]))
        win = tt >= t0
        rate = -1.0 / fit.tau_s + 2j * math.pi * fit.freq_offset_hz
        model = fit.amplitude * np.exp(rate * (tt[win] - t0)) + fit.offset
        a1.plot(tt[win], np.abs(model) * sc, "-", lw=1.2, color="k")
        a2.plot(tt[win], (np.abs(zz[win]) - np.abs(model)) * sc, ".", ms=1.5, color=color)
        fits.append(f"repeat {k + 1}: Q = {format_quantity(fit.q, '1', fit.q_err)}")
    set_log_scale(a1, "y")
    thin_log_minor_ticks(a1, "y", np.abs(z) * sc)  # as every log axis of the report
    if fit_start > 0:
        for ax in (a1, a2):
            ax.axvline(fit_start, ls=":", color="0.4", lw=1)
    a1.set_ylabel(f"demodulator |Z| ({u})")
    a1.legend(fontsize=8, loc="lower left", markerscale=4)
    stored = [
        s
        for s in (
            _stored(view, "q", "Q"),
            _stored(view, "tau_s", "τ"),
            _stored(view, "f0_hz", "f0"),
            _stored(view, "q_sweep", "Q (sweep)"),
        )
        if s
    ]
    text_box(a1, [*stored, *fits])
    a2.axhline(0.0, color="k", lw=1)
    a2.set_ylabel(f"|Z| − fit ({u})")
    a2.set_xlabel(view.label(g, "time"))
    a1.set_title("Ring-down")
    return [
        PlotSpec(
            name="ringdown",
            title="Ring-down decay and fit",
            figure=fig,
            caption=(
                "Envelope of the free decay after the drive was switched off, every repeat, "
                "with the complex exponential refitted from the fit start (dotted line) on; "
                "the black lines are the fits. Q = π f0 τ."
            ),
            kind="ringdown",
            covers=_covers(view, g, ("r",), "time"),
        )
    ]


# --------------------------------------------------------------------------- track


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index pairs of the True runs of ``mask``."""
    m = np.concatenate([[False], mask.astype(bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


@register_plotter("track")
def track_plot(view: RunView) -> list[PlotSpec]:
    """Tracked frequency vs time (deviation from its mean), unlocked spans, amplitude.

    A dual track (fields ``frequency_sense``, ``amplitude_sense``, ``locked_sense``) shows
    both modes.
    """
    g = "track"
    t = view.numeric(g, "time")
    if t is None or t.size == 0:
        return []
    channels = [
        (sfx, mode)
        for sfx, mode in (("", "drive"), ("_sense", "sense"))
        if (f := view.numeric(g, "frequency" + sfx)) is not None and f.size == t.size
    ]
    if not channels:
        return []
    amps = [(mode, view.numeric(g, "amplitude" + sfx)) for sfx, mode in channels]
    amps = [(mode, a if a is not None and a.size == t.size else None) for mode, a in amps]
    has_amp = any(a is not None for _, a in amps)
    fig, axes = new_figure(
        2 if has_amp else 1, height_ratios=[3, 1.3] if has_amp else None, size=(7.5, 5.0)
    )
    a1 = axes[0]
    unlocked_labelled = False
    for k, (sfx, mode) in enumerate(channels):
        f = np.asarray(view.numeric(g, "frequency" + sfx), dtype=np.float64)
        keep = finite(t, f)
        mean = float(np.mean(f[keep])) if keep.any() else 0.0
        std = float(np.std(f[keep])) if keep.any() else 0.0
        color = f"C{2 * k}"
        a1.plot(
            *envelope(t, f - mean),
            "-",
            lw=0.7,
            color=color,
            label=f"{mode}: mean {mean:.4f} Hz, std {std:.3g} Hz",
        )
        a1.axhspan(-std, std, color=color, alpha=0.1)
        locked = view.numeric(g, "locked" + sfx)
        if locked is not None and locked.size == t.size:
            for a, b in _runs(locked == 0):
                a1.axvspan(
                    float(t[a]),
                    float(t[min(b, t.size - 1)]),
                    color="C3",
                    alpha=0.2,
                    label=None if unlocked_labelled else "PLL unlocked",
                )
                unlocked_labelled = True
    a1.set_ylabel("frequency − its mean (Hz)")
    a1.legend(fontsize=8, loc="lower left")
    keys = [
        ("f_drive_hz", "f drive"),
        ("f_sense_hz", "f sense"),
        ("split_hz", "split"),
        ("pll_bandwidth_hz", "PLL bandwidth"),
        ("locked", "locked"),
        ("unlocked_s", "unlocked"),
    ]
    text_box(a1, [s for s in (_stored(view, key, label) for key, label in keys) if s])
    if has_amp:
        _amplitude_panel(axes[1], t, amps)
    axes[-1].set_xlabel(view.label(g, "time"))
    a1.set_title("PLL-tracked frequency")
    modes = " and ".join(mode for _, mode in channels)
    read_note = view.read_note(g)
    return [
        PlotSpec(
            name="track",
            title="Tracked frequency vs time",
            figure=fig,
            caption=(
                f"Frequency of the PLL oscillator locked on the {modes} mode"
                f"{'s' if len(channels) > 1 else ''}, {view.rows(g)} samples, as deviation "
                "from its mean (band: ±1 std; a long record is drawn as its min/max "
                "envelope); red spans: PLL unlocked. Detector amplitude below."
                + (
                    f" The record was {read_note}; mean and std are of the samples read."
                    if read_note
                    else ""
                )
            ),
            kind="track",
            covers=_covers(view, g, ("frequency",), "time"),
        )
    ]


def _amplitude_panel(ax: Any, t: FloatArray, amps: list[tuple[str, FloatArray | None]]) -> None:
    """The detector amplitude of each tracked mode, with an SI prefix."""
    shown = [(k, mode, amp) for k, (mode, amp) in enumerate(amps) if amp is not None]
    for k, mode, amp in shown:
        sc, u = si_scale(amp, "V")
        ax.plot(*envelope(t, amp * sc), "-", lw=0.7, color=f"C{2 * k + 1}", label=f"{mode} ({u})")
    if len(shown) == 1:
        ax.set_ylabel(f"amplitude ({si_scale(shown[0][2], 'V')[1]})")
    else:
        ax.set_ylabel("amplitude")
        ax.legend(fontsize=8, loc="lower left")
