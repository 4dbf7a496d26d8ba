"""A simulated IKA hot plate speaking NAMUR, on a TCP socket and a pseudo-terminal.

The device answers the protocol of reference/instruments.md ("Hot plate") from a
:class:`~sim_backend.ika.HotPlateThermal` on the shared clock. It is written from the
protocol, not from the driver: nothing here imports ``drivers``.

* Queries (reply ``"<value> <channel>"`` + CR LF): ``IN_NAME`` (bare name), ``IN_PV_1``
  (external probe, at the die), ``IN_PV_2`` (plate), ``IN_SP_1`` (setpoint, capped at the safety
  dial), ``IN_SP_3`` (safety dial). Values have one decimal.
* Writes, silently: ``OUT_SP_1 n`` (integer °C; a non-integer is ignored), ``START_1`` (the
  quirk: resets the setpoint to ``start_setpoint_c``), ``STOP_1``, ``RESET`` (heater off,
  watchdog off, watchdog error cleared), ``OUT_WD1@t`` (t = 20..1500 s).
* Watchdog mode 1, as a safety function on clock time: once armed, a gap of ``t`` seconds
  without any valid command switches the heater off at exactly ``last command + t`` (the cut-off
  is scheduled in the thermal model, so it happens even if nobody asks) and latches error
  ER 2: ``START_1`` is then ignored until ``RESET``.
* Unknown, lower-case or over-long lines (> 80 characters) are ignored, as are lines with
  non-ASCII bytes; each is recorded in :attr:`SimHotPlate.rejected`.
* Faults (:meth:`SimHotPlate.inject_fault`): ``"no_reply"`` (commands act, queries are not
  answered), ``"garbled"`` (replies corrupted: the high bit of the first byte set and the
  channel digit dropped), ``"drop"`` (the link is dead: TCP clients are disconnected, new
  ones are closed at once, everything received on the pty is discarded and not acted upon),
  ``"over_temperature"`` (the heater sticks on; the plate runs up at the rate limit until the
  safety circuit opens at the safety dial).

The server is one thread around a selector (no sleeps, no timers): everything time-dependent
is evaluated from the clock when a command arrives or a property is read.
"""

from __future__ import annotations

import contextlib
import os
import selectors
import socket
import threading
import tty
from collections.abc import Callable
from types import TracebackType
from typing import Literal

from labgyro.core import Clock, SimClock
from sim_backend.ika._thermal import HotPlateThermal

__all__ = ["FAULTS", "SimHotPlate"]

Fault = Literal["no_reply", "garbled", "drop", "over_temperature"]
FAULTS: tuple[str, ...] = ("no_reply", "garbled", "drop", "over_temperature")
MAX_LINE = 80
WATCHDOG_RANGE_S = (20, 1500)
ERROR_WATCHDOG = "ER 2"
ERROR_SAFETY = "over-temperature (safety circuit open)"


class _InvalidLineError(Exception):
    """A line the device ignores."""


