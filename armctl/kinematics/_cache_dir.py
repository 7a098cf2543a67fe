"""Where numba keeps armctl's compiled kernels, chosen before numba is first imported.

numba caches a compiled function next to its source by default, which fails for a pip install
into a read-only site-packages. Unless the user has set NUMBA_CACHE_DIR, armctl points it at
a per-user cache directory: $XDG_CACHE_HOME/armctl/numba (~/.cache/armctl/numba), or a
directory under the system temp dir when that cannot be created. numba reads the variable
once, at import, so `armctl.kinematics` imports this module first.

Within it each version of the kernels' sources gets its own directory (`source_tag`): numba
checks only the timestamp of the file that defines a cached function, not of the files whose
functions it inlined, so after a `git pull` that changed `ik/step.py` alone it would load the
old step compiled into `ik/kernel.py`'s kernels, and answer as the old code did.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent  # armctl/
KERNEL_SOURCES = ("kinematics", "bench")  # the subpackages that define numba kernels
STALE_DAYS = 14  # another version's directory unused this long is removed


def source_tag(package: Path = PACKAGE) -> str:
    """A digest of every kernel source file's name and bytes (about 2 ms)."""
    digest = hashlib.sha1()
    for sub in KERNEL_SOURCES:
        for path in sorted((package / sub).rglob("*.py")):
            digest.update(str(path.relative_to(package)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def user_cache_dir() -> Path:
    """The directory for compiled kernels (created); a temp dir when home is not writable."""
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    user = os.getuid() if hasattr(os, "getuid") else "user"
    for path in (base / "armctl" / "numba",
                 Path(tempfile.gettempdir()) / f"armctl-{user}" / "numba"):
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(path, os.W_OK):
            return path
    return Path(tempfile.mkdtemp(prefix="armctl-numba-"))


def versioned(root: Path, tag: str) -> Path:
    """root/<tag> (created), after removing the other versions' directories under root that
    nobody has used for STALE_DAYS."""
    here = root / tag
    here.mkdir(exist_ok=True)
    os.utime(here)  # used now
    old = time.time() - STALE_DAYS * 86400
    for other in root.iterdir():
        if other != here and len(other.name) == len(tag) and other.is_dir():
            try:
                if other.stat().st_mtime < old:
                    shutil.rmtree(other, ignore_errors=True)
            except OSError:
                pass
    return here


def configure() -> None:
    if not os.environ.get("NUMBA_CACHE_DIR"):
        os.environ["NUMBA_CACHE_DIR"] = str(versioned(user_cache_dir(), source_tag()))
    config = sys.modules.get("numba.core.config")
    if config is not None and not config.CACHE_DIR:
        # numba was imported first and read no NUMBA_CACHE_DIR: it would cache next to the
        # sources, by their timestamps alone; its locators read this setting per kernel
        config.CACHE_DIR = os.environ["NUMBA_CACHE_DIR"]


configure()
