"""Every command line printed in README.md is run on the simulated bench; its exit code checked.

The commands come from the README itself, read at collection time: every line of its fenced
``bash``/``sh``/``console`` code blocks (``&&`` splits a line into commands), and the first
column of its ``## Commands`` table. A new README row is therefore picked up by this test
without editing it. Each command is made runnable the same way:

* optional groups ``[...]`` are left out (the command runs in its minimal form);
* placeholders are replaced by the documented values of :data:`PLACEHOLDERS` (``ID`` a catalog
  die, ``FILE.h5`` a run file that an earlier command, ``labgyro run sweep``, produced ...);
  a placeholder not listed there fails the test;
* ``labgyro`` runs as ``labgyro.cli.main(argv)`` — what the installed entry point calls —
  in this process, in a temporary working directory (the ``runs/`` files go there), with
  its exit code and stdout checked: no README command needs a process boundary (the
  installed script itself is run by ``tests/e2e/test_cli.py::
  test_the_installed_entry_point_runs``), and a fresh interpreter per command paid its
  imports and the simulator's kernel loads again. ``python`` commands run as this
  interpreter in a subprocess (a script's own process, as printed).

A command that cannot be run here must be listed in :data:`UNRUNNABLE` with its reason; the
test fails on a row that it cannot run and that is not listed, and on a listed row that is no
longer in the README. Commands that take long may get documented shortening flags, only those
of :data:`SHORTENED` (each with its reason); the README's first command is run as printed.

Each command is one test case (parametrized), independent of the others, so that
pytest-xdist spreads them over its workers (``-n auto``).
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from tests.e2e.inprocess import labgyro_in_process
from tests.shared import once_per_session

REPO = Path(__file__).resolve().parents[2]
README = REPO / "README.md"

#: Placeholder -> its value (``{tmp}``: the case's directory; ``{file}``: a run file of
#: ``labgyro run sweep --sim --device cantilever-1``; ``{csv}``: a frequency series).
PLACEHOLDERS: dict[str, str] = {
    "ID": "cantilever-1",
    "T": "5",  # --duration-s of track: 5 lab seconds
    "FILE.h5": "{file}",
    "RUN.h5": "{file}",
    "INPUT": "{csv}",
    # a folder of run files: the case's runs/, holding a copy of {file} (empty for a campaign)
    "DIR": "{tmp}/runs",
    "DIR|GLOB": "{tmp}/runs",
    "PATH": "{tmp}/export",
    "csv|parquet|netcdf": "csv",
    "N": "2",  # dies of a campaign
    "STEP": "ringdown",  # its one step (seconds per die)
    "...": "",
}

#: Commands (after substitution, minimal form) that cannot run here, and why.
UNRUNNABLE: dict[str, str] = {
    "pip install '.[test]'": "installs into the environment this test runs in (done by CI)",
    "python -m pytest -q": "the test suite itself (this test is part of it)",
    "labgyro run PROCEDURE --station bench.yaml --device cantilever-1": (
        "a real bench's station file; the same commands run with --sim here"
    ),
    "labgyro sim serve": "serves until stopped; tests/e2e/test_sim_serve.py runs it",
    "python -m benchmarks": "minutes of measurements; run by CI's benchmark job",
    "labgyro characterize --sim --resume {tmp}/runs": (
        "resumes a killed characterize of its folder; tests/e2e/test_adversarial_resume.py::"
        "test_characterize_resume_keeps_completed_steps_and_resumes_the_killed_one kills one "
        "mid-step and resumes it"
    ),
    "labgyro campaign --resume {tmp}/runs": (
        "resumes the campaign of the row above, in its folder; tests/e2e/test_campaign_cli.py "
        "SIGKILLs a real campaign mid-die and resumes it "
        "(test_resume_skips_the_completed_dies_and_ends_with_the_uninterrupted_table)"
    ),
}

#: Command prefix -> (flags appended, why). Only documented flags of the same command.
SHORTENED: dict[str, tuple[tuple[str, ...], str]] = {
    "labgyro run rate-table --sim --device cantilever-1 --mismatch-hz 0 --drive circular": (
        ("--rates", "0,1500,0,-1500,0"),
        "the full 25-step cycle costs over a minute of CPU; 5 steps reach the same ±1500 deg/s",
    ),
    "labgyro run rate-table --sim --device cantilever-1": (
        ("--rates", "0,1500,0,-1500,0"),
        "5 steps instead of 25, the same full scale",
    ),
    "labgyro run thermal --sim": (
        ("--temps", "22", "60", "110", "--dwell-min", "5", "--points", "41"),
        "3 plateaus of 5 min instead of 10 of 25 min (lab time), the same range; fine sweeps "
        "of 41 points instead of 121 (a third of the CPU, the fits on the truth alike)",
    ),
    "labgyro watch": (("--duration-s", "2"), "serves until stopped: 2 s of serving the page"),
    "labgyro run zero-rate --sim --device cantilever-1 --watch": (
        ("--watch-port", "0", "--duration-s", "30"),
        "any free port (the default one may be taken by a parallel test); a 30 s record",
    ),
    "labgyro campaign --sim": (("--workers", "1"), "one local Dask worker (the suite's CPU)"),
    "labgyro run zero-rate --sim --device cantilever-1": (
        ("--duration-s", "120"),
        "a 120 s record instead of the default (up to 3 h of lab time)",
    ),
}

#: Sub-commands run in this process through ``labgyro.cli.main`` (the entry point's own
#: function): every one the README prints. ``campaign``: its LocalCluster's worker is a
#: process of its own either way, and the campaign's client is closed when it ends
#: (tests/e2e/test_campaign_cli.py runs its reference campaign in process the same way; the
#: suite's autouse fixture checks that no dask setting is left). ``watch`` and ``--watch``:
#: the live page's server is a daemon thread, shut down and closed when the command returns.
#: A folder's ``analyze`` here holds one run file, which is analysed without Dask.
#: ``characterize``: the README's first command, as printed (no shortening flags), the same
#: ``main`` call as the installed ``labgyro`` script makes (which test_cli.py runs).
IN_PROCESS = frozenset({"devices", "run", "characterize", "allan", "analyze", "report", "runs",
                        "summary", "export", "campaign", "watch"})  # fmt: skip


def _in_process(words: list[str]) -> bool:
    return words[0] == "labgyro" and words[1] in IN_PROCESS


def _run_main(words: list[str], cwd: Path) -> tuple[int, str, str]:
    """``labgyro.cli.main(words[1:])`` in ``cwd``: (exit code, stdout, stderr)."""
    proc = labgyro_in_process(*words[1:], cwd=cwd)
    return proc.returncode, proc.stdout, proc.stderr


#: Exit code each command must end with.
EXPECTED_EXIT = 0


@dataclass(frozen=True)
class ReadmeCommand:
    """One command line of the README, as printed and as run."""

    printed: str
    minimal: str
    first: bool


def _code_block_commands(text: str) -> list[str]:
    cmds: list[str] = []
    for lang, body in re.findall(r"^```(\w*)\n(.*?)^```", text, flags=re.M | re.S):
        if lang not in ("bash", "sh", "console", "shell"):
            continue
        for line in body.splitlines():
            line = line.split("  #", 1)[0].strip().removeprefix("$ ")
            if line:
                cmds.extend(part.strip() for part in line.split("&&"))
    return cmds


def _table_commands(text: str) -> list[str]:
    section = text.split("## Commands", 1)[1].split("\n## ", 1)[0]
    cmds: list[str] = []
    for line in section.splitlines():
        if not line.startswith("| `"):
            continue
        first_cell = re.split(r"(?<!\\)\|", line)[1]
        m = re.search(r"`([^`]+)`", first_cell)
        if m:
            cmds.append(m.group(1).replace("\\|", "|"))
    return cmds


def _minimal(cmd: str) -> str:
    """``cmd`` without its optional ``[...]`` groups, placeholders substituted."""
    prev = None
    while prev != cmd:
        prev, cmd = cmd, re.sub(r"\s+\[[^\[\]]*\]", "", cmd)
    words = [PLACEHOLDERS.get(w, w) for w in cmd.split()]
    return " ".join(w for w in words if w)


def readme_commands() -> list[ReadmeCommand]:
    """Every command of the README, in order, each once."""
    text = README.read_text(encoding="utf-8")
    seen: dict[str, ReadmeCommand] = {}
    first = True
    for printed in _code_block_commands(text) + _table_commands(text):
        minimal = _minimal(printed)
        if minimal not in seen:
            runnable = minimal not in UNRUNNABLE
            seen[minimal] = ReadmeCommand(printed, minimal, first and runnable)
            first = first and not runnable
    return list(seen.values())


COMMANDS = readme_commands()
RUNNABLE = [c for c in COMMANDS if c.minimal not in UNRUNNABLE]


def _unknown_placeholders(minimal: str) -> list[str]:
    return [w for w in minimal.split() if re.fullmatch(r"[A-Z][A-Z0-9_]*(\.h5)?|\.\.\.", w)]


def test_the_readme_lists_commands_and_every_unrunnable_one_is_listed_with_a_reason() -> None:
    minimal = {c.minimal for c in COMMANDS}
    assert len(COMMANDS) >= 15, [c.printed for c in COMMANDS]
    stale = sorted(set(UNRUNNABLE) - minimal)
    assert not stale, f"UNRUNNABLE lists commands no longer in the README: {stale}"
    for c in RUNNABLE:
        unknown = _unknown_placeholders(c.minimal)
        assert not unknown, (
            f"README command {c.printed!r}: placeholder(s) {unknown} have no documented value "
            "(add them to PLACEHOLDERS, or the row to UNRUNNABLE with its reason)"
        )
    firsts = [c for c in COMMANDS if c.first]
    assert len(firsts) == 1 and firsts[0].minimal.startswith("labgyro "), firsts


@pytest.fixture(scope="session")
def run_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run file of an earlier README command (``labgyro run sweep``), for ``FILE.h5``
    (once per test session, in process: :func:`tests.shared.once_per_session`)."""

    def build(d: Path) -> None:
        rc, _out, err = _run_main(["labgyro", "run", "sweep", "--sim", "--device",
                                   "cantilever-1", "--quiet", "--out", str(d / "sweep.h5")],
                                  d)  # fmt: skip
        assert rc == 0, err[-2000:]

    return once_per_session(tmp_path_factory, "readme-run-file", build)[0] / "sweep.h5"


