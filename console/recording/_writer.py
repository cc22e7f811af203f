"""The recording's file I/O: one writer thread per .rrd, behind a bounded queue.

:class:`RrdFileWriter` owns the file.  Producers (the console's pump thread)
:meth:`~RrdFileWriter.submit` already-built batches of ticks; the writer thread
hands each to the layout's ``encode`` callback (which logs it into the
``RecordingStream``), reads the encoded bytes from the stream's in-memory
``BinaryStream`` and writes them with ``os.write``.  So:

* nothing that waits on the disk runs outside this thread: :meth:`submit` never
  blocks (a full queue drops the batch and counts it), :meth:`close` waits at
  most ``timeout`` seconds;
* ``kept`` counts only ticks whose bytes were written to the file; a write
  error (disk full, I/O error) truncates the file back to its last complete
  message -- the file stays readable -- latches :attr:`error`, calls
  ``on_failure`` once, and from then on every tick is counted as ``lost``.

File format: the RRD stream header once, then every message of each read
except the stream's end-of-stream message (the footer of that one read), so the
file is a footer-less (sequentially read) RRD stream after every complete
write.  ``rerun.chunk.RrdReader(path).stream()`` reads it; the viewer opens it.
"""

from __future__ import annotations

import errno
import os
import queue
import stat
import struct
import threading
import time
from pathlib import Path
from typing import Callable

import numpy as np

__all__ = ["RrdFileWriter", "complete_prefix", "salvage_rrd", "FILE_HEADER"]

FILE_HEADER = 12
"""``b"RRF2"`` + version (4) + options (4)."""
_MSG = struct.Struct("<QQ")  # message kind, payload length
_END = 0  # end-of-stream message (payload: the footer)
_CLOSE = object()


def complete_prefix(data: bytes | memoryview, start: int = FILE_HEADER) -> tuple[int, bool]:
    """Length of the longest prefix of ``data`` made of whole messages from ``start``.

    Returns:
        (offset after the last whole message, True if an end-of-stream message was reached).
    """
    off, n = start, len(data)
    while off + _MSG.size <= n:
        kind, length = _MSG.unpack_from(data, off)
        end = off + _MSG.size + length
        if end > n:
            break
        off = end
        if kind == _END:
            return off, True
    return off, False


def _messages(data: bytes) -> bytes:
    """The messages of one stream read, without its header and end-of-stream message."""
    if len(data) < FILE_HEADER or data[:4] != b"RRF2":
        raise ValueError("encoded stream does not start with an RRD header")
    out = []
    off, n = FILE_HEADER, len(data)
    while off + _MSG.size <= n:
        kind, length = _MSG.unpack_from(data, off)
        end = off + _MSG.size + length
        if kind == _END or end > n:
            break
        out.append(data[off:end])
        off = end
    return b"".join(out)


