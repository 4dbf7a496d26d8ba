"""The HF2 input overload as a procedure reports it: which input, at which drive.

The driver raises :class:`~labgyro.core.InstrumentError` on ``sigins/<i>`` when an input
clipped during a sweep or a recording (its ``status/flags/adcclip`` flag); the blocks re-raise
it with the drive at the die, so that the run fails with what to change, never a fit of
clipped samples.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from labgyro.core import InstrumentError
from labgyro.station import Station

__all__ = ["overload_context"]


@contextmanager
def overload_context(station: Station, output: int, input: int) -> Iterator[None]:
    """Re-raise an input overload of the block as "HF2 input N overloaded at V Vpp drive"."""
    try:
        yield
    except InstrumentError as exc:
        if not exc.command.startswith("sigins/"):
            raise
        try:
            out = station.hf2.output_settings(output)
            gain = station.config.drive_gain_v_per_v(output)
            drive = f"{2.0 * out.amplitude_vpk * gain:.3g} Vpp drive"
        except (InstrumentError, RuntimeError, ValueError):
            drive = "an unknown drive"
        raise InstrumentError(
            exc.instrument,
            exc.command,
            f"HF2 input {input + 1} overloaded at {drive}: lower the drive or raise the input "
            f"range ({exc.reason})",
        ) from exc
