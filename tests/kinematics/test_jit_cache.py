"""Where compiled kernels are cached, and the one-line notice when they must be compiled."""

from __future__ import annotations

import os
import subprocess
import sys

from armctl.kinematics import _cache_dir

SNIPPET = ("import os; from armctl.kinematics.numeric import wrap; wrap(4.0); "
           "print(os.environ['NUMBA_CACHE_DIR'])")


def run_python(env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", SNIPPET], env=env, capture_output=True,
                          text=True, timeout=120, check=True)


def clean_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(extra)
    return env


def test_the_cache_goes_to_the_user_cache_dir_and_the_notice_comes_once(tmp_path):
    env = clean_env(XDG_CACHE_HOME=str(tmp_path))
    cold = run_python(env)
    assert cold.stdout.strip() == str(tmp_path / "armctl" / "numba" / _cache_dir.source_tag())
    assert cold.stderr.count("compiling armctl's kernels once") == 1
    assert len(cold.stderr.strip().splitlines()) == 1
    warm = run_python(env)  # the kernel is in the cache now: nothing to say
    assert "compiling" not in warm.stderr


def test_a_cache_dir_the_user_set_is_kept(tmp_path):
    mine = tmp_path / "mine"
    out = run_python(clean_env(NUMBA_CACHE_DIR=str(mine)))
    assert out.stdout.strip() == str(mine)


def test_a_cache_home_that_cannot_hold_a_directory_falls_back_to_a_temp_dir(tmp_path,
                                                                           monkeypatch):
    home = tmp_path / "a-file"  # not a directory, so nothing can be created under it, not
    home.write_text("")  # even by root (for whom permission bits would not stop mkdir)
    monkeypatch.setenv("XDG_CACHE_HOME", str(home))
    path = _cache_dir.user_cache_dir()
    assert path.is_dir() and os.access(path, os.W_OK)
    assert not str(path).startswith(str(home))


def test_a_changed_kernel_source_gets_its_own_cache(tmp_path):
    """numba checks only the defining file's timestamp: a kernel that inlines a function from
    a file changed since would load stale. The cache directory is named after the sources."""
    package = tmp_path / "armctl"
    (package / "kinematics" / "ik").mkdir(parents=True)
    (package / "bench").mkdir()
    step = package / "kinematics" / "ik" / "step.py"
    step.write_text("RADIUS = 1\n")
    (package / "kinematics" / "ik" / "kernel.py").write_text("from .step import RADIUS\n")
    before = _cache_dir.source_tag(package)
    step.write_text("RADIUS = 2\n")
    assert _cache_dir.source_tag(package) != before
    step.write_text("RADIUS = 1\n")
    assert _cache_dir.source_tag(package) == before


def test_old_versions_caches_are_removed_once_unused_for_weeks(tmp_path):
    root = tmp_path / "numba"
    root.mkdir()
    stale, recent = root / ("a" * 16), root / ("b" * 16)
    stale.mkdir()
    recent.mkdir()
    weeks_ago = os.stat(root).st_mtime - (_cache_dir.STALE_DAYS + 1) * 86400
    os.utime(stale, (weeks_ago, weeks_ago))
    here = _cache_dir.versioned(root, "c" * 16)
    assert here.is_dir() and recent.is_dir() and not stale.exists()


def test_numba_imported_before_armctl_still_caches_in_the_versioned_dir(tmp_path):
    # numba reads NUMBA_CACHE_DIR once, at its import: a script that imports numba first
    # would otherwise cache next to the sources, by their timestamps alone
    snippet = ("import numba; from numba.core import config; import armctl.kinematics; "
               "print(config.CACHE_DIR)")
    out = subprocess.run([sys.executable, "-c", snippet],
                         env=clean_env(XDG_CACHE_HOME=str(tmp_path)), capture_output=True,
                         text=True, timeout=120, check=True)
    assert out.stdout.strip() == str(tmp_path / "armctl" / "numba" / _cache_dir.source_tag())
