"""labgyro characterize on the simulated bench: steps, index, summary against the catalog.

The commands run through ``labgyro.cli.main`` in this process (:mod:`tests.e2e.inprocess`);
the README's ``labgyro characterize`` runs as a process of its own
(tests/e2e/test_readme_commands.py)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from labgyro.run import read_run
from tests.e2e.inprocess import labgyro_in_process


def test_characterize_writes_one_file_per_step_and_a_summary(tmp_path: Path) -> None:
    out = tmp_path / "ch"
    proc = labgyro_in_process(
        "characterize", "--sim", "--device", "cantilever-1", "--steps", "three-omega",
        "ringdown", "zero-rate", "--zero-rate-s", "60", "--out", str(out), "--json", "--quiet",
        cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    assert res["status"] == "completed"
    assert [s["step"] for s in res["steps"]] == ["three-omega", "ringdown", "zero-rate"]
    index = json.loads((out / "index.json").read_text())
    for s in index["steps"]:
        assert s["status"] == "completed"
        assert read_run(out / s["file"]).status == "completed"
    rows = {r["quantity"]: r for r in index["summary"]}
    # the simulated die is the catalog's die: its f0, Q and Cp come back
    assert abs(rows["f0 drive mode"]["relative_difference"]) < 1e-4
    assert abs(rows["Q drive mode"]["relative_difference"]) < 0.02
    assert abs(rows["port capacitance"]["relative_difference"]) < 0.01
    assert abs(rows["Q (ring-down)"]["relative_difference"]) < 0.02
    assert "sigma_min (Allan minimum)" in rows
    # every row states its kind and the thesis's conditions; simulator inputs say so
    assert all(r["kind"] in ("calibrated input", "prediction") for r in rows.values())
    assert rows["f0 drive mode"]["kind"] == "calibrated input" and rows["f0 drive mode"]["note"]
    assert rows["sigma_min (Allan minimum)"]["conditions"].startswith("§5.5")
    assert all(r["device"] == "cantilever-1" for r in rows.values())


def test_unknown_step_is_a_usage_error(tmp_path: Path) -> None:
    proc = labgyro_in_process(
        "characterize", "--sim", "--device", "cantilever-1", "--steps", "bogus",
        "--out", str(tmp_path / "x"), cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 2
    assert "invalid choice" in proc.stderr
    assert not (tmp_path / "x").exists()


def test_characterize_runs_one_sequence_per_die_and_thermal_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "two"
    proc = labgyro_in_process(
        "characterize", "--sim", "--device", "cantilever-1", "--device", "crab-leg-2",
        "--steps", "ringdown", "thermal", "--thermal-temps", "22", "66", "110",
        "--out", str(out), "--json", "--quiet", cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    assert res["devices"] == ["cantilever-1", "crab-leg-2"]
    steps = [(s["step"], s["device"], s["file"]) for s in res["steps"]]
    # one ring-down per die (each its own file), then one thermal run with both dies
    assert [(s, d) for s, d, _ in steps] == [
        ("ringdown", "cantilever-1"),
        ("ringdown", "crab-leg-2"),
        ("thermal", "cantilever-1"),
        ("thermal", "crab-leg-2"),
    ]
    assert steps[0][2] != steps[1][2] and steps[2][2] == steps[3][2]
    assert all(s["status"] == "completed" for s in res["steps"])
    by_die = {(r["device"], r["quantity"]): r for r in res["summary"]}
    for die in ("cantilever-1", "crab-leg-2"):
        assert abs(by_die[(die, "Q (ring-down)")]["relative_difference"]) < 0.05
        tcf = by_die[(die, "TCF (chord)")]
        assert tcf["conditions"].startswith("Table 6.4") and tcf["catalog"] < 0
    index = json.loads((out / "index.json").read_text())
    assert index["devices"] == res["devices"] and len(index["summary"]) == len(res["summary"])
    _catalog_summary_and_exports(out, str(out / steps[2][2]), capsys, tmp_path)


def _cli_json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict[str, Any]:
    from labgyro.cli import main

    capsys.readouterr()
    assert main([*argv, "--json"]) == 0
    got: dict[str, Any] = json.loads(capsys.readouterr().out)
    return got


def _same(got: Any, stored: Any) -> bool:
    if isinstance(stored, float):
        return bool(got == pytest.approx(stored, rel=1e-12, nan_ok=True))
    return bool(got == stored)


def _catalog_summary_and_exports(
    out: Path, thermal: str, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """``labgyro runs`` and ``summary`` on the two-die folder, per die and never pooled; the
    thermal file's results exported as CSV, Parquet and netCDF and read back with units."""
    import pandas as pd
    import xarray as xr

    dies = ("cantilever-1", "crab-leg-2")
    listed = _cli_json(capsys, "runs", str(out))["runs"]
    assert sorted(r["procedure"] for r in listed) == ["ringdown", "ringdown", "thermal"]
    for die in dies:
        mine = _cli_json(capsys, "runs", str(out), "--device", die)["runs"]
        assert sorted(r["procedure"] for r in mine) == ["ringdown", "thermal"]
        ring = next(r for r in mine if r["procedure"] == "ringdown")
        assert ring["devices"] == [die] and ring["status"] == "completed"
        assert ring["key_results"]["q"]["error"] > 0
    (th,) = _cli_json(capsys, "runs", str(out), "--procedure", "thermal")["runs"]
    assert th["devices"] == list(dies)
    stored = read_run(Path(thermal)).results
    for die in dies:  # one entry per die, with its own value and units
        key = th["key_results"][f"{die}.tcf_ppm_per_c"]
        assert key["value"] == stored[f"{die}.tcf_ppm_per_c"].value
        assert key["units"] == stored[f"{die}.tcf_ppm_per_c"].units
    summary = _cli_json(capsys, "summary", str(out), "--out", str(tmp_path / "s.html"))
    assert set(summary["dies"]) == set(dies)
    tcf = {d: summary["dies"][d]["thermal: tcf_ppm_per_c"] for d in dies}
    assert tcf["cantilever-1"]["value"] != tcf["crab-leg-2"]["value"]  # never pooled
    for die in dies:
        assert tcf[die]["value"] == stored[f"{die}.tcf_ppm_per_c"].value
        assert summary["dies"][die]["ringdown: q"]["file"].endswith(".h5")
    page = (tmp_path / "s.html").read_text(encoding="utf-8")
    assert all(d in page for d in dies) and "ppm/°C" in page
    # exports: every stored result back with its value, error and units
    _cli_json(capsys, "export", thermal, "--format", "csv", "--out", str(tmp_path / "csv"))
    _cli_json(capsys, "export", thermal, "--format", "parquet", "--out", str(tmp_path / "pq"))
    _cli_json(capsys, "export", thermal, "--format", "netcdf", "--out", str(tmp_path / "t.nc"))
    tables = {
        "csv": pd.read_csv(tmp_path / "csv" / "results.csv", keep_default_na=False),
        "parquet": pd.read_parquet(tmp_path / "pq" / "results.parquet"),
    }
    numeric = {k: r for k, r in stored.items() if type(r.value) in (int, float)}
    for fmt, table in tables.items():
        rows = table.set_index("name")
        assert set(numeric) <= set(rows.index), fmt
        for name, r in numeric.items():
            row = rows.loc[name]
            assert _same(float(row["value"]), float(r.value)), (fmt, name)
            assert str(row["units"]) == (r.units or ""), (fmt, name)
            err = row["error"]
            if r.error is None:
                assert err in ("", None) or pd.isna(err), (fmt, name)
            else:
                assert _same(float(err), float(r.error)), (fmt, name)
    with xr.open_dataset(tmp_path / "t.nc", engine="h5netcdf") as ds:
        for name, r in numeric.items():
            var = ds[name]
            assert _same(float(var.values), float(r.value)) and var.attrs["units"] == (
                r.units or ""
            )
            assert _same(var.attrs.get("uncertainty"), r.error) or r.error is None
        assert ds["plateaus.f0_hz"].attrs["units"] == "Hz"


def test_an_uncaught_exception_exits_4_with_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import labgyro.cli as cli

    def broken_devices(sub: Any) -> None:
        def boom(args: Any) -> int:
            raise TypeError("unsupported format string\nsecond line")

        sub.add_parser("devices").set_defaults(func=boom)

    import labgyro.cli._devices as devices_cli  # the parser is built from its module (COMMANDS)

    monkeypatch.setattr(devices_cli, "add_devices_parser", broken_devices)
    assert cli.main(["devices"]) == 4
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["labgyro: internal error: TypeError: unsupported format string"]
