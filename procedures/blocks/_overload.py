"""The HF2 input overload as a procedure reports it: which input, at which drive.

One mechanism for every procedure that reads an HF2 input: the driver reads the input's
latched ADC-clip flag (``status/flags/adcclip/<i>``) around every read of that input —
:meth:`~drivers.zurich.HF2LI.record`, the sweeps, and :meth:`~drivers.zurich.HF2LI.check_inputs`
for a step that reads it otherwise (a PLL's lock flag) — and raises
:class:`~labgyro.core.InstrumentError` on ``sigins/<i>``; :func:`overload_guard` (and its
one-probe form :func:`overload_context`) around the block re-raises it with the drive at the
die, so that the run fails with what to change, never a fit of clipped samples. A recording
with suspenders (:class:`~procedures.blocks.LockGuard`) turns the driver's check off and
suspends on the same flag instead.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager

from labgyro.core import InstrumentError
from labgyro.station import Station

__all__ = ["overload_context", "overload_guard"]


@contextmanager
def overload_context(station: Station, output: int, input: int) -> Iterator[None]:
    """Re-raise an input overload of the block as "HF2 input N overloaded at V Vpp drive"
    (``input`` read, driven from ``output``)."""
    with overload_guard(station, {input: output}):
        yield


@contextmanager
def overload_guard(station: Station, outputs_by_input: Mapping[int, int]) -> Iterator[None]:
    """:func:`overload_context` for a block reading several inputs.

    Parameters
    ----------
    station : Station
        The bench (its HF2 driver, the Tabor gains of its outputs).
    outputs_by_input : Mapping[int, int]
        Signal input (0-based) → the signal output whose drive it reads; the message names
        the overloaded input's drive (the first output's when the input is not listed).
    """
    try:
        yield
    except InstrumentError as exc:
        if not exc.command.startswith("sigins/"):
            raise
        try:
            inp = int(exc.command.split("/")[1])
        except (IndexError, ValueError):
            inp = next(iter(outputs_by_input), 0)
        output = outputs_by_input.get(inp, next(iter(outputs_by_input.values()), 0))
        raise InstrumentError(
            exc.instrument,
            exc.command,
            f"HF2 input {inp + 1} overloaded at {_drive(station, output)}: lower the drive or "
            f"raise the input range ({exc.reason})",
        ) from exc


def _drive(station: Station, output: int) -> str:
    """The drive at the die from ``output``: "V Vpp drive" (its bias too when the AC is
    off: a free decay's current is the bias times the motion)."""
    try:
        out = station.hf2.output_settings(output)
        gain = station.config.drive_gain_v_per_v(output)
    except (InstrumentError, RuntimeError, ValueError):
        return "an unknown drive"
    text = f"{2.0 * out.amplitude_vpk * gain:.3g} Vpp drive"
    if out.amplitude_vpk == 0.0 and out.offset_v != 0.0:
        text += f" ({out.offset_v * gain:.3g} V bias)"
    return text
