"""A threaded TCP server of LF-terminated command lines, for the simulated instruments.

The simulated Soloist (ASCII) and the simulated EXA (SCPI) differ only in what a line means;
accepting connections, reading lines, closing cleanly are this one class. A subclass sets
``name`` and implements :meth:`LineServer._handle` (return False to drop the connection).
The server never sleeps: every state it answers with is a function of the bench clock.
"""

from __future__ import annotations

import contextlib
import socket
import threading
from types import TracebackType
from typing import Self

__all__ = ["LineServer", "close_socket"]

#: Linux TCP_QUICKACK: acknowledge at once (no delayed-ACK stall of write-write-read).
_QUICKACK: int | None = getattr(socket, "TCP_QUICKACK", None)


def close_socket(sock: socket.socket) -> None:
    """Shut down and close, ignoring a peer that is already gone."""
    with contextlib.suppress(OSError):
        sock.shutdown(socket.SHUT_RDWR)
    with contextlib.suppress(OSError):
        sock.close()


class LineServer:
    """Listen on ``host:port`` (port 0: the OS chooses), one thread per connection."""

    name = "sim-line-server"
    recv_bytes = 4096
    quickack = False
    #: A connection's receive timeout (s), after which its thread looks at the stop flag;
    #: None: a blocking receive (one system call per line instead of a poll and a receive,
    #: and no wake-up every 50 ms), which :meth:`close` still ends: it shuts every
    #: connection down, and a receive on a shut-down socket returns at once.
    recv_timeout_s: float | None = 0.05

    def _init_server(self, host: str, port: int) -> None:
        self._host = host
        self._port = int(port)
        self.connections = 0
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._listener: socket.socket | None = None
        self._threads: list[threading.Thread] = []
        self._clients: list[socket.socket] = []

    def start(self) -> Self:
        """Listen and serve (connections one after another or at once); returns self."""
        if self._listener is not None:
            return self
        self._stop.clear()
        lst = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        lst.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        lst.bind((self._host, self._port))
        lst.listen(4)
        lst.settimeout(0.05)
        self._listener = lst
        th = threading.Thread(target=self._accept_loop, name=f"{self.name}-accept", daemon=True)
        th.start()
        self._threads.append(th)
        return self

    @property
    def address(self) -> tuple[str, int]:
        """``(host, port)`` the server listens on."""
        if self._listener is None:
            raise RuntimeError(f"{type(self).__name__} is not started")
        host, port = self._listener.getsockname()[:2]
        return str(host), int(port)

    def close(self) -> None:
        """Stop serving and close every connection."""
        self._stop.set()
        if self._listener is not None:
            close_socket(self._listener)  # shutdown wakes the blocked accept()
            self._listener = None
        with self._lock:
            clients, self._clients = list(self._clients), []
        for c in clients:
            close_socket(c)
        for th in self._threads:
            if th is not threading.current_thread():
                th.join(timeout=2.0)
        self._threads = []

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _accept_loop(self) -> None:
        lst = self._listener
        while not self._stop.is_set() and lst is not None:
            try:
                conn, _ = lst.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            conn.settimeout(self.recv_timeout_s)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self._lock:
                self._clients.append(conn)
                self.connections += 1
            th = threading.Thread(target=self._serve, args=(conn,), daemon=True)
            th.start()
            self._threads.append(th)

    def _serve(self, conn: socket.socket) -> None:
        buf = b""
        try:
            while not self._stop.is_set():
                try:
                    chunk = conn.recv(self.recv_bytes)
                except TimeoutError:
                    continue
                except OSError:
                    return
                if not chunk:
                    return
                if self.quickack and _QUICKACK is not None:
                    with contextlib.suppress(OSError):
                        conn.setsockopt(socket.IPPROTO_TCP, _QUICKACK, 1)
                buf += chunk
                while b"\n" in buf:
                    raw, _, buf = buf.partition(b"\n")
                    if not self._handle(conn, raw):
                        return
        finally:
            with self._lock:
                if conn in self._clients:
                    self._clients.remove(conn)
            close_socket(conn)

    def _handle(self, conn: socket.socket, raw: bytes) -> bool:
        """Answer one line (without its LF); False closes the connection."""
        raise NotImplementedError
