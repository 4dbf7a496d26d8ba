"""Driver of the HF2TA current amplifier on an HF2LI ZCtrl port (nodes ``zctrls/z/tamp``).

It talks through its HF2LI's session, so it shares the HF2LI's link handling: reads are
retried on link failures (bounded, with backoff on the station clock), writes are not (see
:mod:`drivers.zurich._hf2li`); errors name ``hf2ta`` and the node.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from typing import Any

from drivers.zurich._hf2li import HF2LI, link_failure
from drivers.zurich._types import TASettings
from labgyro.core import InstrumentError

__all__ = ["HF2TA"]

CURRENT_GAINS_V_PER_A = tuple(10.0**k for k in range(2, 9))  # 100 V/A ... 100 MV/A
VOLTAGE_GAINS = (1, 10)
N_CHANNELS = 2
#: A channel's nodes, as :meth:`HF2TA.settings` reads them.
_CHANNEL_NODES = ("currentgain", "voltagegain", "dc", "offset")

_log = logging.getLogger(__name__)


class HF2TA:
    """The two-channel transimpedance amplifier, configured through the HF2LI.

    Parameters
    ----------
    hf2 : HF2LI
        The lock-in it is plugged into.
    zctrl : int
        ZCtrl port (0 or 1).
    """

    def __init__(self, hf2: HF2LI, zctrl: int = 0, *, name: str = "hf2ta") -> None:
        if zctrl not in (0, 1):
            raise ValueError(f"ZCtrl port must be 0 or 1, got {zctrl}")
        self.hf2 = hf2
        self.zctrl = zctrl
        self.name = name
        what = f"zctrls/{zctrl}/tamp/available"
        try:
            available = hf2._read(what, lambda: int(self._node.available()) == 1)
        except InstrumentError as exc:
            raise InstrumentError(name, what, exc.reason) from exc
        if not available:
            raise InstrumentError(
                name, f"zctrls/{zctrl}/tamp/available", "no HF2TA connected on this ZCtrl port"
            )

    @property
    def _node(self) -> Any:
        """The ``tamp`` node tree (looked up afresh: a reconnection replaces the device)."""
        return self.hf2.device.zctrls[self.zctrl].tamp

    def configure(
        self,
        channel: int,
        *,
        current_gain_v_per_a: float,
        voltage_gain: int = 1,
        dc: bool = False,
        offset_v: float = 0.0,
    ) -> TASettings:
        """Set one channel's current gain (a decade, 100 V/A to 100 MV/A), voltage gain
        (1 or 10), AC/DC mode and output offset; returns the read-back settings."""
        if channel not in range(N_CHANNELS):
            raise ValueError(f"HF2TA channel must be 0 or 1, got {channel}")
        gain = float(current_gain_v_per_a)
        if not any(math.isclose(gain, g, rel_tol=1e-9) for g in CURRENT_GAINS_V_PER_A):
            raise ValueError(
                f"HF2TA current gain must be one of {[int(g) for g in CURRENT_GAINS_V_PER_A]} "
                f"V/A, got {current_gain_v_per_a}"
            )
        if voltage_gain not in VOLTAGE_GAINS:
            raise ValueError(f"HF2TA voltage gain must be 1 or 10, got {voltage_gain}")
        if not (math.isfinite(offset_v) and abs(offset_v) <= 1.0):
            raise ValueError(f"HF2TA offset must be within ±1 V, got {offset_v}")
        p = f"zctrls/{self.zctrl}/tamp/{channel}"
        try:
            self.hf2.set_in_one_call(
                p,
                [
                    (p + "/currentgain", round(gain)),
                    (p + "/voltagegain", int(voltage_gain)),
                    (p + "/dc", int(dc)),
                    (p + "/offset", float(offset_v)),
                ],
            )
        except InstrumentError as exc:
            raise InstrumentError(self.name, exc.command, exc.reason) from exc
        return self.settings(channel)

    def settings(self, channel: int) -> TASettings:
        """Read a channel back (a retried read)."""

        def read() -> TASettings:
            ch = self._node[channel]
            return TASettings(
                channel=channel,
                current_gain_v_per_a=float(ch.currentgain()),
                voltage_gain=int(ch.voltagegain()),
                dc=int(ch.dc()) == 1,
                offset_v=float(ch.offset()),
            )

        base = f"zctrls/{self.zctrl}/tamp"
        try:  # the four nodes in one data-server call (node by node where refused)
            return self.hf2._read_back(
                f"{base}/{channel}",
                [f"{base}/{channel}/{n}" for n in _CHANNEL_NODES],
                lambda values: _settings_from(base, channel, values),
                read,
            )
        except InstrumentError as exc:
            raise InstrumentError(self.name, exc.command, exc.reason) from exc

    def transimpedance_v_per_a(self, channel: int) -> float:
        """Total gain R × G of a channel (V/A)."""
        return self.settings(channel).transimpedance_v_per_a

    def snapshot(self) -> dict[str, Any]:
        """Both channels, in plain types: their eight nodes read in one data-server call
        (:meth:`HF2LI.read_leaf_values`, as the HF2LI's snapshot reads its own) and converted
        as :meth:`settings` converts them; node by node through :meth:`settings` when that
        call is refused or its answer lacks a node (a lost link raises at once)."""
        try:
            channels = self._channels_in_one_read()
        except InstrumentError as exc:
            cause = exc.__cause__
            if isinstance(cause, Exception) and link_failure(cause) is not None:
                raise InstrumentError(self.name, exc.command, exc.reason) from exc
            _log.warning("%s: one-call snapshot refused, reading node by node (%s)", self.name, exc)
            channels = None
        if channels is None:
            channels = {str(c): vars(self.settings(c)) for c in range(N_CHANNELS)}
        return {"zctrl": self.zctrl, "channels": channels}

    def snapshot_per_node(self) -> dict[str, Any]:
        """:meth:`snapshot` read node by node through :meth:`settings` (the fallback)."""
        channels = {str(c): vars(self.settings(c)) for c in range(N_CHANNELS)}
        return {"zctrl": self.zctrl, "channels": channels}

    def _channels_in_one_read(self) -> dict[str, dict[str, Any]] | None:
        base = f"zctrls/{self.zctrl}/tamp"
        rel = [f"{base}/{c}/{n}" for c in range(N_CHANNELS) for n in _CHANNEL_NODES]
        values = self.hf2.read_leaf_values(rel, f"{base} snapshot")
        if values is None:
            return None
        return {str(c): vars(_settings_from(base, c, values)) for c in range(N_CHANNELS)}


def _settings_from(base: str, channel: int, values: Mapping[str, Any]) -> TASettings:
    """A channel's settings from its node values (converted as :meth:`HF2TA.settings`)."""
    p = f"{base}/{channel}/"
    return TASettings(
        channel=channel,
        current_gain_v_per_a=float(values[p + "currentgain"]),
        voltage_gain=int(values[p + "voltagegain"]),
        dc=int(values[p + "dc"]) == 1,
        offset_v=float(values[p + "offset"]),
    )
