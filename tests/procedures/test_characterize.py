"""procedures.run_characterize's resume: which steps are kept, resumed in place or run again
(the earlier file kept aside), and the index it reads (refused before anything is written)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from labgyro.core import SimClock, StationConfigError
from labgyro.run import Run
from procedures import CharacterizeConfig, read_characterize_index
from procedures._characterize import CharacterizeOutcome, _again, _kept, _write_index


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
