"""Where numba keeps the compiled kernels (``@njit(cache=True)``) when it cannot itself.

numba caches a kernel beside its source (``__pycache__``) or, where that is read-only, in the
user's cache directory (``~/.cache/numba``). Where neither can be written (a package
installed read-only and no writable home, as in a container with a read-only root file
system) numba refuses ``cache=True`` with a ``RuntimeError`` traceback when the kernel module
is imported, so every command failed. Then the kernels are cached in a directory of this
user's own under the temporary directory; numba's own ``NUMBA_CACHE_DIR`` still wins.

Why the ownership checks: a cached kernel is machine code that numba loads and runs, so a
directory another user could have made or can write (a predictable name in a shared
``/tmp``) is not used; a fresh private directory (compiled again in each process) is.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from pathlib import Path


def _private(d: Path) -> bool:
    """``d`` exists (made now if not, mode 0700), is this user's and only this user's."""
    with contextlib.suppress(FileExistsError):
        d.mkdir(mode=0o700)
    st = os.lstat(d)
    mine = not hasattr(os, "getuid") or st.st_uid == os.getuid()
    return stat.S_ISDIR(st.st_mode) and mine and not st.st_mode & (stat.S_IWGRP | stat.S_IWOTH)


def _numba_can_cache(module_file: str) -> bool:
    """Whether one of numba's own locations (beside the source, the user's cache) works."""
    from numba.core import caching

    for locator in (caching.InTreeCacheLocator, caching.UserWideCacheLocator):
        # the locators read only the function's first line number and the file's path
        with contextlib.suppress(Exception):
            if locator.from_function(_numba_can_cache, module_file) is not None:
                return True
    return False


def ensure_cache_dir(module_file: str) -> None:
    """Call after ``import numba``, before the module's ``@njit(cache=True)`` kernels."""
    from numba.core import config

    if config.CACHE_DIR or _numba_can_cache(module_file):
        return
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    d = Path(tempfile.gettempdir()) / f"bbs-replay-numba-{uid}"
    try:
        ok = _private(d)
    except OSError:
        ok = False
    config.CACHE_DIR = str(d if ok else tempfile.mkdtemp(prefix="bbs-replay-numba-"))
