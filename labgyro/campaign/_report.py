"""The campaign report: one self-contained HTML page from the campaign table.

Sections: the campaign and its tolerances; distributions (histograms of the drawn deviations
with the nominal and the tolerance band, of the die quantities with the catalog value and the
yield limits); correlations (mismatch against the width error, drive frequency against the
thickness error, pull-in against the gap error, and the Pearson matrix); the yield against a
spec file; sensitivities (a least-squares fit of each quantity on the drawn deviations, with
standard errors, beside the design model's derivatives); and the worst dies, linked to their
run files. Plots are matplotlib PNGs embedded as data URIs (no external resources).

A yield spec is YAML, loaded with :func:`yaml.safe_load`::

    limits:
      param.mismatch_hz: {abs_max: 10}          # |value| <= 10
      three-omega.drive.q: {min: 1500}
      zero-rate.bias_instability_deg_per_h: {max: 50}

Every key is a table column; a die passes when it completed and every limit holds (a die
without the value fails that limit, and the report says so).
"""

from __future__ import annotations

import base64
import html
import io
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["SENSITIVITY_PAIRS", "YieldSpec", "campaign_report", "fit_sensitivities"]

_DEVIATIONS = ("d_beam_width_m", "d_thickness_m", "d_gap_m", "d_youngs_modulus_rel")
#: Model quantity → the measured column that estimates it (when the step ran).
_MEASURED = {
    "f_drive_hz": "three-omega.drive.f0_hz",
    "f_sense_hz": "three-omega.sense.f0_hz",
    "mismatch_hz": "measured.mismatch_hz",
    "pull_in_v": "softening.pull_in_estimate_v",
}
#: The sensitivities the report states: (quantity, deviation).
SENSITIVITY_PAIRS = (
    ("f_drive_hz", "beam_width_m"),
    ("f_drive_hz", "thickness_m"),
    ("f_sense_hz", "beam_width_m"),
    ("f_sense_hz", "thickness_m"),
    ("mismatch_hz", "beam_width_m"),
    ("pull_in_v", "gap_m"),
    ("pull_in_v", "thickness_m"),
)
_OPS = {"min", "max", "abs_max"}


@dataclass(frozen=True)
class YieldSpec:
    """Limits per table column: ``{column: {"min"|"max"|"abs_max": value}}``."""

    limits: Mapping[str, Mapping[str, float]]
    source: str = "<spec>"

    @classmethod
    def from_yaml(cls, path: str | Path) -> YieldSpec:
        """Load and validate a yield spec (ValueError naming the file and the key)."""
        import yaml

        p = Path(path)
        try:
            data = yaml.safe_load(p.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ValueError(f"{p}: yield spec not found") from None
        except yaml.YAMLError as exc:
            raise ValueError(f"{p}: not valid YAML ({exc})") from None
        if not isinstance(data, Mapping) or not isinstance(data.get("limits"), Mapping):
            raise ValueError(f"{p}: a yield spec is a mapping with 'limits: {{column: {{...}}}}'")
        limits: dict[str, dict[str, float]] = {}
        for col, lim in data["limits"].items():
            if not isinstance(lim, Mapping) or not lim or set(lim) - _OPS:
                raise ValueError(f"{p}: limits.{col} must map some of {sorted(_OPS)} to numbers")
            for op, v in lim.items():
                if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                    raise ValueError(f"{p}: limits.{col}.{op} must be a finite number")
            limits[str(col)] = {str(k): float(v) for k, v in lim.items()}
        return cls(limits, source=str(p))

    def evaluate(self, df: Any) -> tuple[np.ndarray, dict[str, dict[str, Any]]]:
        """Pass/fail per die, and per limit the dies passing and the dies without a value."""
        ok = np.array(df["status"] == "completed", dtype=bool)
        per: dict[str, dict[str, Any]] = {}
        for col, lim in self.limits.items():
            vals = np.asarray(df[col], dtype=float) if col in df else np.full(len(df), np.nan)
            good = np.isfinite(vals)
            for op, v in lim.items():
                with np.errstate(invalid="ignore"):
                    test = {"min": vals >= v, "max": vals <= v, "abs_max": np.abs(vals) <= v}
                good &= test[op]
            per[col] = {
                "limits": dict(lim),
                "pass": int(good.sum()),
                "missing": int((~np.isfinite(vals)).sum()),
            }
            ok &= good
        return ok, per


def _png(fig: Any) -> str:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80, bbox_inches="tight")
    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _col(df: Any, name: str) -> np.ndarray:
    return np.asarray(df[name], dtype=float) if name in df else np.full(len(df), np.nan)


