"""``labgyro watch RUN.h5 [--port N]``: a live page of a run while it is written.

Serves, on 127.0.0.1 only, a page that reads the run file once a second (SWMR read without
the HDF5 file lock, so the writing run is not disturbed) and redraws the followed series
(tracked frequency, Allan deviation so far, plate temperature, a procedure's main signal),
the status, warnings, suspensions and the results so far. Ctrl-C (or ``--duration-s``)
stops it. Exit codes: 0 stopped, 3 no such run file or the port is taken.

``labgyro run PROCEDURE ... --watch [--watch-port N]`` serves the same page for the run it
starts (:func:`watching`), from before the run creates its file until the command ends.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from labgyro.cli._common import EXIT_OK, WATCH_PORT
from labgyro.core import StationConfigError, dumps_strict

if TYPE_CHECKING:  # http.server (socketserver) is imported by a command that serves
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


class _PageSeen:
    """What the server saw of the pages: the last ``state.json`` poll and whether a state
    with a final status (the page's cue to stop polling) has been sent in full."""

    def __init__(self) -> None:
        self.last_poll_s: float | None = None  # time.monotonic() of the last state poll
        self.final_sent = threading.Event()


__all__ = ["DEFAULT_PORT", "LINGER_S", "add_watch_parser", "cmd_watch", "serve_live", "watching"]

DEFAULT_PORT = WATCH_PORT
#: Wall seconds ``--watch`` keeps serving after the run, for the page to read its end, when no
#: page has read the run's end by then and none polls (:func:`_linger`).
LINGER_S = 2.0
#: A page that polled within this many wall seconds is taken to be open (it polls once a
#: second), and ``--watch`` keeps serving until it has read the run's end ...
PAGE_OPEN_S = 3.0
#: ... but never longer than this after the run.
MAX_LINGER_S = 10.0


def _handler(path: Path, seen: _PageSeen) -> type[BaseHTTPRequestHandler]:
    from http.server import BaseHTTPRequestHandler

    from labgyro.report import LIVE_JS, LIVE_PAGE, live_state

    class Handler(BaseHTTPRequestHandler):
        def log_message(self, format: str, *args: Any) -> None:
            return

        def _send(self, body: bytes, ctype: str, code: int = 200) -> None:
            self.send_response(code)
            self.send_header("Content-Type", ctype)
            self.send_header("Cache-Control", "no-store")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def do_GET(self) -> None:
            route = self.path.split("?", 1)[0]
            if route == "/":
                self._send(LIVE_PAGE.encode(), "text/html; charset=utf-8")
            elif route == "/live.js":
                self._send(LIVE_JS.encode(), "text/javascript; charset=utf-8")
            elif route == "/state.json":
                seen.last_poll_s = time.monotonic()
                if not path.exists():  # --watch: the run has not created its file yet
                    waiting = {"waiting": f"waiting for the run to create {path.name}"}
                    self._send(json.dumps(waiting).encode(), "application/json")
                    return
                try:
                    state = live_state(path)
                    body = dumps_strict(state).encode()
                except (OSError, ValueError, KeyError) as exc:
                    # a file being created, or not a run file: the page says so and polls on
                    # (a 200, so that the browser's console stays clean)
                    err = {"unreadable": f"{type(exc).__name__}: {exc}"}
                    self._send(json.dumps(err).encode(), "application/json")
                    return
                self._send(body, "application/json")
                if state.get("summary", {}).get("stored_status", "running") != "running":
                    seen.final_sent.set()
            elif route == "/favicon.ico":
                self._send(b"", "image/x-icon", 204)
            else:
                self._send(b"not found", "text/plain", 404)

    return Handler


def serve_live(
    path: str | Path, port: int = DEFAULT_PORT, *, wait_for_file: bool = False
) -> ThreadingHTTPServer:
    """Start the live page of ``path`` on 127.0.0.1:``port`` (0: a free port) in a daemon
    thread; return the server (``server.server_address[1]`` is the port; ``shutdown()``
    stops it).

    Parameters
    ----------
    path : str | Path
        The run file.
    port : int
        TCP port on 127.0.0.1 (0: any free port).
    wait_for_file : bool
        Serve even though ``path`` does not exist yet (``--watch``: the run creates it);
        the page then says that it waits. Otherwise a missing file is refused.

    Raises
    ------
    StationConfigError
        No such run file (unless ``wait_for_file``), or the port cannot be listened on.
    """
    from http.server import ThreadingHTTPServer

    p = Path(path)
    if not wait_for_file and not p.is_file():
        raise StationConfigError(str(p), "RUN.h5", "no such run file")
    seen = _PageSeen()
    try:
        server = ThreadingHTTPServer(("127.0.0.1", port), _handler(p, seen))
    except OSError as exc:
        raise StationConfigError("<command line>", "--port", f"cannot listen: {exc}") from None
    server.page_seen = seen  # type: ignore[attr-defined]
    threading.Thread(target=server.serve_forever, daemon=True, name="labgyro-watch").start()
    return server


@contextlib.contextmanager
def watching(args: argparse.Namespace, out: Path) -> Iterator[str | None]:
    """Serve the live page of ``out`` while the block runs, when ``args.watch`` is set.

    The page's address goes to stderr (also with ``--quiet``: it was asked for); yields it
    (None without ``--watch``). The server stops when the block ends, whatever the exit;
    after a normal end it serves on until an open page has read the run's final status (and
    so stops polling), or :data:`LINGER_S` when no page polls (:func:`_linger`).

    Raises
    ------
    StationConfigError
        ``--watch-port`` is not a TCP port or cannot be listened on (before the run starts).
    """
    if not getattr(args, "watch", False):
        yield None
        return
    port = int(args.watch_port)
    if not 0 <= port <= 65535:
        raise StationConfigError("<command line>", "--watch-port", f"not a TCP port: {port}")
    server = serve_live(out, port, wait_for_file=True)
    url = f"http://127.0.0.1:{server.server_address[1]}/"
    print(f"live page {url} (--watch; served until the run ends)", file=sys.stderr, flush=True)
    try:
        yield url
        _linger(server.page_seen)  # type: ignore[attr-defined]  # a normal end only
    finally:
        server.shutdown()
        server.server_close()


def _linger(seen: _PageSeen) -> None:
    """Wait, after a run's normal end, until a page has read its final status.

    Returns at once when a final state has been sent (the page stops polling after it);
    after :data:`LINGER_S` when no page polled within :data:`PAGE_OPEN_S`; after
    :data:`MAX_LINGER_S` at the latest. A page whose poll came late on a loaded machine is
    still answered: a fixed linger shut the server under its request (``ERR_EMPTY_RESPONSE``
    in the page's console, the suite's live-page test once).
    """
    t0 = time.monotonic()
    while not seen.final_sent.wait(0.05):
        now = time.monotonic()
        page_open = seen.last_poll_s is not None and now - seen.last_poll_s < PAGE_OPEN_S
        if now - t0 >= MAX_LINGER_S or (now - t0 >= LINGER_S and not page_open):
            return


def add_watch_parser(sub: Any) -> None:
    """Add ``labgyro watch`` to the top-level sub-parsers."""
    w = sub.add_parser(
        "watch",
        help="live page of a run file while it is written (127.0.0.1)",
        description=(
            "Serve a live page of RUN.h5 on http://127.0.0.1:PORT/ that re-reads the file "
            "once a second while the run writes it (SWMR, no file lock): the followed "
            "series, status, warnings, suspensions and results so far. Ctrl-C stops it."
        ),
    )
    w.add_argument("file", metavar="RUN.h5", help="run file (being written, or finished)")
    w.add_argument(
        "--port",
        type=int,
        default=DEFAULT_PORT,
        help=f"TCP port on 127.0.0.1 [port number] (default {DEFAULT_PORT}; 0: any free port)",
    )
    w.add_argument(
        "--duration-s",
        type=float,
        default=None,
        metavar="S",
        help="stop after S wall seconds [s] (default: run until Ctrl-C)",
    )
    w.set_defaults(func=cmd_watch)


def cmd_watch(args: argparse.Namespace) -> int:
    """Serve the live page until Ctrl-C or ``--duration-s``."""
    if not 0 <= args.port <= 65535:
        raise StationConfigError("<command line>", "--port", f"not a TCP port: {args.port}")
    server = serve_live(args.file, args.port)
    url = f"http://127.0.0.1:{server.server_address[1]}/"
    print(f"{'watching':<10} {args.file}\n{'page':<10} {url}", flush=True)
    try:
        end = None if args.duration_s is None else time.monotonic() + args.duration_s
        while end is None or time.monotonic() < end:
            time.sleep(0.2)
    except KeyboardInterrupt:
        print("labgyro watch: stopped", file=sys.stderr)
    finally:
        server.shutdown()
        server.server_close()
    return EXIT_OK
