"""Run a script written for a real HF2 on the simulated bench, changing only the connection.

Zurich Instruments' example scripts open their own session: ``zhinst.utils.
create_api_session`` asks ``zhinst.core.ziDiscovery`` where the device is and makes a
``zhinst.core.ziDAQServer(host, port, api_level)``. :func:`hf2_connection_for_scripts`
hands them the bench's connection instead, for as long as the ``with`` block lasts::

    bench = SimBench()
    with hf2_connection_for_scripts(bench.hf2, speed=10.0):
        example_sweeper.run_example("dev1234", hf2=True, plot=False)

Nothing else of ``zhinst`` is replaced: the toolkit, ``zhinst.utils`` and the script run as
published. The simulated device is an HF2LI whose signal output 1 drives a die and whose
input 1 reads its current through the HF2TA, where the examples assume a BNC cable.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from sim_backend.zi._client import CLIENT_SPEED
from sim_backend.zi._hf2 import SimHF2LI
from sim_backend.zi._server import SimHF2Connection

__all__ = ["SimDiscovery", "hf2_connection_for_scripts"]


class SimDiscovery:
    """``zhinst.core.ziDiscovery`` that finds the simulated HF2LI on the local HF2 server."""

    def __init__(self, hf2: SimHF2LI) -> None:
        self._hf2 = hf2

    def find(self, serial: str) -> str:
        """The device id, or the error the real discovery raises."""
        if serial.lower() != self._hf2.serial:
            raise RuntimeError(f"ZIAPINotFoundException: device {serial} not found")
        return self._hf2.serial

    def get(self, serial: str) -> dict[str, Any]:
        """Discovery properties of the simulated HF2LI."""
        self.find(serial)
        return {
            "deviceid": self._hf2.serial.upper(),
            "devicetype": "HF2LI",
            "serveraddress": "127.0.0.1",
            "serverport": 8005,
            "interfaces": ["USB"],
            "connected": [],
            "available": True,
            "discoverable": True,
            "owner": "",
            "status": "",
            "options": list(self._hf2.options),
            "apilevel": 1,
            "serverversion": "26.07",
        }

    def findAll(self) -> list[str]:
        """Every device visible: the simulated one."""
        return [self._hf2.serial]

    def setDebugLevel(self, level: int) -> None:
        """Kept for API compatibility."""


@contextmanager
def hf2_connection_for_scripts(
    hf2: SimHF2LI, speed: float = CLIENT_SPEED
) -> Iterator[list[SimHF2Connection]]:
    """Within the block, ``zhinst.core.ziDAQServer(...)`` and ``ziDiscovery()`` reach ``hf2``.

    Each ``ziDAQServer(...)`` gives a new client connection at ``speed``; the list yielded
    collects them (for the caller's checks). The HF2 server's port is 8005: a script that
    asks for another port finds no server there; any API level is answered at level 1 (the
    HF2 server's), so a script for another instrument stops where the HF2's node tree or
    device type stops it.
    """
    import zhinst.core

    made: list[SimHF2Connection] = []

    def server(host: str = "localhost", port: int = 8005, api_level: int = 1, **_: Any) -> Any:
        if int(port) != 8005:
            raise RuntimeError(f"ZIAPIException: no data server on {host}:{port} (HF2: 8005)")
        del api_level  # the HF2 server answers at level 1 whatever is asked
        conn = SimHF2Connection(hf2, host=host, port=int(port), speed=speed)
        made.append(conn)
        return conn

    saved = (zhinst.core.ziDAQServer, zhinst.core.ziDiscovery)
    zhinst.core.ziDAQServer = server  # type: ignore[assignment,misc]
    zhinst.core.ziDiscovery = lambda: SimDiscovery(hf2)  # type: ignore[assignment,misc,return-value]
    try:
        yield made
    finally:
        zhinst.core.ziDAQServer, zhinst.core.ziDiscovery = saved  # type: ignore[misc]
