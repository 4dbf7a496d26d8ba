"""Two-stage Ctrl-C for an open :class:`~labgyro.run.Run`.

While a run is open in the main thread, SIGINT goes to a :class:`TwoStageSigint`:

* **first press**: nothing is raised; the run is asked to stop (its ``request_stop``) and a
  line is written on stderr. The procedure stops at its next checkpoint
  (:meth:`~labgyro.run.Run.checkpoint`, or an implicit one: a data append, a log, a
  :meth:`~labgyro.run.Run.sleep` slice), which raises
  :class:`~labgyro.run.StopRequested`, so the procedure's own ``try/finally`` and the run's
  safe state run as for any other exception.
* **second press**: :class:`KeyboardInterrupt` is raised at once ("stop now"); the run still
  puts the station in its safe state on the way out. If the main thread is inside a
  :meth:`TwoStageSigint.deferred` section (the run writing a row of its file), the
  interrupt is raised when the section ends, so the file never holds half a row.
* **during the safe state** (the run is closing): the safe state is shielded. The first and
  second presses only say that the instruments are being made safe (a second signal must not
  leave an HF2 output unconfirmed at zero); a third press raises :class:`KeyboardInterrupt`
  and abandons the safe state (the file then says it did not complete), the escape from an
  instrument that hangs longer than its link timeouts.

SIGTERM (a batch system, ``kill``) is handled by the same object while the run is open: it
raises the exception made by ``on_terminate`` at once (deferred to the end of a
:meth:`TwoStageSigint.deferred` section, so the file never holds half a row), and during the
safe state it is held until the safe state and the file are finished
(:meth:`TwoStageSigint.end_cleanup` raises it then). It never abandons the safe state.

The previous SIGINT (and SIGTERM) handler is put back when the run closes. Nothing is
installed outside the main thread (Python delivers signals there only), nor when SIGINT is
ignored (``SIG_IGN``, e.g. a job started with ``nohup ... &``): an ignored Ctrl-C stays
ignored.

Messages are written straight to file descriptor 2 with :func:`os.write`: a signal handler
may run while the main thread is inside a buffered write to ``sys.stderr``, where a second
buffered write would fail.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Callable, Iterator
from types import FrameType
from typing import Any, Literal

__all__ = [
    "ABANDON_MESSAGE",
    "ABANDON_PRESSES",
    "CLEANUP_MESSAGE",
    "IMMEDIATE_MESSAGE",
    "STOP_MESSAGE",
    "TwoStageSigint",
]

#: Written on stderr at the first Ctrl-C of a run.
STOP_MESSAGE = "stop requested: finishing at the next checkpoint (Ctrl-C again to stop now)"
#: Written on stderr at the second Ctrl-C; also the text of the KeyboardInterrupt raised.
IMMEDIATE_MESSAGE = "interrupted immediately by a second Ctrl-C (not at a checkpoint)"
#: Written on stderr at a Ctrl-C (or SIGTERM) while the run makes the station safe.
CLEANUP_MESSAGE = "making the instruments safe, please wait (press Ctrl-C 3 times to abandon it)"
#: Presses of Ctrl-C during the safe state that abandon it.
ABANDON_PRESSES = 3
#: Text of the KeyboardInterrupt that abandons the safe state.
ABANDON_MESSAGE = "safe state abandoned by Ctrl-C"

Phase = Literal["run", "cleanup"]


def _say(text: str) -> None:
    """Write one line on stderr without Python's buffered streams (safe in a handler)."""
    lead = "\n" if _isatty(2) else ""
    with contextlib.suppress(OSError):
        os.write(2, f"{lead}{text}\n".encode("utf-8", "replace"))


def _isatty(fd: int) -> bool:
    try:
        return os.isatty(fd)
    except OSError:
        return False


