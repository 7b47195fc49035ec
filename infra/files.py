"""Atomic file writes: a temporary file in the target's folder, flushed to disk, then ``os.replace``d over the target.

A run killed mid-write leaves either the previous file or the new one, never a truncated one (checkpoints,
``progress.json``, metrics, result JSON). A write that fails because the disk is full raises
``OSError(ENOSPC, ..., target)`` naming the target, also where the writer's own error does not say so (torch's
``RuntimeError`` "unexpected pos" from a short write). Standard library only.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

#: errno values of a full disk or an exhausted quota
DISK_FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT})
#: a failed write with less than this free in the target's file system counts as a full disk
NEARLY_FULL_BYTES = 1 << 20


def free_bytes(folder: Path | str) -> int:
    """Bytes this process can still write in ``folder``'s file system (root may use the reserved blocks)."""
    st = os.statvfs(folder)
    return (st.f_bfree if os.geteuid() == 0 else st.f_bavail) * st.f_frsize


def disk_full_error(exc: BaseException, path: Path | str) -> OSError | None:
    """``OSError(ENOSPC or EDQUOT, ..., path)`` when ``exc``, raised while writing ``path``, comes from a full disk:
    an ``OSError`` with one of :data:`DISK_FULL_ERRNOS` in ``exc`` or what it was raised from, or any other error
    while ``path``'s file system has less than :data:`NEARLY_FULL_BYTES` free. None otherwise."""
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, OSError) and e.errno in DISK_FULL_ERRNOS:
            return OSError(e.errno, e.strerror or os.strerror(e.errno), str(path))
        e = e.__cause__ or e.__context__
    if not isinstance(exc, Exception):
        return None
    try:
        free = free_bytes(Path(path).parent)
    except OSError:
        return None
    if free < NEARLY_FULL_BYTES:
        return OSError(errno.ENOSPC, f"{os.strerror(errno.ENOSPC)}; {free} bytes free after the failed write",
                       str(path))
    return None


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def atomic_output(path: Path | str) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on a clean exit it is synced and renamed to ``path``, on an
    exception removed (``path`` keeps its previous content); an exception from a full disk is raised as
    :func:`disk_full_error`'s ``OSError`` naming ``path``. The folder must exist."""
    path = Path(path)
    try:
        fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        full = disk_full_error(exc, path)
        if full is not None:
            raise full from exc
        raise
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp creates 0600; give the file the mode a plain open() would
        os.replace(tmp, path)
    except BaseException as exc:
        full = disk_full_error(exc, path)  # before the partial file is removed: it holds the space that ran out
        tmp.unlink(missing_ok=True)
        if full is not None:
            raise full from exc
        raise


def atomic_write_bytes(path: Path | str, data: bytes) -> None:
    with atomic_output(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: Path | str, text: str) -> None:
    with atomic_output(path) as tmp:
        tmp.write_text(text)


def atomic_write_json(path: Path | str, data, indent: int = 2) -> None:
    atomic_write_text(path, json.dumps(data, indent=indent) + "\n")


def atomic_copy(src: Path | str, dst: Path | str) -> None:
    with atomic_output(dst) as tmp:
        shutil.copyfile(src, tmp)
