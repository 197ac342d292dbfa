"""Files that a kill at any instant leaves whole: written beside the target, then renamed over it.

Every write goes to a temporary file named ``.<name>.<random>.tmp`` in the target's folder, is
flushed and fsynced, and replaces the target with one ``os.replace`` (atomic on POSIX and
Windows); the folder is fsynced after, so the rename survives a power cut too. A process killed
mid-write leaves the old file and a stray temporary, which :func:`remove_stale_temporaries`
deletes on the next start.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

__all__ = ["atomic_write_bytes", "atomic_write_text", "remove_stale_temporaries"]

STALE_AFTER_S = 60.0
"""A temporary older than this belongs to no write still under way."""


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # not POSIX (no directory handles): the rename is all there is
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Replace ``path`` with ``data`` atomically (its folder must exist).

    The new file keeps the permissions of the one it replaces (else ``0o644``).
    """
    target = Path(path)
    try:
        mode = target.stat().st_mode & 0o777
    except OSError:
        mode = 0o644
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        os.fchmod(fd, mode)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_dir(target.parent)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """:func:`atomic_write_bytes` of ``text`` in UTF-8."""
    atomic_write_bytes(path, text.encode())


def remove_stale_temporaries(
    folder: str | os.PathLike[str], name: str = "*", older_than_s: float = STALE_AFTER_S
) -> list[Path]:
    """Delete the temporaries that killed writes of ``name`` (a glob) left in ``folder``.

    Only those older than ``older_than_s`` go: a younger one may be another process's write
    under way. Returns the paths removed.
    """
    removed = []
    cutoff = time.time() - older_than_s
    for tmp in Path(folder).glob(f".{name}.*.tmp"):
        try:
            if tmp.stat().st_mtime < cutoff:
                tmp.unlink()
                removed.append(tmp)
        except OSError:  # gone already, or not ours to delete
            continue
    return removed