class TwoStageSigint:
    """The SIGINT handler of one run.

    Parameters
    ----------
    on_stop_request : callable
        Called (in the main thread, from the handler) at the first press; must only set
        flags: it may run between any two bytecodes of the main thread.
    on_terminate : callable, optional
        Makes the exception a SIGTERM raises; None leaves SIGTERM alone.
    """

    def __init__(
        self,
        on_stop_request: Callable[[], None],
        on_terminate: Callable[[int], BaseException] | None = None,
    ) -> None:
        self._on_stop_request = on_stop_request
        self._on_terminate = on_terminate
        self._handler = self._handle  # one bound-method object: compared by identity
        self._term_handler = self._handle_term
        self._previous: Any = None
        self._previous_term: Any = None
        self._term_installed = False
        self._term_pending: BaseException | None = None
        self._installed = False
        self._phase: Phase = "run"
        self._presses = 0
        self._cleanup_presses = 0
        self._defer_depth = 0
        self._pending: BaseException | None = None

    # ------------------------------------------------------------------ state

    @property
    def installed(self) -> bool:
        """True while this handler is the process's SIGINT handler."""
        return self._installed

    @property
    def presses(self) -> int:
        """Ctrl-C presses received while the run was running (the safe state excluded)."""
        return self._presses

    # ------------------------------------------------------------------ install

    def install(self) -> bool:
        """Become the SIGINT handler; False (nothing changed) when that is not possible.

        Not possible: outside the main thread, SIGINT ignored (``SIG_IGN``), or a previous
        handler that was not set from Python (it could not be put back).
        """
        if self._installed:
            return True
        if threading.current_thread() is not threading.main_thread():
            return False
        self._install_term()
        try:
            previous = signal.getsignal(signal.SIGINT)
        except (ValueError, OSError):  # pragma: no cover - exotic platforms
            return False
        if previous is None or previous == signal.SIG_IGN:
            return False
        try:
            signal.signal(signal.SIGINT, self._handler)
        except (ValueError, OSError):  # not the main interpreter
            return False
        self._previous = previous
        self._installed = True
        return True

    def _install_term(self) -> None:
        if self._on_terminate is None:
            return
        try:
            previous = signal.getsignal(signal.SIGTERM)
            if previous is None or previous == signal.SIG_IGN:
                return
            signal.signal(signal.SIGTERM, self._term_handler)
        except (ValueError, OSError, AttributeError):  # pragma: no cover - no SIGTERM
            return
        self._previous_term = previous
        self._term_installed = True

    def _uninstall_term(self) -> None:
        if not self._term_installed:
            return
        self._term_installed = False
        with contextlib.suppress(ValueError, OSError):
            if signal.getsignal(signal.SIGTERM) is self._term_handler:
                signal.signal(signal.SIGTERM, self._previous_term)

    def uninstall(self) -> bool:
        """Put the previous handler back; False when another handler replaced this one.

        A handler installed over this one (a nested run, a library) is left in place: it
        owns SIGINT now and will restore what it found.
        """
        self._uninstall_term()
        if not self._installed:
            return True
        self._installed = False
        try:
            current = signal.getsignal(signal.SIGINT)
            if current is not self._handler:
                return False
            signal.signal(signal.SIGINT, self._previous)
        except (ValueError, OSError):  # pragma: no cover - uninstall from another thread
            return False
        return True

    def begin_cleanup(self) -> None:
        """The run is making the station safe: presses from now on are counted afresh."""
        self._phase = "cleanup"
        self._cleanup_presses = 0

    def end_cleanup(self) -> None:
        """The safe state and the file are finished: raise a SIGTERM held during them."""
        pending, self._term_pending = self._term_pending, None
        if pending is not None:
            raise pending

    # ------------------------------------------------------------------ deferral

    @contextlib.contextmanager
    def deferred(self) -> Iterator[None]:
        """A section (of the main thread) that a second Ctrl-C must not cut in two.

        A :class:`KeyboardInterrupt` due inside the section is raised when the outermost
        deferred section ends. Other threads pass through unchanged.
        """
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        self._defer_depth += 1
        try:
            yield
        finally:
            self._defer_depth -= 1
            if self._defer_depth == 0 and self._pending is not None:
                pending, self._pending = self._pending, None
                raise pending

    # ------------------------------------------------------------------ handler

    def _interrupt(self, exc: BaseException) -> None:
        if self._defer_depth > 0:
            if self._pending is None:
                self._pending = exc
            return
        raise exc

    def _handle_term(self, signum: int, frame: FrameType | None) -> None:
        assert self._on_terminate is not None
        exc = self._on_terminate(signum)
        if self._phase == "cleanup":
            if self._term_pending is None:
                self._term_pending = exc
                _say(f"{exc}: {CLEANUP_MESSAGE}")
            return
        self._interrupt(exc)

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self._phase == "cleanup":
            self._cleanup_presses += 1
            if self._cleanup_presses < ABANDON_PRESSES:
                _say(CLEANUP_MESSAGE)
                return
            self._interrupt(KeyboardInterrupt(ABANDON_MESSAGE))
            return
        self._presses += 1
        if self._presses == 1:
            self._on_stop_request()
            _say(STOP_MESSAGE)
            return
        _say(f"stopping now: {IMMEDIATE_MESSAGE}; making the instruments safe")
        self._interrupt(KeyboardInterrupt(IMMEDIATE_MESSAGE))
