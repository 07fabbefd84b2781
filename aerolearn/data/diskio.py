"""The file operations behind the journal and the dataset writer, in one place so tests
can make them fail (a full disk, a short write, a failing fsync) without touching the OS."""

from __future__ import annotations

import errno
import os
from pathlib import Path


class DiskIO:
    """The file operations of the writer thread, in one place so tests can make them fail.

    ``AEROLEARN_FAULT_DISK_FULL=1`` in the environment (fault-injection tests of whole
    processes) makes every write fail with ENOSPC, as on a full disk."""

    _full = False  # subclasses of tests need not call __init__

    def __init__(self) -> None:
        self._full = os.environ.get("AEROLEARN_FAULT_DISK_FULL") == "1"

    def create(self, path: Path, exclusive: bool = True) -> int:
        flags = os.O_WRONLY | os.O_CREAT | getattr(os, "O_CLOEXEC", 0)
        flags |= os.O_EXCL if exclusive else os.O_TRUNC
        return os.open(path, flags, 0o644)

    def pwrite(self, fd: int, data: bytes | bytearray | memoryview, offset: int) -> int:
        if self._full:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return os.pwrite(fd, data, offset)

    def fsync(self, fd: int) -> None:
        os.fsync(fd)

    def close(self, fd: int) -> None:
        os.close(fd)

    def replace(self, src: Path, dst: Path) -> None:
        os.replace(src, dst)

    def unlink(self, path: Path) -> None:
        os.unlink(path)

    def fsync_dir(self, path: Path) -> None:
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def write_all(io: DiskIO, fd: int, data: bytes | bytearray, offset: int = 0) -> None:
    """pwrite ``data`` at ``offset`` completely (short writes continued)."""
    view = memoryview(data)
    while view:
        n = io.pwrite(fd, view, offset)
        if n <= 0:
            raise OSError(errno.EIO, "write returned 0 bytes")
        view, offset = view[n:], offset + n
