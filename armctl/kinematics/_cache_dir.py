"""Where numba keeps armctl's compiled kernels, chosen before numba is first imported.

numba caches a compiled function next to its source by default, which fails for a pip install
into a read-only site-packages. Unless the user has set NUMBA_CACHE_DIR, armctl points it at
a per-user cache directory: $XDG_CACHE_HOME/armctl/numba (~/.cache/armctl/numba), or a
directory under the system temp dir when that cannot be created. numba reads the variable
once, at import, so `armctl.kinematics` imports this module first.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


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


def configure() -> None:
    if not os.environ.get("NUMBA_CACHE_DIR"):
        os.environ["NUMBA_CACHE_DIR"] = str(user_cache_dir())


configure()
