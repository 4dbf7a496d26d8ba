"""The answer first: the key results of a run, with human names and the catalog's values.

The key results of a procedure are its registry ``summary`` keys (``drive.f0_hz`` is stored
as ``drive_f0_hz``; a multi-die run stores ``<die>_<key>``): each is shown as value ±
uncertainty rounded to the uncertainty, in SI-prefixed units, beside the catalog's value for
the die (the thesis's Appendix D record the run file carries in ``/entry/sample``) and its
conditions. The warnings a run file records come with them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from html import escape
from typing import Any

from labgyro.catalog import CatalogError
from labgyro.catalog import device as catalog_device
from labgyro.report._format import format_quantity
from labgyro.report._plots import recognise_procedure
from labgyro.report._view import RunView
from labgyro.run import Result, error_partner

__all__ = ["KeyRow", "human_name", "key_rows", "render_key_section"]

#: Human names of result keys (without the mode / die prefix).
_NAMES = {
    "f0_hz": "resonance frequency f0",
    "q": "quality factor Q",
    "cp_f": "parasitic capacitance Cp",
    "linewidth_hz": "linewidth (FWHM)",
    "pull_in_estimate_v": "pull-in voltage (estimate)",
    "f0_unbiased_hz": "f0 at zero bias",
    "max_vdc_v": "largest DC bias applied",
    "q_sweep": "Q from the sweep",
    "f_drive_hz": "tracked drive frequency",
    "f_sense_hz": "tracked sense frequency",
    "locked": "PLL locked",
    "lock_time_s": "time to lock",
    "pll_bandwidth_hz": "PLL bandwidth",
    "amplitude_v": "drive amplitude (AGC)",
    "scale_factor_hz_per_dps": "scale factor",
    "nonlinearity_ppm_fs": "nonlinearity (of full scale)",
    "nonlinearity_pct_output": "nonlinearity (of output)",
    "asymmetry_ppm": "asymmetry",
    "angular_gain": "angular gain",
    "mismatch_hz": "mode mismatch",
    "tcf_ppm_per_c": "temperature coefficient of frequency (TCF)",
    "temp_c": "temperature",
    "arw_deg_per_sqrt_h": "angle random walk (ARW)",
    "bias_stability_sigma_min_deg_per_h": "bias stability (Allan minimum σ_min)",
    "bias_instability_tau_s": "τ at the Allan minimum",
    "3w_power_dbm": "3ω line power",
    "3w_dbc": "3ω line relative to 1ω",
}

#: Catalog (``/entry/sample``) key of a result key, and the conditions of that value.
_CATALOG = {
    "drive_f0_hz": ("drive_f0_hz", "thesis Table 5.2 / Appendix D, room temperature"),
    "f0_hz": ("drive_f0_hz", "thesis Table 5.2 / Appendix D, drive mode, room temperature"),
    "sense_f0_hz": ("sense_f0_hz", "thesis Table 5.2 / Appendix D, room temperature"),
    "drive_q": ("drive_q_initial", "thesis Table 5.2, as first measured (Q ages)"),
    "q": ("drive_q_initial", "thesis Table 5.2, drive mode, as first measured (Q ages)"),
    "sense_q": ("sense_q_initial", "thesis Table 5.2, as first measured (Q ages)"),
    "drive_cp_f": ("parasitic_capacitance_f", "thesis Appendix D"),
    "cp_f": ("parasitic_capacitance_f", "thesis Appendix D"),
    "pull_in_estimate_v": ("pull_in_v", "thesis Table 5.2, measured pull-in"),
    "arw_deg_per_sqrt_h": (
        "noise.angle_random_walk_max_deg_per_sqrt_h",
        "thesis zero-rate figures, an upper bound (N <= 0.664 B sqrt(tau_BI)); at the catalog "
        "operating point",
    ),
}
#: Result keys whose catalog value is the die's Table 6.4 fit (``ThermalSpec``).
_THERMAL_CATALOG = {"tcf_ppm_per_c"}


def human_name(key: str) -> str:
    """``drive_f0_hz`` -> ``drive mode: resonance frequency f0``; unknown keys de-underscored."""
    for mode in ("drive", "sense"):
        if key.startswith(f"{mode}_") and key[len(mode) + 1 :] in _NAMES:
            return f"{mode} mode: {_NAMES[key[len(mode) + 1 :]]}"
    return _NAMES.get(key, key.replace("_", " "))


@dataclass(frozen=True)
class KeyRow:
    """One key result: its stored name, the die, human name, result and catalog value."""

    name: str
    die: str
    label: str
    result: Result
    catalog: str
    conditions: str


def _sample_of(view: RunView, die: str) -> Mapping[str, Any]:
    """The catalog record of ``die`` in ``/entry/sample`` (a multi-die run keeps one per die
    under ``devices``)."""
    sample = view.run.sample
    per_die = sample.get("devices")
    if isinstance(per_die, Mapping) and isinstance(per_die.get(die), Mapping):
        return per_die[die]
    return sample


def _thermal_catalog(die: str, units: str | None) -> tuple[str, str]:
    try:
        thermal = catalog_device(die).thermal
    except CatalogError:
        return "", ""
    if thermal is None:
        return "", ""
    return format_quantity(thermal.tcf_ppm_per_c, units), (
        f"least-squares line through {thermal.source}"
    )


def _catalog_value(
    view: RunView, short: str, die: str = "", units: str | None = None
) -> tuple[str, str]:
    """The catalog's value of result ``short`` for ``die`` (formatted in the result's
    ``units``) and its conditions; ``("", "")`` when the catalog has none."""
    if short in _THERMAL_CATALOG and die:
        return _thermal_catalog(die, units)
    entry = _CATALOG.get(short)
    if entry is None:
        return "", ""
    value: Any = _sample_of(view, die or view.device)
    for part in entry[0].split("."):
        value = value.get(part) if isinstance(value, Mapping) else None
    if not isinstance(value, int | float) or isinstance(value, bool):
        return "", ""
    suffix = entry[0].rsplit("_", 1)[-1]
    known = {"f": "F", "hz": "Hz", "v": "V"}
    shown = known.get(suffix, None if units in (None, "", "1") else units)
    return format_quantity(float(value), shown), entry[1]


def key_rows(view: RunView) -> list[KeyRow]:
    """The key results of the run, in the registry's order, per die for multi-die runs."""
    spec = recognise_procedure(view.run.procedure)
    keys = [k.replace(".", "_") for k in (spec.summary if spec else {})]
    results = view.run.results
    devices = _devices(view)
    rows: list[KeyRow] = []
    for short in keys:
        if short in results:
            res = results[short]
            cat, cond = _catalog_value(view, short, view.device, res.units)
            rows.append(KeyRow(short, view.device, human_name(short), res, cat, cond))
        for die in devices:
            for name in (f"{die}.{short}", f"{die}_{short}", f"{die.replace('-', '_')}_{short}"):
                if name in results:
                    cat, cond = _catalog_value(view, short, die, results[name].units)
                    rows.append(KeyRow(name, die, human_name(short), results[name], cat, cond))
                    break
    return [_with_error(r, results) for r in rows]


