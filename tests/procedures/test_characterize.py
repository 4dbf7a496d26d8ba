"""procedures.run_characterize: its resume (which steps are kept, resumed in place or run
again, the earlier file kept aside; the index it reads, refused before anything is written),
and its rate-table step: the circular drive on the modes its match-modes step matched, holding
the measured tuning bias (issue 16), or the linear drive when it cannot."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from labgyro.catalog import device
from labgyro.core import SimClock, StationConfigError
from labgyro.run import Run
from procedures import DEFAULT_STEPS, CharacterizeConfig, read_characterize_index
from procedures._characterize import (
    CharacterizeOutcome,
    _again,
    _kept,
    _rate_table_settings,
    _summary,
    _write_index,
)


class _Station:
    def snapshot(self) -> dict[str, Any]:
        return {}

    def safe_state(self) -> dict[str, str | None]:
        return {}


def _failed_file(path: Path, procedure: str) -> bytes:
    with pytest.raises(RuntimeError), Run(
        path, procedure=procedure, station=_Station(), clock=SimClock(), sample={},
        settings={}, program_version="0", handle_sigint=False,
    ):  # fmt: skip
        raise RuntimeError("lost the link")
    return path.read_bytes()


def test_a_step_that_cannot_resume_runs_again_its_old_file_kept_aside(tmp_path: Path) -> None:
    path = tmp_path / "01-ringdown-cantilever-1.h5"
    data = _failed_file(path, "ringdown")  # ring-down has no resume
    assert _again(path, "ringdown") == {"earlier_attempt": "01-ringdown-cantilever-1.attempt-1.h5"}
    assert not path.exists()
    assert (tmp_path / "01-ringdown-cantilever-1.attempt-1.h5").read_bytes() == data
    second = _failed_file(path, "ringdown")
    assert _again(path, "ringdown")["earlier_attempt"].endswith("attempt-2.h5")  # never replaced
    assert (tmp_path / "01-ringdown-cantilever-1.attempt-2.h5").read_bytes() == second
    assert _again(tmp_path / "none.h5", "ringdown") == {}  # never started: a fresh run


def test_a_resumable_step_resumes_in_place_unless_its_file_refuses(tmp_path: Path) -> None:
    path = tmp_path / "02-zero-rate-cantilever-1.h5"
    _failed_file(path, "zero-rate")
    assert _again(path, "zero-rate") == {"resumed": True} and path.exists()
    junk = tmp_path / "03-rate-table-cantilever-1.h5"
    junk.write_bytes(b"damaged")
    assert _again(junk, "rate-table") == {"earlier_attempt": junk.stem + ".attempt-1.h5"}


def test_only_final_records_are_kept() -> None:
    prior = [
        {"step": "ringdown", "device": "a", "status": "completed"},
        {"step": "zero-rate", "device": "a", "status": "failed"},
        {"step": "thermal", "device": "a", "status": "completed"},
        {"step": "thermal", "device": "b", "status": "completed"},
    ]
    assert _kept(prior, 0, "ringdown", ("a",)) == [{**prior[0], "kept": True}]
    assert _kept(prior, 1, "zero-rate", ("a",)) == []  # failed: runs again
    assert _kept(prior, 0, "zero-rate", ("a",)) == []  # another step at that place
    assert len(_kept(prior, 2, "thermal", ("a", "b"))) == 2
    assert _kept(prior, 4, "ringdown", ("a",)) == []  # nothing recorded there


def test_the_index_read_back_and_its_refusals(tmp_path: Path) -> None:
    cfg = CharacterizeConfig(devices=("cantilever-1",), steps=("ringdown", "zero-rate"),
                             zero_rate_s=4.0, thermal_temps_c=(22.0, 40.0))  # fmt: skip
    _write_index(CharacterizeOutcome(index=tmp_path / "index.json"), cfg)
    assert read_characterize_index(tmp_path)[0] == cfg
    with pytest.raises(StationConfigError, match="no such file"):
        read_characterize_index(tmp_path / "nowhere")
    for text in ("[1, 2]", "{not json", json.dumps({"devices": [], "config": {}})):
        (tmp_path / "index.json").write_text(text)
        with pytest.raises(StationConfigError, match="--resume: cannot read it"):
            read_characterize_index(tmp_path)


DEV = "cantilever-1"


def _station(mf: bool, sense_output: int | None = 1) -> Any:
    return SimpleNamespace(
        hf2=SimpleNamespace(has_mf=mf),
        wiring=lambda d: SimpleNamespace(sense_output=sense_output),
        device_spec=device,
    )


def _outcome(tmp_path: Path, **mm: Any) -> CharacterizeOutcome:
    out = CharacterizeOutcome(index=tmp_path / "index.json")
    res = {"converged": True, "tuned_electrode": "side", "tune_vdc_v": 3.54, **mm}
    out.steps.append({"step": "match-modes", "device": DEV, "status": "completed", "results": res})
    return out


def test_the_default_sequence_matches_the_modes_before_the_rate_table() -> None:
    steps = list(DEFAULT_STEPS)
    assert steps[-1] == "thermal"  # the thesis sequence, thermal included
    assert steps.index("match-modes") == steps.index("rate-table") - 1
    # the thesis's durations: 3 h at rest (§5.5), dwells whose noise is ~half the 0.05 % FS
    assert CharacterizeConfig(devices=(DEV,)).rate_dwell_s == 120.0
    assert CharacterizeConfig(devices=(DEV,)).zero_rate_s == 10800.0


@pytest.mark.parametrize(("electrode", "key"), [("side", "sense_vdc_v"), ("bottom", "vdc_v")])
def test_a_converged_match_gives_the_circular_drive_its_tuning_bias(
    tmp_path: Path, electrode: str, key: str
) -> None:
    cfg = CharacterizeConfig(devices=(DEV,))
    out = _outcome(tmp_path, tuned_electrode=electrode, tune_vdc_v=1.25)
    s = _rate_table_settings(_station(mf=True), cfg, DEV, out)
    assert s == {"dwell_s": 120.0, "drive": "circular", key: 1.25}
    # the orbit runs at the amplitude the modes were matched at (lowered for the crab leg)
    out = _outcome(tmp_path, tuned_electrode=electrode, tune_vdc_v=1.25, probe_vpk=0.27)
    s = _rate_table_settings(_station(mf=True), cfg, DEV, out)
    assert s == {"dwell_s": 120.0, "drive": "circular", key: 1.25, "circular_vpk": 0.27}


def test_without_mf_or_a_converged_match_the_linear_dual_drive(tmp_path: Path) -> None:
    cfg = CharacterizeConfig(devices=(DEV,))
    no_mf = _rate_table_settings(_station(mf=False), cfg, DEV, _outcome(tmp_path))
    assert no_mf == {"dwell_s": 120.0, "dual": True}
    failed = _outcome(tmp_path, converged=False)
    assert _rate_table_settings(_station(mf=True), cfg, DEV, failed)["dual"] is True
    alone = _rate_table_settings(_station(mf=True, sense_output=None), cfg, DEV, None)
    assert alone == {"dwell_s": 120.0, "dual": False}
    # crab-leg-2's two comb modes stay 12 Hz apart whatever the bias: tracked alone
    combs = _rate_table_settings(_station(mf=False), cfg, "crab-leg-2", None)
    assert combs == {"dwell_s": 120.0, "dual": False}


def test_circular_rate_table_rows_name_their_protocol() -> None:
    spec = device(DEV)
    res = {
        "drive": "circular",
        "scale_factor_hz_per_dps": 0.002768,
        "shift_at_max_rate_hz": 4.153,
        "nonlinearity_ppm_fs": 1910.0,
        "warnings": ["nonlinearity 1910 ppm FS is above the thesis's 0.05 % FS (500 ppm)"],
    }
    mm = {"initial_split_hz": 8.97, "tune_vdc_v": 3.54, "split_hz": -0.03}
    steps = [
        {"step": "match-modes", "status": "completed", "results": mm},
        {"step": "rate-table", "status": "completed", "results": res},
    ]
    rows = {r["quantity"]: r for r in _summary(spec, steps)}
    shift = rows["rate shift at the full-scale rate"]
    assert shift["catalog"] == pytest.approx(spec.gyro["angular_gain"] * 1500 / 360)
    assert "modes matched by a measured DC tuning bias" in shift["note"]
    assert "above the thesis's 0.05 % FS" in rows["nonlinearity"]["note"]
    assert rows["tuning bias (match-modes)"]["measured"] == 3.54
    assert "budget" not in rows["nonlinearity"]["note"]  # no noise floor given: none said
    assert rows["mode split before matching"]["catalog"] == pytest.approx(9.0, abs=0.5)


def test_a_response_that_is_not_linear_gets_no_difference_to_the_thesis() -> None:
    """The crab leg's comb cannot be matched: its rate response is the split model's even
    one and the line's figures describe nothing the thesis's do. They stay in the summary
    with their note, without a percent difference (it printed +1854503601.1 % beside 500
    ppm FS); a linear response keeps its difference."""
    spec = device(DEV)
    res = {"drive": "linear", "scale_factor_hz_per_dps": -6e-8, "shift_at_max_rate_hz": 9e-5,
           "nonlinearity_ppm_fs": 9.27e9, "angular_gain": 0.999}  # fmt: skip
    for linear, expect_diff in ((False, False), (True, True)):
        steps = [{"step": "rate-table", "status": "completed",
                  "results": {**res, "linear_response": linear}}]  # fmt: skip
        rows = {r["quantity"]: r for r in _summary(spec, steps)}
        for q in ("drive-mode scale factor", "nonlinearity", "rate shift at the full-scale rate"):
            assert (rows[q]["relative_difference"] is not None) is expect_diff, (q, linear)
            assert rows[q]["measured"] == pytest.approx(res[{"drive-mode scale factor":
                "scale_factor_hz_per_dps", "nonlinearity": "nonlinearity_ppm_fs",
                "rate shift at the full-scale rate": "shift_at_max_rate_hz"}[q]])  # fmt: skip
        assert rows["angular gain"]["relative_difference"] is not None


def test_the_nonlinearity_row_gives_the_runs_own_budget() -> None:
    """The steps' noise floor and the line's fit, from the run's results: noise-limited or a
    systematic bend, said with the run's numbers."""
    spec = device(DEV)
    base = {"drive": "circular", "nonlinearity_ppm_fs": 1747.0, "dwell_s": 30.0}
    bent = {**base, "nonlinearity_noise_ppm_fs": 538.0, "line_chi2_reduced": 12.5,
            "line_lack_of_fit": True}  # fmt: skip
    fits = {**bent, "line_chi2_reduced": 1.1, "line_lack_of_fit": False}
    notes = {}
    for name, res in (("bent", bent), ("fits", fits)):
        rows = {r["quantity"]: r for r in _summary(spec, [{"step": "rate-table",
                "status": "completed", "results": res}])}  # fmt: skip
        notes[name] = rows["nonlinearity"]["note"]
    assert "noise alone gives ~538 ppm FS at 30 s dwells" in notes["bent"]
    assert "chi2/dof 12.5): the rest is a systematic bend" in notes["bent"]
    assert "within their noise (chi2/dof 1.1)" in notes["fits"]


