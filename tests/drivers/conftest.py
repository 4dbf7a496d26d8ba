"""Fixtures of the driver tests: the HF2LI driver over a simulated bench's connection.

In the spirit of PyMeasure's ``expected_protocol``: the connection logs every call it gets
(``conn.calls``), so a test clears the log, calls one driver method and compares the node
writes it produced with the exact list expected.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import pytest
from zhinst.toolkit import Session

from drivers.zurich import HF2LI
from sim_backend import SimBench, SimHF2Connection

Write = tuple[str, Any]


@dataclass
class DriverRig:
    """A simulated bench, its logged connection, the toolkit session and the driver."""

    bench: SimBench
    conn: SimHF2Connection
    session: Session
    hf2: HF2LI

    def clear(self) -> None:
        """Forget the calls logged so far."""
        self.conn.calls.clear()

    def set_calls(self) -> list[tuple[str, tuple[Any, ...]]]:
        """Every logged call that writes (set, transaction, syncSet)."""
        return [c for c in self.conn.calls if c[0] in ("set", "syncSet")]

    def transactions(self) -> list[list[Write]]:
        """Node writes grouped by the call that carried them (one list per call)."""
        out: list[list[Write]] = []
        for name, args in self.set_calls():
            if name == "set" and len(args) == 1:
                out.append([(str(p), v) for p, v in args[0]])
            else:
                out.append([(str(args[0]), args[1])])
        return out

    def writes(self) -> list[Write]:
        """Every node write, in order, relative to the device (``sigouts/0/on``)."""
        prefix = f"/{self.bench.hf2_serial}/"
        return [(p.removeprefix(prefix), v) for t in self.transactions() for p, v in t]


@pytest.fixture
def drv() -> DriverRig:
    """HF2LI driver (options PLL and PID required) on a cantilever-1 bench, seed 0."""
    return make_rig()


def make_rig() -> DriverRig:
    """The :func:`drv` rig, for a test that needs a second, identical one."""
    bench = SimBench(("cantilever-1",), seed=0)
    bench.hf2.accept_unsimulated_loops = True  # these tests check node writes, not loops
    conn = bench.hf2_connection()
    session = Session("localhost", connection=conn)
    hf2 = HF2LI(session, bench.hf2_serial, clock=bench.clock, required_options=("PLL", "PID"))
    return DriverRig(bench, conn, session, hf2)
