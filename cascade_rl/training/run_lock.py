"""One run per run dir: a lock file holding the owner's pid (stale locks are taken over)."""

from __future__ import annotations

import errno
import os
from pathlib import Path

__all__ = ["RunLock", "RunDirBusy"]


class RunDirBusy(ValueError):
    """Another live process owns the run dir."""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except OSError as err:
        return err.errno == errno.EPERM  # exists, another user's
    return True


class RunLock:
    """``with RunLock(run_dir):`` — ``run_dir/.lock`` holds this process's pid while it runs.

    A lock left by a process that no longer exists (a killed run) is stale and taken over.

    Raises:
        RunDirBusy: a live process (not this one) holds the lock; the message names it.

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

    def acquire(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                try:
                    owner = int(self.path.read_text().strip() or 0)
                except (OSError, ValueError):
                    owner = 0
                if owner and owner != os.getpid() and _alive(owner):
                    raise RunDirBusy(f"run dir {self.path.parent} is in use by process {owner} "
                                     f"(lock file {self.path}); choose another hydra.run.dir "
                                     "or wait for it to finish") from None
                self.path.unlink(missing_ok=True)  # stale: its owner is gone
                continue
            with os.fdopen(fd, "w") as f:
                f.write(str(os.getpid()))
            return
        raise RunDirBusy(f"cannot take the lock {self.path}")

    def release(self) -> None:
        try:
            if self.path.read_text().strip() == str(os.getpid()):
                self.path.unlink()
        except OSError:
            pass

    def __enter__(self) -> RunLock:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()