def test_thermal_rows_compare_like_with_like() -> None:
    """The chord is compared with Table 6.4's chord; the absolute f(T) is a calibrated input
    whose offset (the drive's softening and the 3w peak's bias, as the run predicted them)
    the note names; the LS slope keeps its error."""
    spec = device(DEV)
    res = {
        "tcf_chord_ppm_per_c": -1.559,
        "tcf_ppm_per_c": -1.636,
        "tcf_err_ppm_per_c": 0.058,
        "f_ref_hz": 40002.75,
        "f_ref_err_hz": 0.04,
        "q_ref": 14.65,
        "drive_scheme": "3w",
        "drive_vac_pk_v": 10.0,
        "drive_vdc_v": 0.0,
        "drive_predicted_softening_hz": -147.01,
        "drive_predicted_detection_bias_hz": -36.75,
    }
    rows = {r["quantity"]: r for r in _summary(spec, [{"step": "thermal",
                                                         "status": "completed",
                                                         "results": res}])}  # fmt: skip
    assert rows["TCF (chord)"]["catalog"] == pytest.approx(-1.55, abs=0.01)
    assert rows["TCF (LS slope)"]["error"] == 0.058
    f = rows["f(T) at the first plateau (absolute)"]
    assert f["catalog"] == pytest.approx(40195.437) and f["kind"] == "calibrated input"
    assert f["relative_difference"] == pytest.approx((40002.75 - 40195.437) / 40195.437)
    assert "this run: 10 V pk pure AC at f0/2, 3w detection" in f["note"]
    assert "-147.0 Hz (<V^2> softening) -36.8 Hz" in f["note"] and "TCF chord" in f["note"]
    assert rows["Q at the first plateau"]["catalog"] == pytest.approx(14.7)
    # a 1w run names its bias; a file without the drive's conditions, the general note
    one_w = {**res, "drive_scheme": "1w", "drive_vdc_v": 11.25}
    rows = {r["quantity"]: r for r in _summary(spec, [{"step": "thermal",
                                                         "status": "completed",
                                                         "results": one_w}])}  # fmt: skip
    assert "1w DC bias at 11.25 V" in rows["f(T) at the first plateau (absolute)"]["note"]
    bare = {k: v for k, v in res.items() if not k.startswith("drive_")}
    rows = {r["quantity"]: r for r in _summary(spec, [{"step": "thermal",
                                                         "status": "completed",
                                                         "results": bare}])}  # fmt: skip
    note = rows["f(T) at the first plateau (absolute)"]["note"]
    assert "calibrated input" in note and "this run" not in note and "TCF chord" in note


