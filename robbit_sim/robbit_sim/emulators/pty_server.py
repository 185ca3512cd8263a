"""Serve a pure emulator core on a pseudo-terminal, in a thread.

A core is bytes in, bytes out, with time passed in (so it is unit-testable without a pty)::

    core.receive(data, now)      # bytes from the host
    core.transmit(now) -> bytes  # bytes due for the host by ``now``
    core.next_due() -> float     # when transmit() has something next (None: nothing)
    core.host_opened(now)        # only with detect_open: the host opened the port
    core.host_closed(now)

:class:`PtyServer` owns the master side of ``os.openpty()``; the host opens ``port`` (the
slave, ``/dev/pts/N``) or the stable symlink ``link``.  With ``detect_open`` the server does
not hold the slave open itself, so it sees the host open and close the port (reads on the
master fail with EIO while nobody has it open): that is how the Arduino emulator resets on
open, like an Uno does on DTR.  ``disconnect()`` simulates a pulled cable (silence) or, with
``hangup``, an unplugged USB adapter (the pty disappears; the host gets an I/O error);
``reconnect()`` brings it back on a new pty, with ``link`` pointing at it.
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import threading
import time
import tty

_IDLE_POLL = 0.005


class _StartStop:
    """``with x:`` starts ``x`` and stops it on the way out."""

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


class PtyServer(_StartStop):
    def __init__(
        self,
        core,
        link: str | None = None,
        detect_open: bool = False,
        name: str = 'emulator',
        clock=time.monotonic,
    ) -> None:
        self.core = core
        self.link = link
        self.detect_open = detect_open
        self.name = name
        self.clock = clock
        self.lock = threading.RLock()  # every call into the core holds it
        self.port = ''
        self.host_open = not detect_open
        self._master: int | None = None
        self._slave: int | None = None
        self._silent_until = 0.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> str:
        """Open the pty and start the byte loop; returns the path the host should open."""
        with self.lock:
            self._open_pty()
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name=self.name, daemon=True)
        self._thread.start()
        return self.link or self.port

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
        with self.lock:
            self._close_pty()
            if self.link:
                with contextlib.suppress(OSError):
                    os.unlink(self.link)

    @property
    def path(self) -> str:
        return self.link or self.port

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)  # raw before the host opens it (docs/hardware.md)
        os.set_blocking(master, False)  # select() can race with the host opening the port
        self._master, self.port = master, os.ttyname(slave)
        if self.detect_open:
            os.close(slave)
            self.host_open = False
        else:
            self._slave = slave
            self.host_open = True
        if self.link:
            tmp = f'{self.link}.tmp{os.getpid()}'
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            os.symlink(self.port, tmp)
            os.replace(tmp, self.link)

    def _close_pty(self) -> None:
        for fd in (self._slave, self._master):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = None

    # ------------------------------------------------------------------ faults
    def disconnect(self, duration: float | None = None, hangup: bool = False) -> None:
        """Silence the link for ``duration`` s (None: until reconnect), or hang the pty up."""
        with self.lock:
            if hangup:
                self._close_pty()
                if self.host_open:
                    self.host_open = False
                    self.core.host_closed(self.clock())
                self._silent_until = float('inf')
            else:
                self._silent_until = float('inf') if duration is None else self.clock() + duration

    def reconnect(self) -> str:
        """End a disconnect; after a hangup this is a new pty (``port`` changes, ``link`` not)."""
        with self.lock:
            if self._master is None:
                self._open_pty()
            self._silent_until = 0.0
            return self.path

    @property
    def connected(self) -> bool:
        return self._master is not None and self.clock() >= self._silent_until

    # ------------------------------------------------------------------ loop
    def _loop(self) -> None:
        while not self._stop.is_set():
            with self.lock:
                master = self._master
                due = self.core.next_due()
            if master is None:
                time.sleep(_IDLE_POLL)
                continue
            now = self.clock()
            wait = _IDLE_POLL if due is None else min(_IDLE_POLL, max(0.0, due - now))
            try:
                readable, _, _ = select.select([master], [], [], wait)
            except (OSError, ValueError):
                time.sleep(_IDLE_POLL)  # fd closed by disconnect() meanwhile
                continue
            with self.lock:
                if master != self._master:
                    continue
                now = self.clock()
                silent = now < self._silent_until
                data = b''
                if readable:
                    try:
                        data = os.read(master, 4096)
                    except BlockingIOError:
                        data = b''
                    except OSError as exc:
                        if exc.errno != errno.EIO:
                            raise
                        if self.host_open:
                            self.host_open = False
                            self.core.host_closed(now)
                        data = None
                if data is not None and self.detect_open and not self.host_open:
                    self.host_open = True
                    self.core.host_opened(now)
                if data and not silent:
                    self.core.receive(data, now)
                out = self.core.transmit(now)
                if out and self.host_open and not silent:
                    with contextlib.suppress(OSError):
                        os.write(master, out)
            if data is None:
                time.sleep(_IDLE_POLL / 2)  # nobody has the port open: EIO would spin


class PtyDevice(_StartStop):
    """Base of the device emulators: a protocol core served on a pty by ``self.server``.

    Subclasses set ``self.core`` and ``self.server`` (a :class:`PtyServer`); this gives them
    the common life cycle (start/stop, ``with``), the port path, the core's statistics and the
    link faults (disconnect/reconnect).
    """

    core: object
    server: PtyServer

    def start(self) -> str:
        return self.server.start()

    def stop(self) -> None:
        self.server.stop()

    @property
    def port(self) -> str:
        """Path the host opens: the stable ``link`` if given, else the current pty slave."""
        return self.server.path

    @property
    def stats(self):
        return self.core.stats

    def disconnect(self, duration: float | None = None, hangup: bool = False) -> None:
        self.server.disconnect(duration, hangup)

    def reconnect(self) -> str:
        return self.server.reconnect()
