"""The numbered examples in examples/ run and write what they say."""

import runpy
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # each example synthesises, trains or tracks

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _main(name):
    return runpy.run_path(str(EXAMPLES / name))["main"]


def test_examples_are_numbered_and_documented():
    names = sorted(p.name for p in EXAMPLES.glob("*.py"))
    assert names and all(n[:2].isdigit() and n[2] == "_" for n in names)
    for n in names:
        assert (EXAMPLES / n).read_text().startswith(f'"""{n[:2]}: ')


def test_01_project_candide(candide, tmp_path, capsys):
    out = tmp_path / "candide.png"
    _main("01_project_candide.py")(["--out", str(out)])
    assert out.stat().st_size > 0 and "113 vertices" in capsys.readouterr().out


def test_02_shape_free_texture(candide, tmp_path, capsys):
    pytest.importorskip("skimage")
    out = tmp_path / "texture.png"
    _main("02_shape_free_texture.py")(["--out", str(out)])
    text = capsys.readouterr().out
    assert out.stat().st_size > 0 and "cpu: 1280 of 1280 samples" in text


def test_03_track_in_python(candide, tmp_path, capsys):
    pytest.importorskip("skimage")
    _main("03_track_in_python.py")(["--frames", "24", "--work", str(tmp_path)])
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("24 of 24 frames tracked")
    assert float(last.split("median vertex error ")[1].split(" px")[0]) < 1.0
