"""The package as a user gets it: metadata and license declared, and a wheel that installs and runs
`armctl demo` outside the checkout (packaged data and the SDK's tables found from the installed
package, not from the repo)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_metadata_declares_the_license_and_classifiers():
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    assert project["license"] == "MIT" and project["license-files"] == ["LICENSE"]
    assert "Programming Language :: Python :: 3" in project["classifiers"]
    assert (ROOT / "LICENSE").read_text(encoding="utf-8").startswith("MIT License")
    assert "## [Unreleased]" in (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    import armctl

    assert project["version"] == armctl.__version__  # one version, said twice


def _copy_source(to: Path) -> Path:
    src = to / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".venv", ".git", "build", "dist", "*.egg-info", "__pycache__", ".pytest_cache",
        ".ruff_cache", "tests", "*.png"))
    return src


@pytest.mark.slow
def test_the_wheel_installs_and_runs_the_demo_outside_the_checkout(tmp_path):
    src = _copy_source(tmp_path)
    dist = tmp_path / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                    "-q", "-w", str(dist), str(src)], check=True, cwd=tmp_path, timeout=600)
    (wheel,) = dist.glob("armctl-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "armctl/data/default_arm.yaml" in names
    assert any(".dist-info/" in n and n.endswith("LICENSE") for n in names), names

    # A fresh venv without armctl; its dependencies come from this one's site-packages through
    # a .pth path (plain paths: the editable install's finder there is not activated).
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()"
                           "['purelib'])"], check=True, capture_output=True, text=True)
    Path(site.stdout.strip(), "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q",
                    "--no-deps", "--no-index", str(wheel)], check=True, timeout=600)

    elsewhere = tmp_path / "user"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    where = subprocess.run([str(python), "-c", "import armctl; print(armctl.__file__)"],
                           cwd=elsewhere, env=env, check=True, capture_output=True, text=True)
    assert Path(where.stdout.strip()).is_relative_to(venv), where.stdout
    demo = subprocess.run([str(venv / "bin" / "armctl"), "demo", "--out", "demo.png"],
                          cwd=elsewhere, env=env, capture_output=True, text=True, timeout=900)
    assert demo.returncode == 0, demo.stdout + demo.stderr
    assert "waypoints reached" in demo.stdout and (elsewhere / "demo.png").is_file()
    version = subprocess.run([str(venv / "bin" / "armctl"), "--version"], cwd=elsewhere,
                             env=env, capture_output=True, text=True)
    import armctl

    assert version.stdout.strip() == f"armctl {armctl.__version__}"
