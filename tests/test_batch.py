"""glaam batch: many inputs, failures isolated, the same files as glaam track, resumable, Dask."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from glaam.cli import main
from glaam.errors import GlaamError
from glaam.pipeline.batch import expand_inputs, output_names, rows_from_csv, run_batch


@pytest.fixture(scope="module")
def person(small_sequence, candide, tmp_path_factory):
    """A person model of the synthetic astronaut (quick to train), and its sequence's video."""
    seq = small_sequence(24)
    path = tmp_path_factory.mktemp("batch-model") / "astronaut.npz"
    assert main(["train", str(seq), "--out", str(path), "--components", "4", "--stride", "2"]) == 0
    return path, seq / "video.avi"


@pytest.fixture
def inputs(person, tmp_path, shared_dir):
    """A folder of two good videos, a truncated one and a text file named like a video."""
    _, video = person
    d = tmp_path / "in"
    d.mkdir()
    shutil.copy(video, d / "a.avi")
    shutil.copy(shared_dir / "data" / "video" / "grid" / "bbaf2n.mpg", d / "b.mpg")
    data = (shared_dir / "data" / "video" / "cap13_edit2.mp4").read_bytes()
    (d / "cut.mp4").write_bytes(data[: len(data) // 40])  # the header and a sliver: unplayable
    (d / "notes.mp4").write_text("not a video\n")
    return d


def test_inputs_expand_from_folders_patterns_and_files(tmp_path):
    for name in ("x.mp4", "y.avi", "readme.txt"):
        (tmp_path / name).write_bytes(b"")
    frames = tmp_path / "frames"
    frames.mkdir()
    (frames / "0001.png").write_bytes(b"")
    assert expand_inputs([tmp_path]) == [tmp_path / "x.mp4", tmp_path / "y.avi", frames]
    assert expand_inputs([str(tmp_path / "*.avi"), tmp_path / "y.avi"]) == [tmp_path / "y.avi"]
    assert expand_inputs([tmp_path / "readme.txt"]) == [tmp_path / "readme.txt"]  # named: taken as given
    with pytest.raises(GlaamError, match="not found"):
        expand_inputs([tmp_path / "nothing.mp4"])
    with pytest.raises(GlaamError, match="no file matches"):
        expand_inputs([str(tmp_path / "*.mkv")])
    assert output_names([tmp_path / "a" / "v.mp4", tmp_path / "b" / "v.mp4"]) == ["a_v", "b_v"]


@pytest.mark.slow
def test_batch_isolates_failures_matches_glaam_track_and_resumes(person, inputs, tmp_path):
    model, _ = person
    out = tmp_path / "out"
    argv = ["batch", str(inputs), "--out", str(out), "--model", str(model), "--max-frames", "20",
            "--backend", "cpu", "--jobs", "2"]
    assert main(argv) == 1  # two of four inputs cannot be tracked
    rows = {Path(r.video).name: r for r in rows_from_csv((out / "summary.csv").read_text())}
    assert set(rows) == {"a.avi", "b.mpg", "cut.mp4", "notes.mp4"}
    assert rows["a.avi"].status == rows["b.mpg"].status == "complete"
    assert rows["a.avi"].frames == rows["b.mpg"].frames == 20
    assert rows["notes.mp4"].status == "failed" and "not a video" in rows["notes.mp4"].message
    assert rows["cut.mp4"].status.startswith("input ended early at frame") and not rows["cut.mp4"].ok
    # the same files as glaam track on each video, bit for bit
    single = tmp_path / "single"
    assert main(["track", str(inputs / "b.mpg"), "--out", str(single), "--model", str(model),
                 "--max-frames", "20", "--backend", "cpu"]) == 0
    for name in ("params.csv", "landmarks.csv", "track.fap"):
        assert (out / "b" / name).read_bytes() == (single / name).read_bytes(), name
    # a rerun skips what is complete and redoes the rest; an interrupted video counts as not complete
    timing = out / "a" / "timing.json"
    doc = json.loads(timing.read_text())
    timing.write_text(json.dumps(doc | {"status": "interrupted"}))
    assert main(argv) == 1
    rows = {Path(r.video).name: r for r in rows_from_csv((out / "summary.csv").read_text())}
    assert rows["b.mpg"].status == "skipped: complete" and rows["b.mpg"].seconds == 0
    assert rows["b.mpg"].frames == 20 and rows["b.mpg"].ok
    assert rows["cut.mp4"].status.startswith("skipped: input ended early") and not rows["cut.mp4"].ok
    assert rows["notes.mp4"].status == "failed"  # redone: a failure may not happen again
    assert rows["a.avi"].status == "complete" and rows["a.avi"].frames == 20


def test_a_batch_of_fewer_inputs_than_jobs_gives_glaam_tracks_files(person, tmp_path):
    """One input and two jobs: its worker takes both jobs' cores for its own threads (the reader
    beside the tracker) and writes the files a ``glaam track`` writes, byte for byte."""
    model, video = person
    rows = run_batch([video], tmp_path / "batch", {"model": str(model), "max_frames": 12, "backend": "cpu"},
                     jobs=2, progress=False)
    assert [r.status for r in rows] == ["complete"]
    assert main(["track", str(video), "--out", str(tmp_path / "single"), "--model", str(model),
                 "--max-frames", "12", "--backend", "cpu"]) == 0
    for name in ("params.csv", "landmarks.csv", "track.fap"):
        assert (Path(rows[0].out) / name).read_bytes() == (tmp_path / "single" / name).read_bytes(), name


@pytest.mark.slow
def test_batch_on_a_local_dask_cluster_gives_the_same_files(person, tmp_path):
    pytest.importorskip("distributed")
    model, video = person
    local = run_batch([video], tmp_path / "local", {"model": str(model), "max_frames": 12, "backend": "cpu"},
                      jobs=1, progress=False)
    dask = run_batch([video], tmp_path / "dask", {"model": str(model), "max_frames": 12, "backend": "cpu"},
                     jobs=1, dask="local", progress=False)
    assert [r.status for r in local] == [r.status for r in dask] == ["complete"]
    name = Path(local[0].out).name
    assert (tmp_path / "local" / name / "params.csv").read_bytes() == \
        (tmp_path / "dask" / name / "params.csv").read_bytes()


def test_batch_bad_usage_is_exit_2(tmp_path, capsys):
    assert main(["batch", str(tmp_path / "missing.mp4"), "--out", str(tmp_path / "o")]) == 2
    assert "not found" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(["batch", str(tmp_path), "--out", str(tmp_path / "o"), "--jobs", "0"])
    assert info.value.code == 2
