"""What a command reads and where it writes, checked before anything is opened or computed.

* :func:`open_regular_file` -- open an input only if it is a regular file: a FIFO would
  block the reader for good, a device never ends (``/dev/zero``) or has side effects on
  open, a symlink loop has no target; each is a ``ValueError`` naming the path.
* :func:`read_regular_file` -- its bytes, with a size limit checked before reading.
* :func:`decode_text` -- one rule for text files (map YAML, JSON graphs): UTF-8, or
  UTF-8, UTF-16 or UTF-32 with a byte-order mark; anything else a named error.
* :func:`check_output_dir` -- an output folder (``--out``) that can be made and written:
  not under a file, not in the kernel's virtual file systems, writable.
"""

from __future__ import annotations

import codecs
import hashlib
import os
import stat
from contextlib import contextmanager
from pathlib import Path

#: Kernel file systems where a command's output folder cannot live (files there are
#: the kernel's, not ours: writes fail or, worse, change settings).
VIRTUAL_ROOTS = ("/proc", "/sys")

#: Byte-order marks, longest first (the UTF-32 LE mark begins with the UTF-16 LE one).
_BOMS = ((codecs.BOM_UTF32_LE, "utf-32"), (codecs.BOM_UTF32_BE, "utf-32"),
         (codecs.BOM_UTF8, "utf-8-sig"), (codecs.BOM_UTF16_LE, "utf-16"),
         (codecs.BOM_UTF16_BE, "utf-16"))


def file_kind(mode: int) -> str:
    """What a ``st_mode`` is, in words."""
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket"), (stat.S_ISREG, "a regular file")):
        if test(mode):
            return name
    return "not a regular file"


def _reason(error: BaseException) -> str:
    if isinstance(error, RuntimeError):   # Path.resolve on a loop (Python < 3.13)
        return "a symlink loop"
    return getattr(error, "strerror", None) or str(error)


@contextmanager
def open_regular_file(path, what: str = "file"):
    """A binary file object of ``path``, refused (``ValueError``: ``PATH: cannot read WHAT
    (why)``) unless it is a regular file; checked by ``stat`` before opening (a device
    is never opened) and again on the open descriptor (no swap in between)."""
    path = Path(path)
    try:
        mode = os.stat(path).st_mode
        if not stat.S_ISREG(mode):
            raise ValueError(f"{path}: cannot read {what} ({file_kind(mode)}, not a regular file)")
        # O_NONBLOCK: should a FIFO have replaced the file since, open does not wait.
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as error:
        raise ValueError(f"{path}: cannot read {what} ({_reason(error)})") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise ValueError(f"{path}: cannot read {what} ({file_kind(mode)}, not a regular file)")
        os.set_blocking(fd, True)
        handle = os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise
    with handle:
        yield handle


def sha256_of_file(path, what: str = "file") -> str:
    """Hex SHA-256 of the regular file ``path`` (refused as :func:`open_regular_file`
    refuses), read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open_regular_file(path, what) as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def read_regular_file(path, what: str = "file", *, max_bytes: int | None = None) -> bytes:
    """The bytes of the regular file ``path`` (see :func:`open_regular_file`), refused
    before reading when over ``max_bytes``."""
    with open_regular_file(path, what) as handle:
        try:
            size = os.fstat(handle.fileno()).st_size
            if max_bytes is not None and size > max_bytes:
                raise ValueError(f"{path}: {size} bytes exceed the limit of {max_bytes} for {what}")
            data = handle.read() if max_bytes is None else handle.read(max_bytes + 1)
        except OSError as error:
            raise ValueError(f"{path}: cannot read {what} ({_reason(error)})") from None
    if max_bytes is not None and len(data) > max_bytes:   # it grew while being read
        raise ValueError(f"{path}: more than {max_bytes} bytes, the limit for {what}")
    return data


def decode_text(data: bytes, path, what: str = "text") -> str:
    """``data`` as text: UTF-8, or UTF-8/16/32 with a byte-order mark (the mark dropped).

    Anything else, NUL bytes included (UTF-16 without its mark), is a ``ValueError``
    naming ``path``: one rule for every loader, so no command accepts a file another
    refuses.
    """
    encoding = next((name for bom, name in _BOMS if data.startswith(bom)), None)
    try:
        text = data.decode(encoding or "utf-8")
    except UnicodeDecodeError as error:
        raise ValueError(f"{path}: {what} is not {encoding or 'UTF-8'} text (byte {error.start}); "
                         "expected UTF-8, or UTF-16 with a byte-order mark") from None
    if "\x00" in text:
        raise ValueError(f"{path}: {what} is not UTF-8 text (NUL bytes: UTF-16 or UTF-32 "
                         "needs a byte-order mark)")
    return text


def check_output_dir(path, option: str = "--out") -> Path:
    """``path`` if a command can make it (parents included) and write into it; else a
    ``ValueError`` naming ``option``, the path and what is in the way. Makes nothing."""
    given = Path(path)
    if str(path) == "":
        raise ValueError(f"{option}: an empty path is not a folder")
    absolute = Path(os.path.abspath(given))
    existing = absolute
    while not os.path.lexists(existing):        # the nearest part that is there
        existing = existing.parent
    try:
        real = existing.resolve(strict=True)
        mode = os.stat(real).st_mode
    except (OSError, RuntimeError) as error:
        raise ValueError(f"{option}: {given}: {existing} cannot be used ({_reason(error)})") from None
    for root in VIRTUAL_ROOTS:
        if real == Path(root) or Path(root) in real.parents:
            raise ValueError(f"{option}: {given}: {real} is in the kernel's {root} file system, "
                             "not a place for output files")
    if not stat.S_ISDIR(mode):
        raise ValueError(f"{option}: {given}: {existing} is {file_kind(mode)}, not a directory")
    if not os.access(real, os.W_OK | os.X_OK):
        raise ValueError(f"{option}: {given}: {existing} is not writable")
    if os.statvfs(real).f_flag & os.ST_RDONLY:
        raise ValueError(f"{option}: {given}: {existing} is on a read-only file system")
    return given
