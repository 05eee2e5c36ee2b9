"""Where numba cannot cache a kernel itself (a read-only install and no writable home), the
kernels are cached in a private directory of this user's under the temporary directory."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from numba.core import config

from bbs_replay import jitcache
from bbs_replay.policies import kernels

ROOT = Path(__file__).resolve().parents[1]


def test_numbas_own_places_are_used_where_they_work() -> None:
    assert jitcache._numba_can_cache(kernels.__file__)


@pytest.fixture
def nowhere(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    """numba's own locations all refused; the temporary directory is ``tmp_path``."""
    monkeypatch.setattr(jitcache, "_numba_can_cache", lambda _f: False)
    monkeypatch.setattr(config, "CACHE_DIR", "")
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path))
    return tmp_path


def test_a_private_directory_under_the_temporary_one(nowhere: Path) -> None:
    jitcache.ensure_cache_dir(kernels.__file__)
    d = Path(config.CACHE_DIR)
    assert d.parent == nowhere and d.name.startswith("bbs-replay-numba-")
    assert stat.S_IMODE(os.stat(d).st_mode) == 0o700


def test_a_directory_others_can_write_is_not_used(nowhere: Path) -> None:
    planted = nowhere / f"bbs-replay-numba-{os.getuid()}"
    planted.mkdir()
    planted.chmod(0o777)  # another user could have put machine code in it
    jitcache.ensure_cache_dir(kernels.__file__)
    d = Path(config.CACHE_DIR)
    assert d != planted and d.parent == nowhere
    assert stat.S_IMODE(os.stat(d).st_mode) == 0o700


def test_numbas_own_setting_wins(nowhere: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(config, "CACHE_DIR", "/somewhere/chosen")
    jitcache.ensure_cache_dir(kernels.__file__)
    assert config.CACHE_DIR == "/somewhere/chosen"


def test_a_kernel_compiles_and_is_cached_there_in_a_fresh_process(tmp_path: Path) -> None:
    code = textwrap.dedent("""
        from bbs_replay import jitcache
        jitcache._numba_can_cache = lambda _f: False  # as on a read-only install
        from recorders import wirekernel
        import numpy as np
        print(wirekernel._u64(np.arange(8, dtype=np.uint8), 0))
    """)
    env = {**os.environ, "TMPDIR": str(tmp_path), "PYTHONPATH": str(ROOT)}
    env.pop("NUMBA_CACHE_DIR", None)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=300, cwd=tmp_path)  # fmt: skip
    assert out.returncode == 0, out.stderr
    cached = list((tmp_path / f"bbs-replay-numba-{os.getuid()}").rglob("*.nbi"))
    assert cached, out.stderr
