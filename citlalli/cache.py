"""On-disk cache of derived data (``.npz`` arrays, never pickle, or a library's own file),
keyed by its parameters.

The cache lives in ``$CITLALLI_CACHE_DIR``, else ``$XDG_CACHE_HOME/citlalli``, else
``~/.cache/citlalli``. A key is the SHA-256 of the parameters as canonical JSON plus a format
version, so changing any parameter builds a new entry and never reads a stale one.

What the cache promises (``docs/reliability.md``):

* **Atomic entries.** An entry is written to a temporary file in the cache folder and renamed,
  so a killed build never leaves a half-written entry under the entry's name. Temporary files a
  killed build left behind are removed by the next cache access (when the process that wrote
  them is gone, or they are an hour old).
* **Damage is detected and repaired.** An ``.npz`` entry is checked by the zip CRC of every
  array and against the list of arrays it was written with; any other file carries a CRC-32
  side file. A truncated, emptied or bit-flipped entry, or one that cannot be read for any other
  reason, is reported in one line on stderr, removed and built again. It never crashes the
  command, and the next command does not see it.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile
import time
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import numpy as np

T = TypeVar("T")

#: Version of the entries' layout (2: with a manifest); part of every key.
FORMAT = 2
#: Name of the array inside every ``.npz`` entry that lists the entry's arrays (name, dtype and
#: shape of each, :func:`_layout`; entries written before the layouts list the names only).
MANIFEST = "__citlalli_arrays__"
#: Suffix of the temporary files an entry is written to before it is renamed.
TMP_SUFFIX = ".citlalli-tmp"
#: A temporary file older than this (s) is stale even if its process id is in use again.
STALE_TMP_AGE_S = 3600.0


def cache_dir() -> Path:
    """The cache folder (created on demand; stale temporary files in it are removed)."""
    root = os.environ.get("CITLALLI_CACHE_DIR")
    if root:
        path = Path(root)
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        path = (Path(xdg) if xdg else Path.home() / ".cache") / "citlalli"
    try:
        path.mkdir(parents=True, exist_ok=True)
        if not os.access(path, os.W_OK | os.X_OK):
            raise PermissionError(13, "not writable")
    except OSError as exc:
        from citlalli.errors import ConfigError

        raise ConfigError(
            "cache folder ($CITLALLI_CACHE_DIR, else $XDG_CACHE_HOME/citlalli or "
            "~/.cache/citlalli)",
            str(path),
            f"a folder citlalli can create and write ({exc.strerror or exc})",
        ) from None
    remove_stale_temporaries(path)
    return path


def cache_key(kind: str, params: dict) -> str:
    text = json.dumps({"kind": kind, "format": FORMAT, **params}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def note(message: str) -> None:
    """One line on stderr about the cache (a damaged entry, a rebuild)."""
    print(f"citlalli: note: {message}", file=sys.stderr, flush=True)


def process_alive(pid: int) -> bool:
    """Whether process ``pid`` runs (on this machine): a temporary file it writes is its own."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


#: The file a process leaves in a compiled-code folder while it runs (``<pid>`` in it).
IN_USE_FOLDER = ".in-use"
#: A compiled-code folder touched within this time is taken to be in use (s).
RECENT_USE_S = 3600.0


def mark_in_use(folder: Path) -> Path | None:
    """Register this process as a user of the compiled-code ``folder``: a file named by its pid
    in ``folder/.in-use``, removed when the process exits (``atexit``); a killed process's file
    is ignored once the process no longer runs (:func:`process_alive`). Returns the file, or
    None if the folder cannot be written."""
    import atexit

    marker = folder / IN_USE_FOLDER / str(os.getpid())
    try:
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.touch()
    except OSError:
        return None
    atexit.register(lambda: marker.unlink(missing_ok=True))
    return marker


def folder_in_use(folder: Path, now: float | None = None) -> bool:
    """Whether a compiled-code ``folder`` is in use: a running process registered in it
    (:func:`mark_in_use`), or it was touched within :data:`RECENT_USE_S`."""
    now = time.time() if now is None else now
    try:
        if now - folder.stat().st_mtime < RECENT_USE_S:
            return True
        users = list((folder / IN_USE_FOLDER).iterdir())
    except FileNotFoundError:
        return False
    except OSError:
        return True  # unreadable: leave it alone
    for u in users:
        try:
            if process_alive(int(u.name)):
                return True
            u.unlink(missing_ok=True)  # a killed process's
        except (ValueError, OSError):
            continue
    return False


def prune_old_folders(root: Path, current: Path, keep: int, now: float | None = None) -> list[Path]:
    """Remove the compiled-code folders of ``root`` beyond the ``keep`` most recently used
    (``current`` apart) that no process uses (:func:`folder_in_use`); returns those removed.

    Several checkouts or environments of citlalli on one machine each have their own folder
    (their sources differ); a folder another running process loads its kernels from is never
    removed under it.
    """
    import shutil

    try:
        old = sorted(
            (p for p in root.iterdir() if p.is_dir() and p != current),
            key=lambda p: p.stat().st_mtime,
        )
    except OSError:
        return []  # another process is pruning too
    removed = []
    for p in old[: max(0, len(old) - keep)]:
        if not folder_in_use(p, now):
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


