"""``labgyro allan`` on CSV, NPY/NPZ and HDF5 files, as a user runs it (parser + cmd_allan)."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from labgyro import StationConfigError
from labgyro.cli import add_allan_parser, cmd_allan, load_series
from labgyro.core import SimClock
from labgyro.run import Field, Run

RATE = 50.0
N_ARW = 0.02  # °/√s → 1.2 °/√h
SF = 2.78e-3  # Hz per °/s (one mode, thesis)
KEYS = (
    "arw_deg_per_sqrt_h",
    "bias_instability_deg_per_h",
    "bias_instability_tau_s",
    "rrw_deg_per_h_per_sqrt_h",
    "quantization_deg",
    "tau_s",
    "adev",
    "adev_lower",
    "adev_upper",
    "convention",
)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="labgyro")
    sub = p.add_subparsers(dest="command", required=True)
    add_allan_parser(sub)
    return p


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> dict[str, Any]:
    args = parser().parse_args(["allan", *argv, "--json"])
    assert args.func is cmd_allan
    assert args.func(args) == 0
    out: dict[str, Any] = json.loads(capsys.readouterr().out)
    return out


def rate_series(n: int = 40_000, seed: int = 1) -> np.ndarray[Any, np.dtype[np.float64]]:
    return 0.5 + N_ARW * math.sqrt(RATE) * np.random.default_rng(seed).standard_normal(n)


def check_white(res: dict[str, Any]) -> None:
    for key in KEYS:
        assert key in res, key
    assert res["arw_deg_per_sqrt_h"] == pytest.approx(60 * N_ARW, rel=0.05)
    assert res["fit"]["arw_deg_per_sqrt_h"] == pytest.approx(60 * N_ARW, rel=0.05)
    n = len(res["tau_s"])
    assert n >= 8 and len(res["adev"]) == len(res["adev_lower"]) == len(res["adev_upper"]) == n
    assert res["tau_s"][0] == pytest.approx(1 / RATE)
    triples = zip(res["adev_lower"], res["adev"], res["adev_upper"], strict=True)
    assert all(lo < a < hi for lo, a, hi in triples)
    assert res["rate_hz"] == pytest.approx(RATE)
    assert "two-sided" in res["convention"]


# ----------------------------------------------------------------------------- formats
def test_csv_with_header_and_time_column(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    y = rate_series()
    t = np.arange(y.size) / RATE
    path = tmp_path / "rate.csv"
    np.savetxt(path, np.column_stack([t, y]), delimiter=",", header="time,rate_dps", comments="")
    res = run(capsys, str(path))
    check_white(res)
    assert res["source"] == "column 'rate_dps'"
    assert res["rate_source"] == "time column 'time'"
    again = run(capsys, str(path), "--column", "rate_dps", "--confidence", "95")
    assert again["confidence"] == 0.95
    assert again["adev"] == pytest.approx(res["adev"], rel=1e-12)
    assert again["adev_upper"][-1] > res["adev_upper"][-1]


def test_csv_without_header(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    y = rate_series(seed=2)
    path = tmp_path / "plain.txt"
    np.savetxt(path, np.column_stack([np.arange(y.size), y]))  # whitespace, no header
    res = run(capsys, str(path), "--column", "1", "--rate-hz", str(RATE))
    check_white(res)
    assert run(capsys, str(path), "--column", "-1", "--rate-hz", str(RATE))["adev"] == res["adev"]


def test_csv_semicolons_comments_and_hz(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    y = rate_series(seed=3)
    f = 24_000.0 + SF * y
    path = tmp_path / "freq.csv"
    lines = ["# tracked frequency of the drive mode", "t;frequency_hz"]
    lines += [f"{i / RATE:.6f};{v:.12f}" for i, v in enumerate(f)]
    path.write_text("\n".join(lines) + "\n")
    res = run(capsys, str(path), "--scale-factor", str(SF))  # units from the header suffix
    assert res["input_units"] == "hz" and res["scale_factor_hz_per_dps"] == SF
    check_white(res)


def test_npy_and_npz(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    y = rate_series(seed=4)
    one = tmp_path / "rate.npy"
    np.save(one, y)
    check_white(run(capsys, str(one), "--rate-hz", str(RATE)))
    two = tmp_path / "table.npy"
    np.save(two, np.column_stack([np.arange(y.size) / RATE, y]))
    assert run(capsys, str(two), "--column", "1", "--rate-hz", str(RATE))["n_samples"] == y.size
    z = tmp_path / "rec.npz"
    np.savez(z, rate=y, time=np.arange(y.size) / RATE)
    res = run(capsys, str(z))
    check_white(res)
    assert res["rate_source"] == "array 'time'"


def test_hdf5_dataset_with_rate_attribute(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    y = rate_series(seed=5)
    path = tmp_path / "any.h5"
    with h5py.File(path, "w") as f:
        ds = f.create_dataset("/gyro/z/rate", data=y)
        ds.attrs["rate_hz"] = RATE
        ds.attrs["units"] = "deg/s"
        f.create_dataset("/gyro/z/temperature", data=np.full(y.size, 25.0))
    res = run(capsys, str(path), "--dataset", "/gyro/z/rate")
    check_white(res)
    assert res["rate_source"].startswith("attribute rate_hz")
    with pytest.raises(StationConfigError, match="choose the series with --dataset"):
        run(capsys, str(path))  # two candidate series, no NeXus default


class _FakeStation:
    def snapshot(self) -> dict[str, Any]:
        return {"hf2li": {"serial": "dev0"}}

    def safe_state(self) -> dict[str, str | None]:
        return {"hf2li": None}


def make_run_file(path: Path, freq_hz: np.ndarray[Any, np.dtype[np.float64]]) -> None:
    with Run(
        path,
        procedure="track",
        station=_FakeStation(),
        clock=SimClock(start_epoch=1_700_000_000.0),
        sample={"name": "cantilever-1"},
        settings={"poll_s": 1 / RATE},
        program_version="0.1.0",
    ) as r:
        data = r.create_data(
            "track",
            [Field("time", "s"), Field("frequency", "Hz"), Field("amplitude", "V")],
            signal="frequency",
            axes=["time"],
        )
        data.append(
            time=np.arange(freq_hz.size) / RATE,
            frequency=freq_hz,
            amplitude=np.full(freq_hz.size, 0.1),
        )


def test_labgyro_run_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    y = rate_series(seed=6)
    path = tmp_path / "track.h5"
    make_run_file(path, 24_000.0 + SF * y)
    res = run(capsys, str(path), "--dataset", "/entry/track/frequency", "--scale-factor", str(SF))
    check_white(res)
    assert res["input_units"] == "hz"  # from the dataset's units attribute
    assert res["source"] == "dataset /entry/track/frequency"
    assert res["rate_source"] == "time axis /entry/track/time"
    # without --dataset: the NeXus default (NXdata signal) is the tracked frequency
    assert run(capsys, str(path), "--scale-factor", str(SF))["adev"] == res["adev"]
    # the same numbers through the rate series directly
    direct = tmp_path / "direct.npy"
    np.save(direct, y)
    ref = run(capsys, str(direct), "--rate-hz", str(RATE))
    np.testing.assert_allclose(res["adev"], ref["adev"], rtol=1e-6)
    with pytest.raises(ValueError, match="--scale-factor"):
        run(capsys, str(path), "--dataset", "/entry/track/frequency")


def test_table_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "r.npy"
    np.save(path, rate_series(seed=7))
    args = argparse.Namespace(
        input=str(path),
        rate_hz=RATE,
        column=None,
        dataset=None,
        units=None,
        scale_factor=None,
        confidence=0.683,
        taus="octave",
        json=False,
    )
    assert cmd_allan(args) == 0
    text = capsys.readouterr().out
    assert "ARW N" in text and "bias instability B" in text and "weighted fit" in text
    assert "tau_s" in text and len([ln for ln in text.splitlines() if ln.strip()]) > 15


# ----------------------------------------------------------------------------- bad inputs
def test_bad_inputs_raise_clear_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nope.csv"
    with pytest.raises(StationConfigError, match="file not found") as exc:
        run(capsys, str(missing))
    assert exc.value.file == str(missing) and exc.value.key == "INPUT"

    good = tmp_path / "two.csv"
    y = rate_series(n=2000, seed=8)
    np.savetxt(good, np.column_stack([y, y]), delimiter=",", header="a,b", comments="")
    with pytest.raises(StationConfigError, match=r"no such column \(available: 'a', 'b'\)"):
        run(capsys, str(good), "--column", "c", "--rate-hz", "10")
    with pytest.raises(StationConfigError, match="choose one with --column"):
        run(capsys, str(good), "--rate-hz", "10")
    with pytest.raises(StationConfigError, match="no sample rate"):
        run(capsys, str(good), "--column", "a")

    short = tmp_path / "short.npy"
    np.save(short, np.ones(5))
    with pytest.raises(StationConfigError, match="too short: 5 sample"):
        run(capsys, str(short), "--rate-hz", "10")

    nan = tmp_path / "nan.csv"
    nan.write_text("rate\n" + "\n".join(["1.0"] * 20 + ["nan"] + ["2.0"] * 20) + "\n")
    with pytest.raises(StationConfigError, match=r"1 non-finite value.*sample 20"):
        run(capsys, str(nan), "--rate-hz", "10")

    text = tmp_path / "words.csv"
    text.write_text("rate\n1\n2\nthree\n")
    with pytest.raises(StationConfigError, match="non-numeric value 'three'") as exc:
        run(capsys, str(text), "--rate-hz", "10")
    assert exc.value.key == "line 4"

    jitter = tmp_path / "jitter.csv"
    t = np.cumsum(np.random.default_rng(0).uniform(0.5, 1.5, 100))
    np.savetxt(jitter, np.column_stack([t, y[:100]]), delimiter=",", header="time,r", comments="")
    with pytest.raises(StationConfigError, match="not uniform"):
        run(capsys, str(jitter))

    h5 = tmp_path / "x.h5"
    with h5py.File(h5, "w") as f:
        f.create_dataset("a/b", data=y)
    with pytest.raises(StationConfigError, match="no such dataset") as exc:
        run(capsys, str(h5), "--dataset", "/entry/track/frequency", "--rate-hz", "10")
    assert "/a/b" in str(exc.value)
    with pytest.raises(StationConfigError, match="no sample rate"):
        run(capsys, str(h5), "--dataset", "/a/b")

    fake = tmp_path / "fake.h5"
    fake.write_text("not hdf5")
    with pytest.raises(StationConfigError, match="not a readable HDF5 file"):
        run(capsys, str(fake), "--rate-hz", "10")

    npy = tmp_path / "ok.npy"
    np.save(npy, y)
    with pytest.raises(ValueError, match="--confidence"):
        run(capsys, str(npy), "--rate-hz", "10", "--confidence", "1.0")
    with pytest.raises(ValueError, match="--rate-hz"):
        run(capsys, str(npy), "--rate-hz", "-3")
    with pytest.raises(ValueError, match="--scale-factor"):
        run(capsys, str(npy), "--rate-hz", "10", "--units", "hz")


def test_load_series_api(tmp_path: Path) -> None:
    path = tmp_path / "s.csv"
    np.savetxt(path, np.column_stack([np.arange(100) * 0.1, np.arange(100.0)]), delimiter=",",
               header="time_s,omega", comments="")  # fmt: skip
    loaded = load_series(path)
    assert loaded.rate_hz == pytest.approx(10.0)
    assert loaded.values.size == 100 and loaded.source == "column 'omega'"
