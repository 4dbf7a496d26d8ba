"""Virtual wafers and the campaign pieces that run without a cluster (cheap: no Dask)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from labgyro.campaign import (
    DieTask,
    YieldSpec,
    expand_paths,
    fit_sensitivities,
    map_files,
    read_record,
    records_frame,
    run_die,
)
from labgyro.catalog import device
from sim_backend import (
    GyroParams,
    ToleranceSpec,
    draw_die,
    model_sensitivities,
    nominal_die,
    simulated_station,
)

DESIGN = "cantilever-1"
#: A spread wide enough to see every sensitivity, not truncated (clip 10σ).
SPREAD = ToleranceSpec(
    {"beam_width_m": 0.1e-6, "thickness_m": 0.3e-6, "gap_m": 0.05e-6, "youngs_modulus_rel": 0.01},
    clip_sigma=10.0,
    source="test",
)
N_DRAWS = 300


def _floats(obj: object) -> list[float]:
    """Every float field of a (nested) dataclass, in order."""
    out: list[float] = []
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            out += _floats(v)
        elif isinstance(v, float):
            out.append(v)
    return out


@pytest.fixture(scope="module")
def wafer() -> list[dict[str, object]]:
    """``N_DRAWS`` dies of SPREAD as campaign records (parameters only)."""
    dies = [draw_die(DESIGN, i, campaign_seed=7, tolerances=SPREAD) for i in range(N_DRAWS)]
    return [
        {
            "id": d.die_id,
            "index": d.index,
            "design": DESIGN,
            "status": "completed",
            "bench_seed": d.bench_seed,
            "parameters": d.parameters,
        }
        for d in dies
    ]


@pytest.mark.parametrize("design", ["cantilever-1", "crab-leg-2"])
def test_the_nominal_draw_is_the_catalog_die(design: str) -> None:
    catalog = GyroParams.from_catalog(device(design))
    for die in (
        nominal_die(design),
        draw_die(design, 5, campaign_seed=3, tolerances=ToleranceSpec({"q_rel": 0.0})).params,
    ):
        assert die.drive.f0_hz == pytest.approx(catalog.drive.f0_hz, rel=1e-12)
        assert die.sense.f0_hz == pytest.approx(catalog.sense.f0_hz, rel=1e-12)
        if die.bottom.is_comb:  # crab-leg-2's comb drive has no pull-in
            assert math.isinf(die.static_pull_in_v())
        else:
            assert die.static_pull_in_v() == pytest.approx(device(design).pull_in_v, rel=1e-12)
        np.testing.assert_allclose(_floats(die), _floats(catalog), rtol=1e-12)


def _design_model_derivatives(design: str) -> dict[str, dict[str, float]]:
    """∂(die quantity)/∂(parameter) from the catalog's design model, apart from the wafer code.

    The design model (:func:`labgyro.catalog.design_prediction`, central differences) gives
    the relative slopes of f_drive, f_sense and the tip stiffness; a die is the catalog die
    moved by them, so ∂f/∂p = f_catalog ∂ln F/∂p. The pull-in of a gap-closing electrode of
    fixed area goes as sqrt(k g³): ∂ln V/∂p = ½ ∂ln k/∂p + (3/2g if p is the gap). Young's
    modulus scales every frequency and the pull-in as its square root.
    """
    from labgyro.catalog import design_prediction

    spec = device(design)
    geo = spec.geometry
    die = GyroParams.from_catalog(spec)
    nominal = {"f_drive_hz": die.drive.f0_hz, "f_sense_hz": die.sense.f0_hz}
    v_pi = die.static_pull_in_v()
    p0 = design_prediction(spec)
    out: dict[str, dict[str, float]] = {q: {} for q in ("f_drive_hz", "f_sense_hz", "pull_in_v")}
    for key in ("beam_width_m", "thickness_m", "gap_m"):
        h = 1e-4 * geo[key]
        pred = []
        for x in (geo[key] - h, geo[key] + h):
            g = {key: x}
            if key == "thickness_m":  # the tip plate is cut from the same layer
                g["tip_mass_kg"] = geo["tip_mass_kg"] * x / geo["thickness_m"]
            pred.append(design_prediction(spec, geometry=g))
        lo, hi = pred
        for q in ("f_drive_hz", "f_sense_hz"):
            out[q][key] = nominal[q] * (getattr(hi, q) - getattr(lo, q)) / (2 * h * getattr(p0, q))
        dlnk = (hi.k_z_n_per_m - lo.k_z_n_per_m) / (2 * h * p0.k_z_n_per_m)
        out["pull_in_v"][key] = v_pi * (0.5 * dlnk + (1.5 / geo["gap_m"] if key == "gap_m" else 0))
    for q, v in (*nominal.items(), ("pull_in_v", v_pi)):
        out[q]["youngs_modulus_rel"] = 0.5 * v
    if die.bottom.is_comb:  # a comb drive has no pull-in to move (crab-leg-2)
        del out["pull_in_v"]
    return out


@pytest.mark.parametrize("design", ["cantilever-1", "crab-leg-2"])
def test_the_drawn_f0_spread_is_sensitivity_times_tolerance(design: str, wafer: list[dict]) -> None:
    """The drawn f0 (and pull-in) spread is the design model's sensitivity × the tolerance,
    within the sampling error of a standard deviation of N_DRAWS normal draws."""
    design_model = _design_model_derivatives(design)
    sens = model_sensitivities(design)
    for q, by_param in design_model.items():  # the die model moves dies by the design model
        scale = max(abs(v) for v in by_param.values())  # the differences' rounding
        for k, slope in by_param.items():
            assert sens[q][k] == pytest.approx(slope, rel=1e-6, abs=1e-6 * scale), (q, k)
    if design == DESIGN:
        df = records_frame(wafer)
    else:
        dies = [draw_die(design, i, campaign_seed=7, tolerances=SPREAD) for i in range(N_DRAWS)]
        df = records_frame(
            [
                {"id": d.die_id, "index": d.index, "design": design, "status": "completed"}
                | {"bench_seed": d.bench_seed, "parameters": d.parameters}
                for d in dies
            ]
        )
    for q in design_model:
        predicted = math.sqrt(sum((design_model[q][k] * s) ** 2 for k, s in SPREAD.sigmas.items()))
        spread = float(np.std(df[f"param.{q}"], ddof=1))
        sampling = predicted / math.sqrt(2 * (N_DRAWS - 1))  # 1σ of a normal sample's std
        assert abs(spread - predicted) < 3 * sampling, (q, spread, predicted, sampling)
    if design == DESIGN:  # the drive mode bends out of plane (f ∝ t), the sense in plane
        assert design_model["f_drive_hz"]["thickness_m"] * 1e-6 == pytest.approx(1339, rel=0.01)
        assert design_model["f_sense_hz"]["thickness_m"] == pytest.approx(0.0, abs=1e-3)


def test_fitted_sensitivities_match_the_design_derivatives(wafer: list[dict]) -> None:
    sens = model_sensitivities(DESIGN)
    df = records_frame(wafer)
    for q, p in (("mismatch_hz", "beam_width_m"), ("pull_in_v", "gap_m")):
        slope, err = fit_sensitivities(df, f"param.{q}")[p]
        assert abs(slope - sens[q][p]) < 4 * err + 0.02 * abs(sens[q][p]), (q, p, slope, err)
    corr = np.corrcoef(df["param.d_beam_width_m"], df["param.mismatch_hz"])[0, 1]
    assert corr > 0.2  # wider beams stiffen the in-plane (sense) mode more


def test_draws_are_reproducible_whatever_the_order_and_count() -> None:
    a = draw_die(DESIGN, 11, campaign_seed=42, tolerances=SPREAD)
    for i in (3, 0, 12):
        draw_die(DESIGN, i, campaign_seed=42, tolerances=SPREAD)
    b = draw_die(DESIGN, 11, campaign_seed=42, tolerances=SPREAD)
    assert a.parameters == b.parameters and a.bench_seed == b.bench_seed
    c = draw_die(DESIGN, 12, campaign_seed=42, tolerances=SPREAD)
    d = draw_die(DESIGN, 11, campaign_seed=43, tolerances=SPREAD)
    assert c.parameters != a.parameters and d.parameters != a.parameters
    assert a.die_id == "cantilever-1-w0011"


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"tolerances": {"beam_width": 1e-7}}, "unknown tolerance keys"),
        ({"tolerances": {"gap_m": -1e-7}}, "must be >= 0"),
        ({"tolerances": {"gap_m": "big"}}, "must be a number"),
        ({"tolerances": {}}, "non-empty mapping"),
        ({"tolerance": {"gap_m": 1e-7}}, "unknown top-level keys"),
        ({"tolerances": {"gap_m": 1e-7}, "clip_sigma": 0.1}, "clip_sigma"),
        ([1, 2], "is a mapping"),
    ],
)
def test_bad_tolerance_specs_are_refused(data: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ToleranceSpec.from_mapping(data, source="t.yaml")


def test_tolerance_and_yield_files_are_safe_yaml(tmp_path: Path) -> None:
    tol = tmp_path / "tol.yaml"
    tol.write_text("tolerances: {gap_m: 0.1e-6, q_rel: 0.1}\nclip_sigma: 2\n")
    spec = ToleranceSpec.from_yaml(tol)
    assert spec.sigmas == {"gap_m": 1e-7, "q_rel": 0.1} and spec.clip_sigma == 2
    evil = tmp_path / "evil.yaml"
    evil.write_text("tolerances: !!python/object/apply:os.system ['true']\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        ToleranceSpec.from_yaml(evil)
    ys = tmp_path / "yield.yaml"
    ys.write_text("limits:\n  param.mismatch_hz: {abs_max: 10}\n  param.q_drive: {min: 1000}\n")
    df = records_frame(
        [
            {
                "id": f"d{i}",
                "index": i,
                "design": DESIGN,
                "status": s,
                "bench_seed": 0,
                "parameters": {"mismatch_hz": m, "q_drive": 1500.0},
            }
            for i, (s, m) in enumerate([("completed", 5.0), ("completed", -12.0), ("failed", 1.0)])
        ]
    )
    ok, per = YieldSpec.from_yaml(ys).evaluate(df)
    assert ok.tolist() == [True, False, False]
    assert per["param.mismatch_hz"]["pass"] == 2
    ys.write_text("limits:\n  param.mismatch_hz: {below: 10}\n")
    with pytest.raises(ValueError, match=r"limits\.param\.mismatch_hz"):
        YieldSpec.from_yaml(ys)


def test_a_drawn_die_is_limited_by_its_own_pull_in() -> None:
    soft = ToleranceSpec({"gap_m": 0.2e-6, "thickness_m": 1e-6}, source="test")
    die = min(
        (draw_die(DESIGN, i, campaign_seed=1, tolerances=soft) for i in range(20)),
        key=lambda d: d.parameters["pull_in_v"],
    )
    assert die.parameters["pull_in_v"] < 0.95 * device(DESIGN).pull_in_v
    station = simulated_station([DESIGN], seed=0, die_params={DESIGN: die.params})
    try:
        limit = station.die_voltage_limit_v(DESIGN)
        assert limit == pytest.approx(0.8 * die.parameters["pull_in_v"], rel=1e-9)
        assert station.bench.dies[DESIGN].params.drive.f0_hz == die.parameters["f_drive_hz"]
    finally:
        station.close()


def test_a_failing_step_is_recorded_with_its_reason(tmp_path: Path) -> None:
    task = DieTask(
        design=DESIGN,
        index=2,
        campaign_seed=0,
        tolerances=SPREAD.to_dict(),
        steps=("sweep",),
        settings={"sweep": {"points": -3}},
        out_dir=str(tmp_path),
    )
    rec = run_die(task)
    assert rec["status"] == "failed" and "sweep" in rec["reason"]
    assert (
        rec["parameters"]["f_drive_hz"]
        == draw_die(DESIGN, 2, campaign_seed=0, tolerances=SPREAD).parameters["f_drive_hz"]
    )
    stored = read_record(tmp_path / "dies" / "cantilever-1-w0002")
    assert stored is not None and stored["status"] == "failed"
    assert json.loads((tmp_path / "dies" / rec["id"] / "die.json").read_text())["id"] == rec["id"]
    assert rec["cpu_time_s"] > 0 and rec["wall_time_s"] > 0  # in die.json, not in the table
    assert not [c for c in records_frame([rec]).columns if "time_s" in c and "lab" not in c]


def _length(path: str) -> int:
    if path.endswith("bad.h5"):
        raise ValueError("not a run file")
    return len(Path(path).read_bytes())


def test_map_files_expands_folders_and_globs_and_keeps_errors(tmp_path: Path) -> None:
    (tmp_path / "a").mkdir()
    for name, size in (("a/x.h5", 3), ("a/y.h5", 5), ("bad.h5", 1), ("notes.txt", 2)):
        (tmp_path / name).write_bytes(b"0" * size)
    files = expand_paths([str(tmp_path / "a"), str(tmp_path / "*.h5")])
    assert [Path(f).name for f in files] == ["x.h5", "y.h5", "bad.h5"]
    res = map_files(_length, files, workers=1)
    assert [r.value for r in res] == [3, 5, None]
    assert res[2].error == "ValueError: not a run file" and not res[2].ok
    with pytest.raises(ValueError, match="no such file"):
        expand_paths([str(tmp_path / "missing*.h5")])


def test_the_campaign_report_states_yield_sensitivities_and_worst_dies(
    wafer: list[dict], tmp_path: Path
) -> None:
    from labgyro.campaign import campaign_report, write_table

    records = [dict(r) for r in wafer[:60]]
    records[3] = {**records[3], "status": "failed", "reason": "sweep: ValueError: no peak"}
    cfg = {
        "design": DESIGN,
        "dies": 60,
        "seed": 7,
        "steps": ["sweep"],
        "settings": {},
        "tolerances": SPREAD.to_dict(),
        "q_state": "initial",
    }
    (tmp_path / "campaign.json").write_text(json.dumps(cfg))
    write_table(records, tmp_path / "campaign.parquet")
    spec = tmp_path / "yield.yaml"
    spec.write_text("limits:\n  param.mismatch_hz: {abs_max: 150}\n")
    html_path, figures = campaign_report(tmp_path, yield_spec=YieldSpec.from_yaml(spec))
    page = html_path.read_text()
    for heading in ("Distributions", "Correlations", "Yield", "Sensitivities", "Worst dies"):
        assert f"<h2>{heading}</h2>" in page
    assert "no peak" in page and page.count("data:image/png;base64,") == 2
    m = np.abs(records_frame(records)["param.mismatch_hz"].to_numpy())
    expected = sum(1 for i, v in enumerate(m) if v <= 150 and i != 3)
    assert figures["yield"]["passed"] == expected and figures["yield"]["dies"] == 60
    by = {(s["quantity"], s["parameter"]): s for s in figures["sensitivities"]}
    fit, err = by[("f_sense_hz", "beam_width_m")]["die_model"]
    assert abs(fit - by[("f_sense_hz", "beam_width_m")]["model"]) < 4 * err + 20.0


def test_a_task_dask_gave_up_on_is_a_failed_record_with_its_draw() -> None:
    from labgyro.campaign import CampaignConfig
    from labgyro.campaign._engine import _lost_record

    cfg = CampaignConfig(DESIGN, 3, ("sweep",), seed=9, tolerances=SPREAD.to_dict())
    rec = _lost_record(cfg, 1, RuntimeError("worker died 3 times"))
    assert rec["status"] == "failed" and "worker died 3 times" in rec["reason"]
    drawn = draw_die(DESIGN, 1, campaign_seed=9, tolerances=SPREAD)
    assert rec["parameters"] == drawn.parameters and rec["id"] == drawn.die_id
    assert records_frame([rec])["status"].tolist() == ["failed"]


def test_progress_counts_done_failed_and_the_eta_from_this_calls_rate() -> None:
    import io

    from labgyro.campaign import ProgressLine

    now = [0.0]
    buf = io.StringIO()
    bar = ProgressLine(5, stream=buf, clock=lambda: now[0])
    bar.resume(1)  # one die completed before (--resume): done, but not in the rate
    assert bar.eta_s() is None  # no die of this call has finished yet
    for t, status in ((10.0, "completed"), (12.0, "failed"), (14.0, "completed")):
        now[0] = t
        bar({"id": f"d{t:.0f}", "status": status})
    now[0] = 16.0
    bar({"id": "d16", "status": "completed"})
    lines = buf.getvalue().splitlines()
    assert lines[0] == "campaign: 1/5 dies already completed, 4 to run"
    # first die: its own pace (10 s, start included) for the 3 left; then the pace since it
    assert lines[1].startswith("campaign: 2/5 dies done, 0 failed, 10 s elapsed, ETA 30 s (d10")
    assert lines[2].startswith("campaign: 3/5 dies done, 1 failed, 12 s elapsed, ETA 4 s (d12")
    assert lines[3].startswith("campaign: 4/5 dies done, 1 failed, 14 s elapsed, ETA 2 s")
    assert lines[4] == "campaign: 5/5 dies done, 1 failed, 16 s elapsed, finished (d16: completed)"
    assert (bar.done, bar.failed, bar.ran) == (5, 1, 4)
    quiet = io.StringIO()
    ProgressLine(2, quiet=True, stream=quiet)({"id": "x", "status": "failed"})
    assert quiet.getvalue() == ""