def remove_stale_temporaries(folder: Path) -> int:
    """Remove temporary files of builds that were killed; returns how many were removed.

    A temporary file is named ``.<entry>.<pid>.<random>.citlalli-tmp``: it is stale when that
    process no longer runs, or when it is older than :data:`STALE_TMP_AGE_S`.
    """
    removed = 0
    now = time.time()
    for p in folder.glob(f".*{TMP_SUFFIX}"):
        parts = p.name.split(".")
        try:
            pid = int(parts[-3])
        except (IndexError, ValueError):
            pid = -1
        try:
            old = now - p.stat().st_mtime > STALE_TMP_AGE_S
            if old or pid <= 0 or not process_alive(pid):
                p.unlink()
                removed += 1
        except OSError:
            pass  # gone already, or another process is removing it
    return removed


def write_atomic(path: Path, write: Callable[[Path], None], suffix: str = "") -> None:
    """Call ``write(tmp)`` to write a temporary file beside ``path``, then rename it to ``path``:
    a reader sees the old file or the new one, never a torn one.

    The temporary file is removed if ``write`` fails or the process is interrupted. ``suffix``
    ends its name (a writer that picks the format by the extension, as OpenCV does, needs it).
    """
    fd, tmp = tempfile.mkstemp(
        dir=path.parent, prefix=f".{path.name}.{os.getpid()}.", suffix=TMP_SUFFIX + suffix
    )
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _file_crc(path: Path) -> int:
    crc = 0
    with open(path, "rb") as fh:
        while chunk := fh.read(1 << 22):
            crc = zlib.crc32(chunk, crc)
    return crc


def _damaged(path: Path, exc: BaseException) -> None:
    why = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    note(f"damaged cache entry {path} ({why}); removed, building it again")
    for p in (path, _crc_path(path)):
        try:
            p.unlink(missing_ok=True)
        except OSError:
            pass


def _crc_path(path: Path) -> Path:
    return path.with_name(path.name + ".crc32")


def _layout(name: str, a: np.ndarray) -> str:
    """A manifest line: the array's name, dtype and shape (``patterns;<i8;1000x4``)."""
    return f"{name};{a.dtype.str};{'x'.join(map(str, a.shape))}"


def _load_npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}  # reading each array checks its zip CRC
    manifest = arrays.pop(MANIFEST, None)
    lines = [] if manifest is None else [str(x) for x in np.ravel(manifest)]
    if manifest is None or sorted(x.split(";")[0] for x in lines) != sorted(arrays):
        raise ValueError("the arrays in it are not the ones it was written with")
    for line in lines:  # entries written since the manifest has layouts: dtype and shape too
        name = line.split(";")[0]
        if ";" in line and line != _layout(name, arrays[name]):
            got = _layout(name, arrays[name])
            raise ValueError(f"array {got} is not the {line} it was written as")
    return arrays


def cached_arrays(
    kind: str,
    params: dict,
    build: Callable[[], dict[str, np.ndarray]],
    refresh: bool = False,
) -> dict[str, np.ndarray]:
    """Arrays for ``params`` from the cache, or built by ``build()`` and stored."""
    path = cache_dir() / f"{kind}-{cache_key(kind, params)}.npz"
    if path.is_file() and not refresh:
        try:
            return _load_npz(path)
        except Exception as exc:  # any damage: the entry is rebuilt, never fatal
            _damaged(path, exc)
    arrays = build()
    if MANIFEST in arrays:
        raise ValueError(f"{MANIFEST} is a reserved array name")
    manifest = np.array(sorted(_layout(k, np.asarray(a)) for k, a in arrays.items()), dtype=np.str_)

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays, **{MANIFEST: manifest})
            fh.flush()
            os.fsync(fh.fileno())

    _store(path, write)
    return arrays


def _store(path: Path, write: Callable[[Path], None]) -> bool:
    """Write an entry; a full disk or a refused write is a note, not an error: the cache
    only saves time, and the caller has what it built."""
    try:
        write_atomic(path, write)
    except OSError as exc:
        note(f"could not write cache entry {path} ({exc.strerror or exc}); going on without it")
        return False
    return True


def cached_file(
    path: Path,
    load: Callable[[Path], T],
    build: Callable[[], T],
    save: Callable[[T, Path], None],
    refresh: bool = False,
) -> T:
    """An object stored in a file of a library's own format (``path``, inside the cache).

    The file is checked against a CRC-32 side file written with it; a file that fails the
    check or that ``load`` cannot read is reported, removed and built again.
    """
    crc_path = _crc_path(path)
    if path.is_file() and not refresh:
        try:
            want = int(crc_path.read_text().strip())
            got = _file_crc(path)
            if got != want:
                raise ValueError(f"CRC-32 {got:08x}, written as {want:08x}")
            return load(path)
        except Exception as exc:
            _damaged(path, exc)
    obj = build()
    crc: list[int] = []

    def write(tmp: Path) -> None:
        save(obj, tmp)
        crc.append(_file_crc(tmp))

    # The side file first: a kill between the two leaves a file that fails its check.
    try:
        crc_path.unlink(missing_ok=True)
    except OSError:
        pass
    if _store(path, write):
        _store(crc_path, lambda tmp: tmp.write_text(f"{crc[0]}\n"))
    return obj
