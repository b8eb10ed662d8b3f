"""The compiled-code cache folders of several checkouts on one machine: a folder a running
process uses is never pruned under it, and a folder removed while numba writes it is no error
(citlalli.cache.prune_old_folders, citlalli.jit)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time

from citlalli.cache import IN_USE_FOLDER, RECENT_USE_S, folder_in_use, prune_old_folders


def _folder(root, name, age_s, users=()):
    p = root / name
    (p / "kernels").mkdir(parents=True)
    for pid in users:
        (p / IN_USE_FOLDER).mkdir(exist_ok=True)
        (p / IN_USE_FOLDER / str(pid)).touch()
    t = time.time() - age_s
    os.utime(p, (t, t))
    return p


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_prune_spares_folders_in_use_and_the_newest(tmp_path):
    day = 86400.0
    current = _folder(tmp_path, "current", 0.0)
    oldest = _folder(tmp_path, "oldest", 5 * day)
    used = _folder(tmp_path, "used", 4 * day, users=[os.getpid()])
    killed = _folder(tmp_path, "killed", 3 * day, users=[_dead_pid()])
    recent = _folder(tmp_path, "recent", RECENT_USE_S / 2)
    newest_old = _folder(tmp_path, "newest_old", 2 * day)
    # Ordered by last use: oldest, used, killed, newest_old, recent; keep the newest one.
    removed = prune_old_folders(tmp_path, current, keep=1)
    assert sorted(p.name for p in removed) == ["killed", "newest_old", "oldest"]
    assert current.exists() and used.exists() and recent.exists()
    assert not oldest.exists() and not killed.exists() and not newest_old.exists()


def test_a_dead_processes_marker_does_not_hold_a_folder(tmp_path):
    p = _folder(tmp_path, "f", 2 * RECENT_USE_S, users=[_dead_pid()])
    assert not folder_in_use(p)
    assert list((p / IN_USE_FOLDER).iterdir()) == []  # the stale marker is removed
    (p / IN_USE_FOLDER / str(os.getpid())).touch()
    assert folder_in_use(p)


def test_this_process_is_registered_in_its_cache_folder():
    import citlalli

    if citlalli.NUMBA_CACHE_DIR is None:  # the user set NUMBA_CACHE_DIR
        return
    marker = os.path.join(citlalli.NUMBA_CACHE_DIR, IN_USE_FOLDER, str(os.getpid()))
    assert os.path.exists(marker)


_SAVE_RACE = """
import os, sys
sys.path.insert(0, {here!r})
from numba.core import caching
import citlalli.jit as jit
import kmod  # decorated through citlalli.jit.njit: the guard is installed
real = caching.IndexDataCacheFile.save
fails = {{"left": {fails}}}
def flaky(self, key, data):
    if fails["left"] > 0:
        fails["left"] -= 1
        raise FileNotFoundError(2, "No such file or directory", self._index_path)
    return real(self, key, data)
caching.IndexDataCacheFile.save = flaky
print(kmod.f(41))
index = [n for d, _, fs in os.walk(os.environ["NUMBA_CACHE_DIR"]) for n in fs if n.endswith(".nbi")]
print(len(index))
"""


def _race(tmp_path, fails: int) -> subprocess.CompletedProcess:
    (tmp_path / "kmod.py").write_text(
        textwrap.dedent("""
        from citlalli.jit import njit

        @njit(cache=True)
        def f(x):
            return x + 1
        """)
    )
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"), CITLALLI_JIT="1")
    code = _SAVE_RACE.format(here=str(tmp_path), fails=fails)
    return subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )


def test_a_folder_removed_while_numba_writes_is_written_again(tmp_path):
    res = _race(tmp_path, fails=1)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["42", "1"]  # the result, and the kernel cached after all
    assert "not cached" not in res.stderr


def test_a_folder_removed_twice_leaves_the_kernel_uncached_with_a_note(tmp_path):
    res = _race(tmp_path, fails=2)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["42", "0"]
    assert "compiled-code cache folder removed while writing" in res.stderr