def test_a_match_that_did_not_converge_is_named_on_the_rate_rows() -> None:
    spec = device("crab-leg-2")
    mm = {"converged": False, "split_hz": 0.0927, "split_linewidths": 0.0161, "iterations": 6}
    res = {"drive": "linear", "angular_gain": 1.09, "shift_at_max_rate_hz": -0.0097}
    steps = [
        {"step": "match-modes", "status": "completed", "results": mm},
        {"step": "rate-table", "status": "completed", "results": res},
    ]
    rows = {r["quantity"]: r for r in _summary(spec, steps)}
    note = rows["rate shift at the full-scale rate"]["note"]
    assert note.startswith("match-modes did not converge (modes +0.0927 Hz")
    assert "after 6 iterations" in note


def test_a_bent_circular_line_names_the_split_the_matching_left() -> None:
    """The nonlinearity row of a tuned circular run that does not fit its line says which
    split bends it (docs/physics.md); a line that fits, or a linear drive, gets no such note."""
    from procedures._characterize import _split_note

    rate = {"drive": "circular", "line_lack_of_fit": True}
    match = {"split_hz": -0.0179, "split_err_hz": 0.0059}
    (note,) = _split_note(rate, match)
    assert "-17.9 ± 5.9 mHz)" in note and "closer match" in note
    (note,) = _split_note(rate, {**match, "split_criterion": "phases"})
    assert "-17.9 ± 5.9 mHz, measured on the two modes' 3w phases" in note
    # matched on the orbit within its tolerance: the split is not what bends it
    matched = {"split_hz": 0.0003, "split_err_hz": 0.0005, "split_criterion": "phases"}
    (note,) = _split_note(rate, {**matched, "orbit_matched": True})
    assert "+0.3 ± 0.5 mHz" in note and "forced response" in note and "closer" not in note
    assert _split_note({**rate, "line_lack_of_fit": False}, match) == []
    assert _split_note({**rate, "drive": "linear"}, match) == []
    assert _split_note(rate, None) == []