@pytest.fixture(scope="session")
def csv_series(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A rate series in deg/s with a time column (white rate noise, 10 Hz), for ``INPUT``."""
    d = tmp_path_factory.mktemp("readme-csv")
    rng = np.random.default_rng(1)
    t = np.arange(20000) / 10.0
    rate = 0.01 * rng.standard_normal(t.size)
    path = d / "series.csv"
    np.savetxt(
        path, np.column_stack([t, rate]), delimiter=",", header="time_s,rate_dps", comments=""
    )
    return path


def _argv(words: list[str]) -> list[str]:
    if words[0] == "labgyro":
        return [sys.executable, "-m", "labgyro.cli", *words[1:]]
    if words[0] == "python":
        return [sys.executable, *words[1:]]
    return words


def _run(words: list[str], cwd: Path, timeout_s: float = 900.0) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return subprocess.run(
        _argv(words), cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout_s
    )


def _shortening(cmd: ReadmeCommand) -> tuple[str, ...]:
    if cmd.first:
        return ()  # the README's first command runs as printed
    for prefix, (flags, _why) in SHORTENED.items():
        if cmd.minimal.startswith(prefix):
            return flags
    return ()


@pytest.mark.parametrize("cmd", RUNNABLE, ids=[c.minimal for c in RUNNABLE])
def test_readme_command_exits_0(
    cmd: ReadmeCommand, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    text = cmd.minimal.replace("{tmp}", str(tmp_path))
    if "{file}" in text:
        text = text.replace("{file}", str(request.getfixturevalue("run_file")))
    if "{csv}" in text:
        text = text.replace("{csv}", str(request.getfixturevalue("csv_series")))
    if not cmd.minimal.startswith("labgyro campaign"):
        runs = tmp_path / "runs"
        runs.mkdir()
        shutil.copy(request.getfixturevalue("run_file"), runs / "sweep.h5")
    words = shlex.split(text)
    if words[0] == "labgyro" and words[1:2] in (["run"], ["characterize"]):
        words.append("--quiet")  # progress off: the exit code is what is checked
    words += list(_shortening(cmd))
    if _in_process(words):
        rc, stdout, stderr = _run_main(words, tmp_path)
    else:
        # a wall-clock limit, generous: the bench is shared (the CPU is what the suite budgets)
        proc = _run(words, tmp_path, timeout_s=1200.0)
        rc, stdout, stderr = proc.returncode, proc.stdout, proc.stderr
    assert rc == EXPECTED_EXIT, (
        f"README command {cmd.printed!r} run as {' '.join(words)!r} exited {rc}:\n{stderr[-3000:]}"
    )
    assert stdout.strip(), f"{cmd.printed!r} printed nothing on stdout"


def test_the_first_command_is_the_sessions_first_test(request: pytest.FixtureRequest) -> None:
    """The README's first command, the suite's longest test, runs first
    (``tests/conftest.py``'s ``RUN_FIRST``): a worker that reached it last kept the other one
    idle for its whole length."""
    (first,) = [c for c in RUNNABLE if c.first]
    nodeid = f"tests/e2e/test_readme_commands.py::test_readme_command_exits_0[{first.minimal}]"
    ids = [item.nodeid for item in request.session.items]
    if nodeid not in ids:
        pytest.skip(f"{nodeid} not selected in this session")
    assert ids[0] == nodeid, ids[:3]