def _with_error(row: KeyRow, results: Mapping[str, Result]) -> KeyRow:
    """The row with the error of its result taken from a separate ``*_err_*`` result."""
    res = row.result
    if res.error is not None:
        return row
    partner = error_partner(row.name, results)
    err = results[partner].value if partner else None
    if not isinstance(err, int | float) or isinstance(err, bool) or not math.isfinite(err):
        return row
    return dataclasses.replace(row, result=Result(res.value, res.units, float(err)))


def _devices(view: RunView) -> list[str]:
    value = view.run.settings.get("devices")
    if isinstance(value, list) and len(value) > 1:
        return [str(v) for v in value]
    return []


def render_key_section(view: RunView, warnings: list[str]) -> str:
    """The first section of the page: key results (value ± uncertainty, catalog value and its
    conditions) and the run's warnings."""
    rows = key_rows(view)
    multi = len({r.die for r in rows}) > 1
    head = (
        "<thead><tr>" + ("<th>die</th>" if multi else "") + "<th>quantity</th><th>measured"
        "</th><th>catalog</th><th>conditions of the catalog value</th></tr></thead>"
    )
    body = []
    for r in rows:
        res = r.result
        data = f" data-value='{escape(repr(res.value), quote=True)}'"
        if res.error is not None:
            data += f" data-error='{escape(repr(res.error), quote=True)}'"
        body.append(
            f"<tr id='key-{escape(r.name, quote=True)}'>"
            + (f"<td>{escape(r.die)}</td>" if multi else "")
            + f"<th scope='row'>{escape(r.label)}</th>"
            f"<td class='num'{data}>{escape(format_quantity(res.value, res.units, res.error))}</td>"
            f"<td class='num'>{escape(r.catalog or '-')}</td>"
            f"<td class='muted'>{escape(r.conditions)}</td></tr>"
        )
    parts = ["<section id='key-results'><h2>Key results</h2>"]
    if body:
        parts.append(f"<table class='key'>{head}<tbody>{''.join(body)}</tbody></table>")
        parts.append(
            "<p class='muted'>Value ± one-sigma uncertainty, rounded to the uncertainty. "
            "All results, the run's settings and the instrument snapshot are under "
            "Details.</p>"
        )
    else:
        parts.append("<p class='muted'>No key result in this file (see Details).</p>")
    if warnings:
        items = "".join(f"<li class='warn'>{escape(w)}</li>" for w in warnings)
        parts.append(f"<h3>Warnings</h3><ul id='warnings' class='notes'>{items}</ul>")
    parts.append("</section>")
    return "".join(parts)
