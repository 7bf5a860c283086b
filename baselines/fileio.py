"""Crash-safe output: a file or a whole folder is either entirely old or entirely new.

- :func:`atomic_path` / :func:`atomic_write`: a file is written under a temporary name beside
  it and renamed onto it (``os.replace``), so a kill never leaves it half-written.
- :func:`replaced_folder`: a results folder is written as a temporary sibling
  (``.NAME.tmp-PID-XXXX``, same parent) and swapped in with one rename (Linux: an atomic
  exchange, ``renameat2(RENAME_EXCHANGE)``; elsewhere two renames), so a kill leaves the old
  folder or the new one, never a mix. Entries of the old folder that are not outputs (the user's
  own files, other result folders) are carried over into the new one. Siblings left by a killed
  run (their PID is gone) are cleaned up by the next run, their non-output entries carried over
  first: nothing of the user's is deleted.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import functools
import os
import shutil
import stat
import sys
import tempfile
from collections.abc import Collection, Iterator
from pathlib import Path
from typing import Any

__all__ = ["atomic_path", "atomic_write", "replaced_folder", "move_aside", "pid_alive"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _prefix(target: Path, tag: str) -> str:
    return f".{target.name}.{tag}-{os.getpid()}-"


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except (OSError, IndexError):
        return True


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` (same suffix) to write to; renamed onto ``path`` when
    the block ends without error, removed otherwise."""
    path = Path(path)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=_prefix(path, "tmp"), suffix=path.suffix)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes the file private
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def atomic_write(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def move_aside(path: str | Path, tag: str) -> Path:
    """Rename ``path`` to a fresh hidden sibling ``.NAME.TAG-PID-XXXX`` and return it."""
    path = Path(path)
    aside = Path(tempfile.mkdtemp(dir=path.parent, prefix=_prefix(path, tag)))
    os.rename(path, aside)  # onto the empty folder mkdtemp made: POSIX allows it
    return aside


@functools.lru_cache(maxsize=1)
def _renameat2() -> Any:
    if not sys.platform.startswith("linux"):
        return None
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically; False where the system or file system cannot."""
    fn = _renameat2()
    if fn is None:
        return False
    at_fdcwd, rename_exchange = -100, 2
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _carry_over(src: Path, dst: Path, ours: Collection[str]) -> list[Path]:
    """Move the entries of ``src`` not named in ``ours`` into ``dst``; return those that could
    not be moved (a name taken in ``dst``, another file system)."""
    kept = []
    for entry in sorted(src.iterdir()):
        if entry.name in ours:
            continue
        target = dst / entry.name
        try:
            if os.path.lexists(target):
                raise FileExistsError(target)
            os.rename(entry, target)
        except OSError:
            kept.append(entry)
    return kept


def _retire(old: Path, out: Path, ours: Collection[str]) -> None:
    """Carry the user's entries of a retired folder into ``out``, then delete it (or keep it,
    with a warning, when some could not be carried)."""
    kept = _carry_over(old, out, ours) if out.is_dir() else [p for p in old.iterdir() if p.name not in ours]
    if kept:
        print(f"warning: kept {old}: it holds {', '.join(p.name for p in kept)} (not outputs; move them by hand)",
              file=sys.stderr)
    else:
        shutil.rmtree(old, ignore_errors=True)


def _sweep(out: Path, ours: Collection[str]) -> None:
    """Clean up siblings of ``out`` left by killed runs (their process is gone)."""
    for tag in ("tmp", "old"):
        head = f".{out.name}.{tag}-"
        for sibling in out.parent.iterdir():
            if not sibling.name.startswith(head):
                continue
            pid = sibling.name[len(head):].split("-", 1)[0]
            if not pid.isdigit() or int(pid) == os.getpid() or pid_alive(int(pid)):
                continue
            if sibling.is_dir() and not sibling.is_symlink():
                _retire(sibling, out, ours)


@contextlib.contextmanager
def replaced_folder(out: str | Path, ours: Collection[str]) -> Iterator[Path]:
    """Yield an empty temporary folder beside ``out`` to write outputs into; when the block ends
    without error it replaces ``out`` in one step (see the module doc; entries of the old ``out``
    whose names are not in ``ours`` are carried over); on error it is removed and ``out`` stays
    as it was."""
    out = Path(os.path.realpath(out))
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=_prefix(out, "tmp")))
    swapped = False
    try:
        yield tmp
        os.chmod(tmp, stat.S_IMODE(out.stat().st_mode) if out.is_dir() else 0o777 & ~_umask())
        if not out.exists():
            os.rename(tmp, out)
            swapped = True
        else:
            if _exchange(tmp, out):
                old = tmp
            else:
                old = move_aside(out, "old")
                os.rename(tmp, out)
            swapped = True
            _retire(old, out, ours)
    finally:
        if not swapped:
            shutil.rmtree(tmp, ignore_errors=True)
    _sweep(out, ours)
