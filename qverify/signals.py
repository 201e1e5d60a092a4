"""SIGINT and SIGTERM held back around code a signal's exception must not interrupt.

Python runs a signal's handler in the main thread at the next bytecode boundary. Inside a
compiled kernel call that boundary lies in numba's dispatcher (argument typing, result
boxing), and an exception raised there corrupts the call (``SystemError ... returned a result
with an exception set``; with numba 0.68, segmentation faults on a freed result tuple). Between
two renames of an all-or-none write it leaves half the outputs. Blocking the signal in the main
thread (``pthread_sigmask``) is not enough: another thread (numba's, Dask's, tqdm's monitor)
takes it, and Python still runs the handler in the main thread.

:class:`SignalsHeld` therefore swaps the Python-level handlers for one that only records, and
on exit puts every handler back and raises each recorded signal again
(``signal.raise_signal``), so that it meets its own handler natively: Ctrl-C's
``KeyboardInterrupt``, the CLI's handler, the default action, or nothing if it is ignored.
"""

from __future__ import annotations

import signal
import threading

__all__ = ["HELD_SIGNALS", "SignalsHeld"]

HELD_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class SignalsHeld:
    """Context manager: SIGINT/SIGTERM recorded in the block and delivered after it. Inert
    outside the main thread (whose signals Python never handles), and for a signal whose
    handler was installed outside Python (it could not be put back). Nested blocks deliver
    each signal once, when the outermost ends."""

    def __enter__(self) -> SignalsHeld:
        self.previous: dict[int, object] = {}
        self.received: list[int] = []
        if threading.current_thread() is not threading.main_thread():
            return self
        try:
            for signum in HELD_SIGNALS:
                if signal.getsignal(signum) is None:
                    continue
                self.previous[signum] = signal.signal(signum, self._record)
        except BaseException:  # a pending signal's handler raised between two swaps
            self._restore()
            raise
        return self

    def _record(self, signum, frame) -> None:
        self.received.append(signum)

    def _restore(self) -> None:
        # signal.signal() may itself run a pending handler, which may raise: every handler is
        # put back before anything is raised.
        failure = None
        for signum, handler in self.previous.items():
            try:
                signal.signal(signum, handler)
            except BaseException as exc:  # noqa: BLE001 — re-raised once all are restored
                failure = failure or exc
                signal.signal(signum, handler)
        self.previous = {}
        if failure is not None:
            raise failure

    def __exit__(self, *exc) -> bool:
        self._restore()
        for signum in dict.fromkeys(self.received):  # each signal once, in arrival order
            signal.raise_signal(signum)  # its own handler runs now, as if it arrived here
        return False
