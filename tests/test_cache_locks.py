"""The cache's locks (baker/cache.py): writers (bake, mesh, export) share CACHE/.writers.lock and
free holds it alone; one export at a time; a lock file is never followed through a link and one
that a free removed under a waiting writer is not taken; a bake's clean-up of temporaries spares
the files a live writer is writing."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from test_cache_synthetic import build_cache

from baker import oscompat
from baker.cache import EXPORT_LOCK, WRITERS_LOCK, Cache
from baker.errors import CacheError, CacheInUse
from plugin.cli import main


def test_writers_share_and_free_waits_for_them(tmp_path):
    c = Cache(build_cache(tmp_path / "c", n_frames=2))
    with c.writing("meshed"), c.writing("exported"):  # two writers at once
        assert c.writers() == [(os.getpid(), "meshed")]  # one mark a process: the outer's
        with pytest.raises(CacheInUse, match=rf"being meshed by process {os.getpid()}"):
            with c.freeing():
                pass
    assert c.writers() == []
    with c.freeing():
        with pytest.raises(CacheInUse, match="being freed"):
            with c.writing("baked"):
                pass


def test_a_second_export_is_refused(tmp_path):
    c = Cache(build_cache(tmp_path / "c", n_frames=2))
    with c.exporting():
        with pytest.raises(CacheInUse, match="being exported"):
            with c.exporting():
                pass


@pytest.mark.parametrize("name", [WRITERS_LOCK, EXPORT_LOCK])
def test_a_lock_file_that_is_a_link_is_an_error_not_a_way_out(tmp_path, name, capsys):
    cache = build_cache(tmp_path / "c", n_frames=2)
    target = tmp_path / "elsewhere"
    (cache / name).symlink_to(target)
    with pytest.raises(CacheError, match="cannot open the lock file"):
        with Cache(cache)._flocked(name, 0):
            pass
    assert main(["export", str(cache), "--progress", "none"]) == 2
    assert "lock file" in capsys.readouterr().err
    assert not target.exists()


def test_a_lock_removed_while_waiting_for_it_is_not_taken(tmp_path, monkeypatch):
    c = Cache(build_cache(tmp_path / "c", n_frames=2))
    real_flock = oscompat.flock

    def flock_after_a_free(fd, mode):  # a free removes the file between open and flock
        (c.root / WRITERS_LOCK).unlink(missing_ok=True)
        real_flock(fd, mode)

    monkeypatch.setattr(oscompat, "flock", flock_after_a_free)
    with pytest.raises(CacheInUse, match="freed meanwhile"):
        with c.writing("exported"):
            pass


def test_a_bake_spares_a_live_writers_temporaries(tmp_path):
    c = Cache(build_cache(tmp_path / "c", n_frames=2))
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        dead = subprocess.run(
            [sys.executable, "-c", "import os; print(os.getpid())"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        mine = c.root / f"fluid.usdc.tmp-{live.pid}.usdc"
        stale = c.root / "particles" / f"fluid_0001.npz.tmp-{dead}"
        mine.write_bytes(b"in flight")
        stale.write_bytes(b"left by a killed writer")
        assert c.remove_temporaries() == 1
        assert mine.exists() and not stale.exists()
    finally:
        live.kill()
        live.wait()
