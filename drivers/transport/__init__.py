"""One transport layer for the line-protocol instruments (Soloist, IKA hot plate, N9010A).

* :class:`LineTransport`: the narrow interface (open/close, write a line, read a line
  within a timeout, discard stale input; :func:`query_line` = write + read), implemented by
  :class:`TcpTransport` (a socket) and :class:`SerialTransport` (pyserial: serial ports,
  ``socket://`` URLs, ptys). :class:`VisaTransport` is the same shape, in text, over one
  pyvisa resource (pyvisa stays the VISA layer).
* :class:`LinkError`, :class:`ReplyError`, :class:`TransportTimeout`: the shared bases of
  every vendor's link, reply and timeout errors (all :class:`~labgyro.core.InstrumentError`).
* :func:`retry_query`: the retry of an idempotent query, on :func:`labgyro.core.retry`.
  Commands that change an instrument's state are never retried.
"""

from drivers.transport._errors import QUERY_RETRY_ON, LinkError, ReplyError, TransportTimeout
from drivers.transport._line import LineTransport, query_line
from drivers.transport._retry import AttemptsNote, retry_query
from drivers.transport._serial import PortFactory, SerialPort, SerialTransport
from drivers.transport._tcp import TcpTransport
from drivers.transport._visa import VisaTransport

__all__ = [
    "QUERY_RETRY_ON",
    "AttemptsNote",
    "LineTransport",
    "LinkError",
    "PortFactory",
    "ReplyError",
    "SerialPort",
    "SerialTransport",
    "TcpTransport",
    "TransportTimeout",
    "VisaTransport",
    "query_line",
    "retry_query",
]