class SimHotPlate:
    """A NAMUR hot plate on ``socket://127.0.0.1:PORT`` and on a pseudo-terminal.

    Parameters
    ----------
    clock : Clock, optional
        Shared clock (default: a new :class:`SimClock`); ignored when ``thermal`` is given.
    thermal : HotPlateThermal, optional
        The physics (default: ``HotPlateThermal(clock)`` with its default parameters).
    name : str
        ``IN_NAME`` reply.
    host, port : str, int
        TCP address to listen on (port 0: the system picks, see :attr:`port`).
    use_pty : bool
        Also serve on a pseudo-terminal (:attr:`pty_path` is the slave).
    start_setpoint_c : int or None
        Setpoint that ``START_1`` resets to (the quirk); None disables the quirk.
    watchdog_echo : bool
        Answer ``OUT_WD1@t`` with the time (``"t"``), as some firmware documents
        ("with watchdog time echo"); off by default, as the writes are silent.
    reply_end : bytes
        Terminator of replies (CR LF).
    """

    def __init__(
        self,
        clock: Clock | None = None,
        *,
        thermal: HotPlateThermal | None = None,
        name: str = "C-MAG HS7",
        host: str = "127.0.0.1",
        port: int = 0,
        use_pty: bool = True,
        start_setpoint_c: int | None = 0,
        watchdog_echo: bool = False,
        reply_end: bytes = b"\r\n",
    ) -> None:
        if thermal is None:
            thermal = HotPlateThermal(clock if clock is not None else SimClock())
        self.thermal = thermal
        self.clock: Clock = thermal.clock
        self.name = name
        self.start_setpoint_c = start_setpoint_c
        self.watchdog_echo = watchdog_echo
        self.reply_end = reply_end
        self._lock = threading.RLock()
        self._faults: set[str] = set()
        self._error: str | None = None
        self._watchdog_s: int | None = None
        self._wd_deadline_s: float | None = None
        self.received: list[tuple[float, bytes]] = []
        """Every complete line received and acted upon: (clock time, raw bytes)."""
        self.rejected: list[tuple[float, bytes]] = []
        """Lines ignored (unknown, malformed, too long, or received while dropped)."""
        self.replies: list[tuple[float, bytes]] = []
        """Every reply sent: (clock time, raw bytes)."""

        self._host = host
        self._req_port = port
        self._use_pty = use_pty
        self._sel: selectors.DefaultSelector | None = None
        self._listener: socket.socket | None = None
        self._clients: dict[int, socket.socket] = {}
        self._buffers: dict[int, bytearray] = {}
        self._pty_buffer = bytearray()
        self._master_fd: int | None = None
        self._slave_fd: int | None = None
        self.pty_path: str | None = None
        self.port: int = 0
        self._wake_r, self._wake_w = -1, -1
        self._thread: threading.Thread | None = None
        self._stopping = False
        self._drop_pending = False

    # ------------------------------------------------------------------ serving
    def start(self) -> SimHotPlate:
        """Open the listening socket (and the pty) and start the server thread."""
        if self._thread is not None:
            return self
        sel = selectors.DefaultSelector()
        lst = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        lst.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        lst.bind((self._host, self._req_port))
        lst.listen(8)
        lst.setblocking(False)
        self.port = int(lst.getsockname()[1])
        sel.register(lst, selectors.EVENT_READ, "listen")
        self._listener = lst
        if self._use_pty:
            master, slave = os.openpty()
            tty.setraw(slave)  # no echo, no CR/LF translation until a client configures it
            os.set_blocking(master, False)
            self._master_fd, self._slave_fd = master, slave
            self.pty_path = os.ttyname(slave)
            sel.register(master, selectors.EVENT_READ, "pty")
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        sel.register(self._wake_r, selectors.EVENT_READ, "wake")
        self._sel = sel
        self._stopping = False
        self._thread = threading.Thread(target=self._serve, name="sim-hotplate", daemon=True)
        self._thread.start()
        return self

    @property
    def url(self) -> str:
        """``socket://127.0.0.1:PORT`` for :func:`serial.serial_for_url`."""
        if not self.port:
            raise RuntimeError("server not started (call start())")
        return f"socket://{self._host}:{self.port}"

    def close(self) -> None:
        """Stop the server thread and close every socket and the pty."""
        thread, self._thread = self._thread, None
        if thread is None:
            return
        self._stopping = True
        self._wake()
        thread.join(timeout=5.0)
        for fd in (self._wake_r, self._wake_w, self._master_fd, self._slave_fd):
            if fd is not None and fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master_fd = self._slave_fd = None
        self._wake_r = self._wake_w = -1

    def __enter__(self) -> SimHotPlate:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _wake(self) -> None:
        if self._wake_w >= 0:
            with contextlib.suppress(OSError):
                os.write(self._wake_w, b"x")

    def _serve(self) -> None:
        sel = self._sel
        assert sel is not None
        try:
            while not self._stopping:
                for key, _ in sel.select():
                    kind = key.data
                    if kind == "wake":
                        with contextlib.suppress(OSError):
                            os.read(self._wake_r, 4096)
                    elif kind == "listen":
                        self._accept()
                    elif kind == "pty":
                        self._read_pty()
                    else:
                        self._read_client(int(kind))
                if self._drop_pending:
                    self._drop_pending = False
                    for fd in list(self._clients):
                        self._close_client(fd)
        finally:
            for fd in list(self._clients):
                self._close_client(fd)
            if self._listener is not None:
                self._listener.close()
                self._listener = None
            sel.close()

    def _accept(self) -> None:
        assert self._listener is not None and self._sel is not None
        try:
            conn, _ = self._listener.accept()
        except BlockingIOError:
            return
        if "drop" in self._faults:
            conn.close()
            return
        conn.setblocking(True)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        fd = conn.fileno()
        self._clients[fd] = conn
        self._buffers[fd] = bytearray()
        self._sel.register(conn, selectors.EVENT_READ, str(fd))

    def _close_client(self, fd: int) -> None:
        conn = self._clients.pop(fd, None)
        self._buffers.pop(fd, None)
        if conn is not None and self._sel is not None:
            with contextlib.suppress(KeyError, ValueError):
                self._sel.unregister(conn)
            conn.close()

    def _read_client(self, fd: int) -> None:
        conn = self._clients.get(fd)
        if conn is None:
            return
        try:
            data = conn.recv(4096)
        except OSError:
            data = b""
        if not data:
            self._close_client(fd)
            return
        quickack = getattr(socket, "TCP_QUICKACK", None)  # Linux: ACK at once, so a client's
        if quickack is not None:  # Nagle does not hold its next write for a delayed ACK
            with contextlib.suppress(OSError):
                conn.setsockopt(socket.IPPROTO_TCP, quickack, 1)

        def send(reply: bytes) -> None:
            try:
                conn.sendall(reply)
            except OSError:
                self._close_client(fd)

        self._feed(self._buffers[fd], data, send)

    def _read_pty(self) -> None:
        assert self._master_fd is not None
        try:
            data = os.read(self._master_fd, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:  # EIO when no slave is open: nothing to read
            return
        master = self._master_fd

        def send(reply: bytes) -> None:
            with contextlib.suppress(OSError):
                os.write(master, reply)

        self._feed(self._pty_buffer, data, send)

    def _feed(self, buf: bytearray, data: bytes, send: Callable[[bytes], None]) -> None:
        buf.extend(data)
        while True:
            nl = buf.find(b"\n")
            if nl < 0:
                if len(buf) > MAX_LINE:
                    self._reject(bytes(buf))
                    buf.clear()
                return
            raw = bytes(buf[: nl + 1])
            del buf[: nl + 1]
            reply = self.handle_line(raw)
            if reply is not None:
                send(reply)

    # ------------------------------------------------------------------ protocol core
    def _reject(self, raw: bytes) -> None:
        with self._lock:
            self.rejected.append((float(self.clock.now()), raw))

    def _service_watchdog(self, now: float) -> None:
        """Latch ER 2 when the watchdog deadline has passed (the heater went off then)."""
        if self._wd_deadline_s is not None and now >= self._wd_deadline_s:
            self._error = ERROR_WATCHDOG
            self._wd_deadline_s = None
            self._watchdog_s = None
            self.thermal.schedule_heater_off(None)

    def _feed_watchdog(self, now: float) -> None:
        if self._watchdog_s is not None:
            self._wd_deadline_s = now + self._watchdog_s
            self.thermal.schedule_heater_off(self._wd_deadline_s)

    def handle_line(self, raw: bytes | str) -> bytes | None:
        """Act on one received line and return the reply bytes (None: no reply).

        This is the whole protocol; the TCP and pty servers only frame lines.
        """
        if isinstance(raw, str):
            raw = raw.encode("latin-1")
        with self._lock:
            now = float(self.clock.now())
            if "drop" in self._faults:
                self.rejected.append((now, raw))
                return None
            try:
                text = raw.decode("ascii")
            except UnicodeDecodeError:
                self.rejected.append((now, raw))
                return None
            if len(text) > MAX_LINE or not text.endswith("\n"):
                self.rejected.append((now, raw))
                return None
            text = text.rstrip("\r\n").strip()
            try:
                reply = self._execute(text, now)
            except _InvalidLineError:
                self.rejected.append((now, raw))
                return None
            self.received.append((now, raw))
            if reply is None or "no_reply" in self._faults:
                return None
            out = reply.encode("ascii") + self.reply_end
            if "garbled" in self._faults:
                body = reply.rsplit(" ", 1)[0] if " " in reply else reply
                out = bytes([out[0] | 0x80]) + body[1:].encode("ascii") + self.reply_end
            self.replies.append((now, out))
            return out

    def _execute(self, text: str, now: float) -> str | None:
        """The reply text of a query, None for a (silent) write; invalid lines raise."""
        if not text or text != text.upper():
            raise _InvalidLineError(text)
        self._service_watchdog(now)
        parts = text.split()
        cmd, args = parts[0], parts[1:]
        th = self.thermal
        reply: str | None = None
        if args and cmd != "OUT_SP_1":
            raise _InvalidLineError(text)
        if cmd == "IN_NAME":
            reply = self.name
        elif cmd == "IN_PV_1":
            reply = f"{th.probe_reading_c():.1f} 1"
        elif cmd == "IN_PV_2":
            reply = f"{th.plate_reading_c():.1f} 2"
        elif cmd == "IN_SP_1":
            reply = f"{self.setpoint_c:.1f} 1"
        elif cmd == "IN_SP_3":
            reply = f"{th.safety_temp_c:.1f} 3"
        elif cmd == "OUT_SP_1":
            if len(args) != 1 or not args[0].lstrip("-").isdigit():
                raise _InvalidLineError(text)  # setpoints are integers
            th.set_setpoint(float(max(int(args[0]), 0)))
        elif cmd == "START_1":
            if self._error is None:
                if self.start_setpoint_c is not None:
                    th.set_setpoint(float(self.start_setpoint_c))
                th.heater_on()
        elif cmd == "STOP_1":
            th.heater_off()
        elif cmd == "RESET":
            th.heater_off()
            self._watchdog_s = None
            self._wd_deadline_s = None
            th.schedule_heater_off(None)
            if self._error == ERROR_WATCHDOG:
                self._error = None
            th.clear_cutoff_record()
            return None  # RESET disarms: no watchdog feed below
        elif cmd.startswith("OUT_WD1@"):
            t_text = cmd.removeprefix("OUT_WD1@")
            lo, hi = WATCHDOG_RANGE_S
            if not t_text.isdigit() or not lo <= int(t_text) <= hi:
                raise _InvalidLineError(text)
            self._watchdog_s = int(t_text)
            reply = t_text if self.watchdog_echo else None
        else:
            raise _InvalidLineError(text)
        self._feed_watchdog(now)
        return reply

    # ------------------------------------------------------------------ state and faults
    @property
    def setpoint_c(self) -> float:
        """The setpoint ``IN_SP_1`` reports (capped at the safety dial)."""
        return self.thermal.effective_setpoint_c

    @property
    def heating(self) -> bool:
        """True while the heater regulates (after watchdog and safety circuit)."""
        with self._lock:
            self._service_watchdog(float(self.clock.now()))
            return self.thermal.heating

    @property
    def error(self) -> str | None:
        """Latched error: ``"ER 2"`` (watchdog), over-temperature, or None."""
        with self._lock:
            self._service_watchdog(float(self.clock.now()))
            if self.thermal.safety_tripped_at_s is not None:
                return ERROR_SAFETY
            return self._error

    @property
    def watchdog_s(self) -> int | None:
        """Armed watchdog time, s (None: off)."""
        with self._lock:
            self._service_watchdog(float(self.clock.now()))
            return self._watchdog_s

    @property
    def faults(self) -> frozenset[str]:
        """Faults injected now."""
        return frozenset(self._faults)

    def inject_fault(self, kind: Fault) -> None:
        """Inject ``"no_reply"``, ``"garbled"``, ``"drop"`` or ``"over_temperature"``."""
        if kind not in FAULTS:
            raise ValueError(f"unknown fault {kind!r}; choose from {', '.join(FAULTS)}")
        with self._lock:
            self._faults.add(kind)
            if kind == "over_temperature":
                self.thermal.inject_over_temperature()
            if kind == "drop":
                self._drop_pending = True
                self._wake()

    def clear_fault(self, kind: Fault | None = None) -> None:
        """Remove one fault (or all). Clearing ``over_temperature`` repairs the heater and
        closes the safety circuit (as a power cycle would)."""
        with self._lock:
            kinds = list(self._faults) if kind is None else [kind]
            for k in kinds:
                self._faults.discard(k)
                if k == "over_temperature":
                    self.thermal.clear_over_temperature()
                    self.thermal.reset_safety_circuit()
