"""The built wheel is the whole program: it runs from any folder, with no checkout beside it."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                    "--disable-pip-version-check", "-q", "-w", str(out), str(ROOT)],
                   check=True, capture_output=True, text=True)
    (path,) = out.glob("glaam-*.whl")
    return path


def test_peer_venv_installs_every_dependency():
    """``make bench-peer`` installs glaam with ``--no-deps`` beside MediaPipe (its contrib OpenCV in
    place of the headless one), so its install line must name every other core dependency."""
    import re
    import tomllib

    deps = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["dependencies"]
    names = {re.match(r"[A-Za-z0-9_.-]+", d).group(0).lower() for d in deps} - {"opencv-python-headless"}
    rule = re.search(r"^bench-peer:.*?(?=^\S)", (ROOT / "Makefile").read_text(encoding="utf-8"), re.M | re.S)
    assert rule, "no bench-peer rule in the Makefile"
    installed = {m.lower() for m in re.findall(r'"([A-Za-z0-9_.-]+)[<>=!~ ]', rule.group(0))}
    assert "opencv-contrib-python" in installed
    assert not names - installed, f"bench-peer's venv lacks {sorted(names - installed)}"


def test_wheel_holds_every_package_and_its_data(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    packages = {str(p.parent.relative_to(ROOT)) for p in (ROOT / "glaam").rglob("__init__.py")}
    missing = sorted(p for p in packages if f"{p}/__init__.py" not in names)
    assert not missing, f"packages left out of the wheel: {missing}"
    for data in ("glaam/assets/skin_model.json", "glaam/assets/astronaut.adaptation.json",
                 "glaam/assets/astronaut.pts", "glaam/shaders/sample.comp", "glaam/shaders/warp.vert"):
        assert data in names, data


@pytest.mark.slow
def test_installed_wheel_synthesises_trains_and_tracks_from_another_folder(wheel, tmp_path, shared_dir):
    """``glaam synth``, ``train`` and ``track`` (on a shared clip) from the wheel's files alone.

    The wheel is unpacked into a folder of its own, first on the path; the
    dependencies come from this environment.  The working folder is empty and
    no checkout is above it, so anything read through the checkout would fail.
    """
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--disable-pip-version-check", "-q",
                    "--target", str(site), str(wheel)], check=True, capture_output=True, text=True)
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith("GLAAM_")}
    env |= {"PYTHONPATH": str(site), "GLAAM_HOME": str(tmp_path / "home"), "LP_NUM_THREADS": "0",
            "GLAAM_CANDIDE": str(shared_dir / "assets" / "candide3.wfm")}

    def glaam(*args):
        r = subprocess.run([sys.executable, "-m", "glaam", *args], cwd=work, env=env, capture_output=True,
                           text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-2000:]
        return r

    where = subprocess.run([sys.executable, "-c", "import glaam; print(glaam.__file__)"], cwd=work, env=env,
                           capture_output=True, text=True, check=True).stdout.strip()
    assert Path(where).is_relative_to(site), where
    glaam("synth", "--out", "seq", "--frames", "12", "--size", "320x240")
    glaam("train", "seq", "--out", "person.npz", "--components", "4")
    clip = shared_dir / "data" / "video" / "grid" / "bbaf2n.mpg"
    if not clip.is_file():
        pytest.skip(f"{clip} missing")
    glaam("track", str(clip), "--model", "person.npz", "--max-frames", "10", "--out", "track")
    lines = (work / "track" / "params.csv").read_text().splitlines()
    assert len(lines) == 11 and lines[0].startswith("frame,")
