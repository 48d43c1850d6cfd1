"""Atomic file writes (a temporary file in the same folder, fsync, then rename) and bounded
JSON reads.

A reader (or a run killed mid-write) sees the old file or the new one, never a partial one; a
write that fails (a full disk, a read-only folder, a folder in the way) raises ``OSError``
naming the target file and leaves the old one as it was. The file gets the permissions a plain
``open(path, "w")`` would give (``0666 & ~umask``, so 0644 under the usual umask), not
``mkstemp``'s private 0600.

:func:`read_json_file` reads a JSON file given by a user (a ``sweep.json``, a
``transfer.json``): a regular file (a symlink to one is fine; ``/dev/zero``, a FIFO or a folder
is not) of at most :data:`MAX_JSON_BYTES`, nested at most :data:`MAX_JSON_DEPTH` deep.
"""

from __future__ import annotations

import io
import json
import os
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import torch

__all__ = ["atomic_write", "atomic_save", "atomic_write_text", "atomic_write_json",
           "read_json_file", "links_below", "real_dir", "MAX_JSON_BYTES", "MAX_JSON_DEPTH"]

#: The largest JSON file :func:`read_json_file` reads (a 99-pair ``sweep.json`` is ~170 kB).
MAX_JSON_BYTES = 64 * 2**20
#: The deepest nesting :func:`read_json_file` accepts (the project's files nest 4 deep).
MAX_JSON_DEPTH = 32


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: str | os.PathLike, write: Callable[[IO[bytes]], Any], *,
                 root: str | os.PathLike | None = None) -> Path:
    """Calls ``write(f)`` on a temporary binary file beside ``path``, then renames it to ``path``
    (a symlink at ``path`` is replaced, its target untouched). With ``root`` (a run dir), the
    folders from ``root`` down to ``path``'s are real ones (:func:`real_dir`: a planted symlink
    on the way is replaced, not followed).

    Returns:
        The path written.
    """
    path = Path(path)
    tmp = None
    try:
        if path.is_dir() and not path.is_symlink():
            raise IsADirectoryError(21, "Is a directory (an output file is needed)", str(path))
        if root is not None:
            real_dir(root, path.parent)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except OSError as err:  # name the target, not the temporary file
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
        if err.strerror and err.filename != str(path):
            raise type(err)(err.errno, err.strerror, str(path)) from err
        raise
    except BaseException:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def links_below(root: str | os.PathLike, path: str | os.PathLike) -> list[Path]:
    """The symlinks among the folders from ``root`` (excluded) down to ``path`` (included), for
    a ``path`` inside ``root``; ``[]`` for a path outside it (an absolute output elsewhere is
    the user's).

    Examples:
        >>> import tempfile
        >>> d = Path(tempfile.mkdtemp())
        >>> (d / ".hydra").symlink_to(tempfile.gettempdir())
        >>> [p.name for p in links_below(d, d / ".hydra" / "config.yaml")]
        ['.hydra']
    """
    root, path = Path(os.path.abspath(root)), Path(os.path.abspath(path))
    try:
        parts = path.relative_to(root).parts
    except ValueError:
        return []
    out, here = [], root
    for part in parts:
        here = here / part
        if here.is_symlink():
            out.append(here)
    return out


def real_dir(root: str | os.PathLike, folder: str | os.PathLike) -> Path:
    """Creates ``folder`` (inside ``root``) and the folders above it down from ``root``, each a
    real folder: a symlink on the way is removed and replaced by an empty folder (its target
    untouched), so nothing written there follows a link out of ``root``.

    Returns:
        ``folder``.
    """
    root, folder = Path(os.path.abspath(root)), Path(os.path.abspath(folder))
    root.mkdir(parents=True, exist_ok=True)
    try:
        parts = folder.relative_to(root).parts
    except ValueError:
        folder.mkdir(parents=True, exist_ok=True)
        return folder
    here = root
    for part in parts:
        here = here / part
        if here.is_symlink():
            here.unlink()
        if not here.is_dir():
            here.mkdir()
    return folder


def atomic_save(obj: Any, path: str | os.PathLike) -> Path:
    """``torch.save`` atomically (serialised in memory first, so a failed write is an
    ``OSError`` naming ``path``, not torch's ``RuntimeError``)."""
    buf = io.BytesIO()
    torch.save(obj, buf)
    return atomic_write(path, lambda f: f.write(buf.getbuffer()))


def atomic_write_text(text: str, path: str | os.PathLike, *,
                      root: str | os.PathLike | None = None) -> Path:
    """Writes ``text`` (UTF-8) atomically (``root``: see :func:`atomic_write`)."""
    return atomic_write(path, lambda f: f.write(text.encode()), root=root)


def atomic_write_json(obj: Any, path: str | os.PathLike, *,
                      root: str | os.PathLike | None = None) -> Path:
    """Writes ``obj`` as indented JSON atomically (``root``: see :func:`atomic_write`)."""
    return atomic_write_text(json.dumps(obj, indent=2, sort_keys=False) + "\n", path, root=root)


def _depth(text: str) -> int:
    """The deepest ``[``/``{`` nesting of JSON text (brackets inside strings skipped)."""
    depth = deepest = 0
    in_string = escaped = False
    for c in text:
        if in_string:
            if escaped:
                escaped = False
            elif c == "\\":
                escaped = True
            elif c == '"':
                in_string = False
        elif c == '"':
            in_string = True
        elif c in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif c in "]}":
            depth -= 1
    return deepest


def read_json_file(path: str | os.PathLike, *, max_bytes: int = MAX_JSON_BYTES,
                   max_depth: int = MAX_JSON_DEPTH) -> Any:
    """The JSON document in ``path``, read with bounds.

    Raises:
        ValueError: naming the file: not a regular file (a folder, a device such as
            ``/dev/zero``, a FIFO, a dangling symlink), larger than ``max_bytes``, nested
            deeper than ``max_depth``, not UTF-8 or not JSON.
        OSError: it cannot be read (permissions).

    Examples:
        >>> read_json_file("/dev/zero")
        Traceback (most recent call last):
        ...
        ValueError: /dev/zero is not a regular file (a character device): a JSON file is needed
    """
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        what = "a dangling symlink" if path.is_symlink() else "not found"
        raise ValueError(f"{path} is {what}: a JSON file is needed") from None
    if not stat.S_ISREG(st.st_mode):
        kind = {stat.S_IFDIR: "a folder", stat.S_IFCHR: "a character device",
                stat.S_IFBLK: "a block device", stat.S_IFIFO: "a FIFO",
                stat.S_IFSOCK: "a socket"}.get(stat.S_IFMT(st.st_mode), "a special file")
        raise ValueError(f"{path} is not a regular file ({kind}): a JSON file is needed")
    if st.st_size > max_bytes:
        raise ValueError(f"{path} is {st.st_size / 2**20:.1f} MiB, more than the "
                         f"{max_bytes / 2**20:.0f} MiB a result file may have")
    with open(path, "rb") as f:
        data = f.read(max_bytes + 1)  # bounded even if the file grows while read
    if len(data) > max_bytes:
        raise ValueError(f"{path} is more than the {max_bytes / 2**20:.0f} MiB a result file "
                         "may have")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ValueError(f"{path} is not UTF-8 text ({err.reason} at byte {err.start})") from None
    depth = _depth(text)
    if depth > max_depth:
        raise ValueError(f"{path} nests {depth} levels deep (allowed {max_depth}): not a "
                         "result file")
    try:
        return json.loads(text)
    except ValueError as err:  # json.JSONDecodeError
        raise ValueError(f"{path} is not valid JSON ({err})") from None