def _histograms(df: Any, cfg: Mapping[str, Any], nominal: Mapping[str, float], spec: Any) -> str:
    """Histograms of the deviations (nominal 0, ±clip·σ band) and of the die quantities."""
    import matplotlib.pyplot as plt

    sig, clip = cfg["tolerances"].get("tolerances", {}), cfg["tolerances"].get("clip_sigma", 3)
    names = [*(f"param.{d}" for d in _DEVIATIONS), *(f"param.{q}" for q in _MEASURED)]
    names += [c for c in _MEASURED.values() if c in df]
    fig, axes = plt.subplots(math.ceil(len(names) / 4), 4, figsize=(14, 2.6 * len(names) / 4 + 1))
    for ax, name in zip(np.ravel(axes), names, strict=False):
        v = _col(df, name)
        v = v[np.isfinite(v)]
        ax.hist(v, bins=max(5, min(40, len(v) // 3 or 1)), color="#4a7ab0")
        key = name.removeprefix("param.")
        if key.startswith("d_"):
            s = float(sig.get(key[2:], 0.0))
            ax.axvline(0.0, color="k", label="nominal")
            for x in (-clip * s, clip * s):
                ax.axvline(x, color="r", ls="--", label="tolerance")
        else:
            q = next((k for k, c in _MEASURED.items() if c == name), key)
            if q in nominal:
                ax.axvline(nominal[q], color="k", label="catalog")
        if spec is not None and name in spec.limits:
            for op, x in spec.limits[name].items():
                for lim in (-x, x) if op == "abs_max" else (x,):
                    ax.axvline(lim, color="g", ls=":", label="spec")
        ax.set_title(name, fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in np.ravel(axes)[len(names) :]:
        ax.axis("off")
    return f'<img src="{_png(fig)}" alt="distributions">'


def _correlations(df: Any) -> str:
    """Scatter plots of the main pairs and the Pearson matrix."""
    import matplotlib.pyplot as plt

    pairs = [
        ("param.d_beam_width_m", "param.mismatch_hz"),
        ("param.d_thickness_m", "param.f_drive_hz"),
        ("param.d_gap_m", "param.pull_in_v"),
    ]
    pairs += [
        (f"param.{d}", c)
        for d, c in (
            ("d_beam_width_m", "measured.mismatch_hz"),
            ("d_gap_m", "softening.pull_in_estimate_v"),
        )
        if c in df
    ]
    fig, axes = plt.subplots(1, len(pairs), figsize=(3.4 * len(pairs), 3))
    for ax, (x, y) in zip(np.atleast_1d(axes), pairs, strict=False):
        ax.plot(_col(df, x), _col(df, y), ".", ms=4)
        ax.set_xlabel(x, fontsize=8)
        ax.set_ylabel(y, fontsize=8)
        ax.tick_params(labelsize=7)
    rows = [f"param.{d}" for d in _DEVIATIONS]
    cols = [f"param.{q}" for q in _MEASURED] + [c for c in _MEASURED.values() if c in df]
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
    body = ""
    for r in rows:
        cells = ""
        for c in cols:
            a, b = _col(df, r), _col(df, c)
            m = np.isfinite(a) & np.isfinite(b)
            ok = m.sum() > 2 and np.std(a[m]) > 0 and np.std(b[m]) > 0
            cells += f"<td>{np.corrcoef(a[m], b[m])[0, 1]:+.2f}</td>" if ok else "<td>–</td>"
        body += f"<tr><th>{html.escape(r)}</th>{cells}</tr>"
    return (
        f'<img src="{_png(fig)}" alt="correlations"><h3>Pearson correlation</h3>'
        f"<table><tr><th></th>{head}</tr>{body}</table>"
    )


def fit_sensitivities(df: Any, quantity_col: str) -> dict[str, tuple[float, float]]:
    """Least-squares slopes of ``quantity_col`` on the drawn deviations, with 1σ errors.

    The deviations with a spread enter one multi-linear fit (with an intercept); the errors
    are the fit's standard errors (residual variance × (XᵀX)⁻¹). Too few dies: ``{}``.
    """
    y = _col(df, quantity_col)
    cols = [d for d in _DEVIATIONS if f"param.{d}" in df and np.nanstd(_col(df, f"param.{d}")) > 0]
    x = np.column_stack([_col(df, f"param.{d}") for d in cols]) if cols else np.empty((len(y), 0))
    m = np.isfinite(y) & np.all(np.isfinite(x), axis=1)
    if m.sum() <= len(cols) + 2:
        return {}
    a = np.column_stack([np.ones(m.sum()), x[m]])
    coef, *_ = np.linalg.lstsq(a, y[m], rcond=None)
    resid = y[m] - a @ coef
    s2 = float(resid @ resid) / (m.sum() - a.shape[1])
    cov = s2 * np.linalg.pinv(a.T @ a)
    return {
        d.removeprefix("d_"): (float(coef[i + 1]), float(math.sqrt(max(cov[i + 1, i + 1], 0))))
        for i, d in enumerate(cols)
    }


def _sensitivity_table(df: Any, design: str) -> tuple[str, list[dict[str, Any]]]:
    from sim_backend import model_sensitivities

    model = model_sensitivities(design)
    rows, out = "", []
    for q, p in SENSITIVITY_PAIRS:
        per = 1e-6 if p.endswith("_m") else 0.01
        unit = "per µm" if p.endswith("_m") else "per %"
        fits = {"die model": fit_sensitivities(df, f"param.{q}")}
        if _MEASURED[q] in df:
            fits["measured"] = fit_sensitivities(df, _MEASURED[q])
        d_model = model[q].get(p, float("nan")) * per
        cells = ""
        entry: dict[str, Any] = {"quantity": q, "parameter": p, "model": d_model, "unit": unit}
        for name in ("die model", "measured"):
            v = fits.get(name, {}).get(p)
            cells += "<td>–</td>" if v is None else f"<td>{v[0] * per:.4g} ± {v[1] * per:.2g}</td>"
            if v is not None:
                entry[name.replace(" ", "_")] = (v[0] * per, v[1] * per)
        rows += f"<tr><td>∂{q}/∂{p}</td><td>{unit}</td><td>{d_model:.4g}</td>{cells}</tr>"
        out.append(entry)
    table = (
        "<table><tr><th>sensitivity</th><th>unit</th><th>design model (at nominal)</th>"
        "<th>fit of the drawn dies</th><th>fit of the measurements</th></tr>"
        f"{rows}</table><p>Fits: one least-squares plane per quantity over all drawn "
        "deviations, ± its standard error; the design model's derivative is a central "
        "difference at the nominal die. They agree within the fit's error when the response "
        "is linear over the spread.</p>"
    )
    return table, out


def _worst(df: Any, ok: np.ndarray | None) -> str:
    """The failed dies, then the dies farthest from matched, each linked to its files."""
    key = "measured.mismatch_hz" if "measured.mismatch_hz" in df else "param.mismatch_hz"
    order = np.argsort(-np.abs(np.nan_to_num(_col(df, key), nan=np.inf)))
    failed = [i for i in range(len(df)) if df["status"].iloc[i] != "completed"]
    picks = failed + [int(i) for i in order if int(i) not in failed][: max(5, 10 - len(failed))]
    files = [c for c in df.columns if c.endswith(".file")]
    rows = ""
    for i in picks:
        r = df.iloc[i]
        links = " ".join(
            f'<a href="{html.escape(str(r[c]))}">{html.escape(c.removesuffix(".file"))}</a>'
            for c in files
            if isinstance(r[c], str) and r[c]
        )
        y = "" if ok is None else ("pass" if ok[i] else "fail")
        rows += (
            f"<tr><td>{html.escape(str(r['die_id']))}</td><td>{r['status']}</td>"
            f"<td>{_col(df, key)[i]:.4g}</td><td>{y}</td><td>{links}</td>"
            f"<td>{html.escape(str(r['reason']))}</td></tr>"
        )
    return (
        f"<table><tr><th>die</th><th>status</th><th>{html.escape(key)}</th><th>yield</th>"
        f"<th>run files</th><th>reason</th></tr>{rows}</table>"
    )


def _yield_section(df: Any, spec: YieldSpec | None) -> tuple[str, np.ndarray | None, Any]:
    if spec is None:
        return "<p>No yield spec given (<code>--yield-spec FILE</code>).</p>", None, None
    ok, per = spec.evaluate(df)
    n = len(df)
    frac = ok.sum() / n if n else float("nan")
    err = math.sqrt(frac * (1 - frac) / n) if n else float("nan")
    rows = "".join(
        f"<tr><td>{html.escape(c)}</td><td>{html.escape(str(v['limits']))}</td>"
        f"<td>{v['pass']}/{n}</td><td>{v['missing']}</td></tr>"
        for c, v in per.items()
    )
    summary = {"yield": frac, "yield_err": err, "passed": int(ok.sum()), "dies": n, "limits": per}
    text = (
        f"<p>Yield {ok.sum()}/{n} = {100 * frac:.1f} % ± {100 * err:.1f} % (binomial 1σ) "
        f"against {html.escape(spec.source)}.</p><table><tr><th>column</th><th>limits</th>"
        f"<th>pass</th><th>no value</th></tr>{rows}</table>"
    )
    return text, ok, summary


def campaign_report(
    out_dir: str | Path, *, yield_spec: YieldSpec | None = None
) -> tuple[Path, dict[str, Any]]:
    """Write ``out_dir/campaign.html`` from the campaign's table; return it and the figures.

    The figures (JSON-ready): ``yield`` (with ``yield_err``, the binomial 1σ) when a spec is
    given, and ``sensitivities`` (per pair: the design model's derivative and the fits).
    """
    import json

    from labgyro.campaign._table import read_table
    from labgyro.catalog import device

    out = Path(out_dir)
    cfg = json.loads((out / "campaign.json").read_text(encoding="utf-8"))
    df = read_table(out / "campaign.parquet")
    if "three-omega.sense.f0_hz" in df and "three-omega.drive.f0_hz" in df:
        df["measured.mismatch_hz"] = df["three-omega.sense.f0_hz"] - df["three-omega.drive.f0_hz"]
    spec = device(cfg["design"])
    nominal = {
        "f_drive_hz": spec.mode("drive").f0_hz,
        "f_sense_hz": spec.mode("sense").f0_hz,
        "mismatch_hz": spec.mode("sense").f0_hz - spec.mode("drive").f0_hz,
        "pull_in_v": spec.pull_in_v,
    }
    yield_html, ok, yield_summary = _yield_section(df, yield_spec)
    n_ok = int((df["status"] == "completed").sum()) if len(df) else 0
    sens_html, sens = _sensitivity_table(df, cfg["design"]) if len(df) else ("", [])
    parts = [
        f"<h1>Campaign: {html.escape(cfg['design'])}, {len(df)} of {cfg['dies']} dies</h1>",
        f"<p>Seed {cfg['seed']}; steps {html.escape(', '.join(cfg['steps']))}; "
        f"{n_ok} completed, {len(df) - n_ok} failed. Tolerances (1σ, truncated at "
        f"{cfg['tolerances'].get('clip_sigma')}σ) from "
        f"{html.escape(str(cfg['tolerances'].get('source')))}: "
        f"<code>{html.escape(json.dumps(cfg['tolerances'].get('tolerances')))}</code>. "
        "Die-model values (param.*) are the simulator's drawn die; measured values are the "
        "steps' fits on the simulated bench.</p>",
        "<h2>Distributions</h2>",
        _histograms(df, cfg, nominal, yield_spec) if len(df) else "",
        "<h2>Correlations</h2>",
        _correlations(df) if len(df) > 2 else "<p>Too few dies.</p>",
        "<h2>Yield</h2>",
        yield_html,
        "<h2>Sensitivities</h2>",
        sens_html,
        "<h2>Worst dies</h2>",
        _worst(df, ok) if len(df) else "",
    ]
    page = (
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>labgyro campaign</title>"
        "<style>body{font-family:sans-serif;max-width:1400px}td,th{border:1px solid #ccc;"
        "padding:2px 6px;font-size:12px}table{border-collapse:collapse}img{max-width:100%}"
        "</style></head><body>" + "".join(parts) + "</body></html>"
    )
    path = out / "campaign.html"
    path.write_text(page, encoding="utf-8")
    figures: dict[str, Any] = {"sensitivities": sens}
    if yield_summary is not None:
        figures["yield"] = yield_summary
    return path, figures
