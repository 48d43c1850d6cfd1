"""One run per run dir: an exclusive ``fcntl.flock`` on ``run_dir/.lock``, held for the run's life.

Why ``flock`` (and not a pid file created with ``O_CREAT | O_EXCL``): the kernel grants the
lock to exactly one open file description at a time and drops it when its owner exits, however
it exits (``kill -9`` included). So acquisition is atomic, a crashed run leaves no stale lock
(only a stale, unlocked file), and taking over needs no guess about whether a pid is alive or
has been reused. The file holds the owner's pid, for the message only; its content never
decides who owns the dir (a file with garbage in it and no lock on it is simply free).

Acquisition, race-free against a releaser unlinking the file: open (creating) the path, take
``LOCK_EX | LOCK_NB``, then check that the path still names the inode just locked; if a
releaser unlinked it in between, retry on the new file. Release unlinks the path while still
holding the lock, then closes the descriptor.

Within one process the lock is re-entrant (a count per run dir): ``start()`` and ``run()`` of
:mod:`cascade_rl.training.run` and the command's boundary may each take it. Local file systems
only (``flock`` over NFS is emulated or absent).
"""

from __future__ import annotations

import errno
import fcntl
import os
import stat
import threading
from pathlib import Path

__all__ = ["RunLock", "RunDirBusy", "check_run_dir_free"]

#: run dir lock path (resolved) -> [fd, count] of the locks this process holds
_HELD: dict[str, list[int]] = {}
_GUARD = threading.Lock()
#: a lock file larger than this is not one of ours (it holds a pid)
_MAX_LOCK_BYTES = 64


class RunDirBusy(ValueError):
    """Another live process owns the run dir, or its lock file is not a lock file."""


def _owner_text(path: Path) -> str:
    """``process 1234`` from the lock file's pid, for the message (``another process`` when it
    is not a small positive integer: the pid is informational)."""
    try:
        with open(path, "rb") as f:
            text = f.read(_MAX_LOCK_BYTES + 1).decode("ascii", "replace").strip()
    except OSError:
        return "another process"
    if text.isdigit() and len(text) <= 10 and 0 < int(text) < 2**31:
        return f"process {int(text)}"
    return "another process"


def _check_lock_path(path: Path) -> None:
    """A named error for a lock path that is not a regular file (a folder, a symlink, a FIFO,
    a device) or that is too big to be one of ours."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    if stat.S_ISLNK(st.st_mode):
        what = "a symlink"
    elif stat.S_ISDIR(st.st_mode):
        what = "a directory"
    elif not stat.S_ISREG(st.st_mode):
        what = "not a regular file"
    elif st.st_size > _MAX_LOCK_BYTES:
        what = f"a {st.st_size}-byte file, not a lock file (it holds a pid)"
    else:
        return
    raise RunDirBusy(f"run dir {path.parent}: its lock file {path} is {what}; remove it if no "
                     "run uses this dir, or choose another hydra.run.dir")


def _busy(path: Path) -> RunDirBusy:
    return RunDirBusy(f"run dir {path.parent} is in use by {_owner_text(path)} (lock file "
                      f"{path}); choose another hydra.run.dir or wait for it to finish")


def check_run_dir_free(run_dir: str | os.PathLike) -> None:
    """Refuses a run dir another process holds, without creating or changing anything (a probe
    before any work; :class:`RunLock` is what excludes).

    Raises:
        RunDirBusy: the dir is locked by another process, or its lock file is not a lock file.
    """
    path = Path(run_dir) / ".lock"
    _check_lock_path(path)
    if str(path.resolve()) in _HELD:
        return
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except FileNotFoundError:
        return
    except OSError as err:
        raise RunDirBusy(f"cannot read the lock file {path}: {err.strerror}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        raise _busy(path) from None
    finally:
        os.close(fd)  # closing drops the probe's shared lock


class RunLock:
    """``with RunLock(run_dir):`` — this process holds ``run_dir/.lock`` (an exclusive
    ``flock``; the file holds its pid) while it runs; the file is removed on release.

    Raises:
        RunDirBusy: another process holds the lock (the message names its pid), or the lock
            path is a directory, a symlink, a special file or too big to be a lock file.

    Examples:
        >>> import tempfile
        >>> d = tempfile.mkdtemp()
        >>> with RunLock(d):
        ...     (Path(d) / ".lock").read_text() == str(os.getpid())
        True
        >>> (Path(d) / ".lock").exists()
        False
    """

    def __init__(self, run_dir: str | os.PathLike):
        self.path = Path(run_dir) / ".lock"
        self._held = False

    def _key(self) -> str:
        return str(self.path.parent.resolve() / self.path.name)

    def acquire(self) -> None:
        """Takes the lock (creating the run dir if needed); re-entrant within a process."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        key = self._key()
        with _GUARD:
            if key in _HELD:
                _HELD[key][1] += 1
                self._held = True
                return
            for _ in range(100):  # retries only while a releaser unlinks under us
                _check_lock_path(self.path)
                try:
                    fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC,
                                 0o644)
                except OSError as err:
                    if err.errno in (errno.ELOOP, errno.EISDIR):
                        _check_lock_path(self.path)
                    raise RunDirBusy(f"cannot open the lock file {self.path}: "
                                     f"{err.strerror}") from None
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    os.close(fd)
                    raise _busy(self.path) from None
                try:
                    same = os.stat(self.path, follow_symlinks=False).st_ino == os.fstat(fd).st_ino
                except FileNotFoundError:
                    same = False
                if not same:  # unlinked by its releaser after our open: lock the new file
                    os.close(fd)
                    continue
                os.ftruncate(fd, 0)
                os.write(fd, str(os.getpid()).encode())
                _HELD[key] = [fd, 1]
                self._held = True
                return
        raise RunDirBusy(f"cannot take the lock {self.path}: it keeps being replaced")

    def release(self) -> None:
        """Drops this hold; the last one removes the file and unlocks."""
        if not self._held:
            return
        self._held = False
        key = self._key()
        with _GUARD:
            held = _HELD.get(key)
            if held is None:
                return
            held[1] -= 1
            if held[1] > 0:
                return
            del _HELD[key]
            try:
                self.path.unlink()  # still locked: no one else can own this inode now
            except OSError:
                pass
            os.close(held[0])

    def __enter__(self) -> RunLock:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()