class RrdFileWriter:
    """Writes one RRD stream to ``path`` from its own thread.

    Args:
        path: the file (created or truncated).
        stream: the recording's ``BinaryStream`` (``RecordingStream.binary_stream()``).
        encode: ``encode(batch)`` logs one batch into the recording (the layout); called in the writer thread.
        on_failure: ``on_failure(reason)`` once, in the writer thread, at the first write error; must not block.
        max_batches: queue bound (batches of ~100 ms each).
        fsync_every: seconds between ``os.fsync`` calls (a write error surfaces there too).

    Threading: :meth:`submit` and :meth:`close` from any thread; counters are read without locks.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        stream,
        *,
        encode: Callable[[np.ndarray], None],
        on_failure: Callable[[str], None] | None = None,
        max_batches: int = 64,
        fsync_every: float = 1.0,
    ) -> None:
        self.path = Path(path)
        self._stream = stream
        self._encode = encode
        self._on_failure = on_failure
        self._fsync_every = fsync_every
        self._q: queue.Queue = queue.Queue(maxsize=max_batches)
        self._count = threading.Lock()
        self.kept = 0
        """Ticks whose bytes are in the file."""
        self.lost = 0
        """Ticks submitted that are not in the file (queue full, write error, after a failure)."""
        self.queued = 0
        """Ticks submitted and not yet written (in the queue or being written)."""
        self.bytes = 0
        """Bytes in the file (always a whole number of messages)."""
        self.error: str | None = None
        self._header = False
        self._closing = False
        self._final: Callable[[], None] | None = None
        self.done = threading.Event()
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._thread = threading.Thread(target=self._run, name=f"rrd-writer-{self.path.stem}", daemon=True)
        self._thread.start()

    # -- producers ------------------------------------------------------------
    def submit(self, batch: np.ndarray) -> bool:
        """Queue a batch of ticks; never blocks.  False (and the ticks counted lost) if it cannot be written."""
        n = len(batch)
        if n == 0:
            return True
        with self._count:
            if self.error is not None or self._closing:
                self.lost += n
                return False
            try:
                self._q.put_nowait(batch)
            except queue.Full:
                self.lost += n
                return False
            self.queued += n
        return True

    def close(self, final: Callable[[], None] | None = None, *, timeout: float = 0.8) -> bool:
        """Write what is queued, then ``final()`` (closing notes, logged into the stream), close the file.

        Waits at most ``timeout`` seconds; True if the file was closed in that time
        (else the writer finishes in the background and :attr:`done` is set then).
        """
        with self._count:
            if not self._closing:
                self._closing = True
                self._final = final
                while True:  # the close marker always fits: make room by dropping the oldest batch, counted
                    try:
                        self._q.put_nowait(_CLOSE)
                        break
                    except queue.Full:
                        try:
                            old = self._q.get_nowait()
                        except queue.Empty:
                            continue
                        if old is not _CLOSE:
                            self.queued -= len(old)
                            self.lost += len(old)
        return self.done.wait(timeout)

    # -- writer thread ----------------------------------------------------------
    def _run(self) -> None:
        last_sync = time.monotonic()
        try:
            while True:
                try:
                    item = self._q.get(timeout=0.1)
                except queue.Empty:
                    item = None
                if item is _CLOSE:
                    break
                if item is not None:
                    self._write_batch(item)
                else:
                    self._drain()  # events and notes logged between batches
                now = time.monotonic()
                if now - last_sync >= self._fsync_every and self.error is None:
                    self._sync()
                    last_sync = now
            if self._final is not None:
                try:
                    self._final()
                except Exception:
                    pass
            self._drain(after_failure=True)
            if self.error is None:
                self._sync()
        finally:
            try:
                os.close(self._fd)
            except OSError:
                pass
            if self.error is not None:
                self._salvage()
            self.done.set()

    def _salvage(self) -> None:
        """After a failure: make sure the file holds whole messages only (cut in place: needs no space)."""
        try:
            if not stat.S_ISREG(os.stat(self.path).st_mode):
                return
            with open(self.path, "r+b") as f:
                data = f.read()
                off, _ = complete_prefix(data)
                if len(data) >= FILE_HEADER and off < len(data):
                    f.truncate(off)
        except OSError:
            pass

    def _write_batch(self, batch: np.ndarray) -> None:
        n = len(batch)
        if self.error is not None:
            with self._count:
                self.queued -= n
                self.lost += n
            self._drain()
            return
        try:
            self._encode(batch)
            ok = self._drain()
        except Exception as exc:  # an encoding bug must not stop the recording's accounting
            self._fail(f"encoding failed: {type(exc).__name__}: {exc}")
            ok = False
        with self._count:  # queued until written (or not): an in-flight batch is not kept yet
            self.queued -= n
            if ok:
                self.kept += n
            else:
                self.lost += n

    def _drain(self, *, after_failure: bool = False) -> bool:
        """Move the stream's bytes to the file; True if all of them are in it."""
        try:
            data = self._stream.read(flush=True, flush_timeout_sec=1.0)
        except Exception as exc:
            self._fail(f"encoder did not flush: {exc}")
            return False
        if not data:
            return True
        buf = _messages(data)
        if not self._header:
            buf = bytes(data[:FILE_HEADER]) + buf
        if self.error is not None and not after_failure:
            return False  # read and dropped: the recording has failed
        return self._write_all(buf)

    def _write_all(self, buf: bytes) -> bool:
        view = memoryview(buf)
        done = 0
        try:
            while done < len(view):
                done += os.write(self._fd, view[done:])
        except OSError as exc:
            # cut the partial message off: the file keeps only whole messages
            try:
                os.ftruncate(self._fd, self.bytes)
                os.lseek(self._fd, self.bytes, os.SEEK_SET)
            except OSError:
                pass
            self._fail(_reason(exc))
            return False
        self.bytes += len(view)
        self._header = True
        return True

    def _sync(self) -> None:
        try:
            os.fsync(self._fd)
        except OSError as exc:
            self._fail(_reason(exc))

    def _fail(self, reason: str) -> None:
        if self.error is not None:
            return
        self.error = reason
        if self._on_failure is not None:
            try:
                self._on_failure(reason)
            except Exception:
                pass


def _reason(exc: OSError) -> str:
    if exc.errno == errno.ENOSPC:
        return f"disk full ({exc.strerror})"
    return f"write error: {exc.strerror or exc}"


def salvage_rrd(path: str | os.PathLike) -> tuple[Path, int]:
    """A readable version of a possibly truncated .rrd (a console killed mid-write).

    Walks the file's message frames; if the last one is incomplete, writes the
    complete prefix to ``<stem>.salvaged.rrd`` and returns that path.

    Returns:
        (readable path, bytes cut off).
    """
    p = Path(path)
    data = p.read_bytes()
    if len(data) < FILE_HEADER or data[:4] != b"RRF2":
        raise ValueError(f"{p} is not an .rrd file")
    n = len(data)
    off, ended = complete_prefix(data)
    if ended or off >= n:  # an end-of-stream message (a fixed tail follows it), or whole messages only
        return p, 0
    out = p.with_name(p.stem + ".salvaged.rrd")
    out.write_bytes(data[:off])
    return out, n - off
