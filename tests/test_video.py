"""open_video: generated files and folders, the shared clips, and one-line errors."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from glaam.errors import GlaamError
from glaam.io.video import DEFAULT_FPS, natural_key, open_video

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
VIDEO_DIR = SHARED / "data" / "video"


def _write_video(path: Path, frames, fourcc="MJPG", fps=25.0):
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(os.fspath(path), cv2.VideoWriter_fourcc(*fourcc), fps, (w, h))
    assert writer.isOpened()
    for f in frames:
        writer.write(f)
    writer.release()
    return path


def _frames(n, w=64, h=48):
    # flat gray levels survive lossy codecs well enough to tell frames apart
    return [np.full((h, w, 3), 30 + 40 * i, np.uint8) for i in range(n)]


def _one_line(exc: pytest.ExceptionInfo) -> str:
    msg = str(exc.value)
    assert "\n" not in msg and msg
    return msg


def test_generated_avi_streams_frames_in_order(tmp_path):
    path = _write_video(tmp_path / "five.avi", _frames(5), fps=30.0)
    with open_video(path) as src:
        assert src.fps == pytest.approx(30.0)
        assert src.frame_size == (64, 48)
        assert src.n_frames == 5 and not src.n_frames_exact
        got = []
        for index, t, frame in src:
            assert frame.dtype == np.uint8 and frame.shape == (48, 64, 3)
            assert src.last_decode_ms >= 0.0
            got.append((index, t, float(frame.mean())))
    assert [g[0] for g in got] == [0, 1, 2, 3, 4]
    assert [g[1] for g in got] == pytest.approx([i / 30.0 for i in range(5)])
    means = [g[2] for g in got]
    assert means == pytest.approx([30 + 40 * i for i in range(5)], abs=6)


def test_second_iteration_starts_again(tmp_path):
    path = _write_video(tmp_path / "three.avi", _frames(3))
    src = open_video(path)
    first = [i for i, _, _ in src]
    again = [i for i, _, _ in src]
    assert first == again == [0, 1, 2]


def test_every_nth_frame_is_the_frames_of_a_full_pass(tmp_path):
    """``frames(every)``: the frames whose index is a multiple of ``every``, the same pixels as a
    full pass gives them (those between decoded, not converted), and ``frames_read`` counts all."""
    path = _write_video(tmp_path / "six.avi", _frames(6))
    folder = tmp_path / "frames"
    folder.mkdir()
    for i, f in enumerate(_frames(6)):
        cv2.imwrite(os.fspath(folder / f"f{i}.png"), f)
    for source in (path, folder):
        with open_video(source) as src:
            full = list(src)
            assert src.frames_read == 6
            third = list(src.frames(3))
            assert src.frames_read == 6
        assert [i for i, _, _ in third] == [0, 3]
        for (i, t, frame) in third:
            assert t == full[i][1]
            np.testing.assert_array_equal(frame, full[i][2])
    with pytest.raises(ValueError, match="every"):
        list(open_video(path).frames(0))


def _counting_captures(monkeypatch):
    from glaam.io import video as video_module

    opened = []
    real = video_module._capture

    def capture(path):
        opened.append(path)
        return real(path)

    monkeypatch.setattr(video_module, "_capture", capture)
    return opened


def test_a_second_pass_seeks_back_with_the_same_frames(tmp_path, monkeypatch):
    """A second pass seeks the open decoder back to the start (a decoder's start can take
    seconds) and gives the first pass's frames, also after a pass left early."""
    path = _write_video(tmp_path / "six.avi", _frames(6))
    opened = _counting_captures(monkeypatch)
    with open_video(path) as src:
        first = [frame for _, _, frame in src]
        for index, _, _ in src:  # a pass left early (a generator closed mid-way)
            if index == 2:
                break
        again = [frame for _, _, frame in src]
    assert len(opened) == 1
    assert len(first) == len(again) == 6
    assert all(np.array_equal(a, b) for a, b in zip(first, again))


def test_a_second_pass_opens_the_file_again_where_the_seek_misses(tmp_path, monkeypatch):
    path = _write_video(tmp_path / "four.avi", _frames(4))
    opened = _counting_captures(monkeypatch)
    with open_video(path) as src:
        first = [frame for _, _, frame in src]
        src._start = np.zeros_like(src._start)  # the seek then lands on "another" frame
        again = [frame for _, _, frame in src]
    assert len(opened) == 2
    assert all(np.array_equal(a, b) for a, b in zip(first, again)) and len(again) == 4


def _counting_reads(monkeypatch, src):
    """The decoder calls of ``src``'s passes, counted: wraps the capture each pass takes up."""
    from glaam.io import video as video_module

    reads = []
    real = video_module._capture

    class Counted:
        def __init__(self, cap):
            self._cap = cap

        def read(self):
            reads.append("read")
            return self._cap.read()

        def grab(self):
            reads.append("grab")
            return self._cap.grab()

        def __getattr__(self, name):
            return getattr(self._cap, name)

    src._cap = Counted(src._cap)
    monkeypatch.setattr(video_module, "_capture", lambda path: Counted(real(path)))
    return reads


def test_a_held_pass_keeps_the_frames_for_the_passes_after_it(tmp_path, monkeypatch):
    """``hold``: the next pass reads every frame, those it skips too, and the passes after it give
    the same frames, read-only, from memory: nothing decoded, ``last_decode_ms`` 0, any ``every``;
    closing the source lets them go."""
    path = _write_video(tmp_path / "six.avi", _frames(6))
    with open_video(path) as plain:
        decoded = [frame for _, _, frame in plain]
    with open_video(path) as src:
        reads = _counting_reads(monkeypatch, src)
        src.hold(10 ** 6)
        assert not src.held
        first = list(src.frames(2))  # the labelling's pass: every other frame
        assert reads == ["read"] * 6  # the first frame was read at the opening, then five more and the end
        assert src.held and [i for i, _, _ in first] == [0, 2, 4]
        reads.clear()
        again = list(src)
        third = list(src.frames(3))
        assert reads == [] and src.last_decode_ms == 0.0 and src.frames_read == 6
        assert [i for i, _, _ in again] == list(range(6)) and [i for i, _, _ in third] == [0, 3]
        assert [t for _, t, _ in again] == pytest.approx([i / 25.0 for i in range(6)])
        for (i, _, frame), expected in zip(again, decoded):
            np.testing.assert_array_equal(frame, expected)
            assert not frame.flags.writeable
        assert again[2][2] is first[1][2]
        with pytest.raises(ValueError):
            again[0][2][0, 0, 0] = 1
    assert not src.held


@pytest.mark.parametrize("case", ["over its bytes", "left early"])
def test_a_pass_that_cannot_hold_its_frames_keeps_none(tmp_path, case):
    """A pass whose frames come to more than ``hold``'s bytes, or one left before the video's
    end, keeps nothing: the next pass decodes again, the same frames."""
    path = _write_video(tmp_path / "six.avi", _frames(6))
    with open_video(path) as src:
        src.hold(5 * 64 * 48 * 3 if case == "over its bytes" else 10 ** 6)
        first = []
        for index, _, frame in src:
            first.append(frame)
            if case == "left early" and index == 2:
                break
        assert not src.held
        again = [frame for _, _, frame in src]
        assert not src.held  # the request was for one pass
    assert len(again) == 6 and all(np.array_equal(a, b) for a, b in zip(first, again))
    with pytest.raises(ValueError, match="max_bytes"):
        open_video(path).hold(-1)


def test_a_held_image_folder(tmp_path):
    """An image folder's holding pass reads every image, the skipped ones too; the later passes
    give the same frames from memory."""
    folder = tmp_path / "frames"
    folder.mkdir()
    for i, f in enumerate(_frames(5)):
        cv2.imwrite(os.fspath(folder / f"f{i}.png"), f)
    with open_video(folder) as src:
        src.hold(10 ** 6)
        assert [i for i, _, _ in src.frames(4)] == [0, 4] and src.held
        (folder / "f3.png").unlink()  # read from memory, not from the folder
        again = [frame for _, _, frame in src]
    assert [float(f.mean()) for f in again] == [30.0 + 40 * i for i in range(5)]


def test_fps_override_and_bad_fps(tmp_path):
    path = _write_video(tmp_path / "two.avi", _frames(2), fps=30.0)
    assert open_video(path, fps=12.5).fps == 12.5
    with pytest.raises(GlaamError):
        open_video(path, fps=0)


def test_missing_file(tmp_path):
    with pytest.raises(GlaamError, match="not found") as exc:
        open_video(tmp_path / "nope.mp4")
    _one_line(exc)


@pytest.mark.parametrize("content", [b"", os.urandom(4096), b"\x00\x00\x00\x18ftypmp42" + os.urandom(500)])
def test_corrupt_file_is_one_line_error(tmp_path, content):
    path = tmp_path / "broken.mp4"
    path.write_bytes(content)
    with pytest.raises(GlaamError) as exc:
        open_video(path)
    assert "broken.mp4" in _one_line(exc)


def test_text_file_is_not_a_video(tmp_path):
    # FFmpeg's tty demuxer would happily "play" a .txt file as ANSI art
    path = tmp_path / "notes.txt"
    path.write_text("hello\nthis is not a video\n")
    with pytest.raises(GlaamError, match="text file") as exc:
        open_video(path)
    _one_line(exc)


def test_truncated_mp4(tmp_path):
    good = _write_video(tmp_path / "good.mp4", _frames(3), fourcc="mp4v")
    data = good.read_bytes()
    bad = tmp_path / "cut.mp4"
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(GlaamError) as exc:
        open_video(bad)
    _one_line(exc)


def test_zero_frame_video(tmp_path):
    path = tmp_path / "zero.avi"
    writer = cv2.VideoWriter(os.fspath(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (64, 48))
    writer.release()  # a valid container with no frames
    assert path.stat().st_size > 0
    with pytest.raises(GlaamError, match="no frames") as exc:
        open_video(path)
    _one_line(exc)


def test_unreadable_first_frame(tmp_path):
    """A container that opens but whose frame data is destroyed."""
    good = _write_video(tmp_path / "good.avi", [np.random.default_rng(0).integers(0, 255, (48, 64, 3), np.uint8)] * 3)
    data = bytearray(good.read_bytes())
    start = data.find(b"\xff\xd8", data.find(b"movi"))  # first JPEG frame
    assert start > 0
    data[start:-300] = bytes(len(data) - 300 - start)
    bad = tmp_path / "bad.avi"
    bad.write_bytes(bytes(data))
    with pytest.raises(GlaamError) as exc:
        open_video(bad)
    _one_line(exc)


def test_folder_natural_order_gray_and_default_fps(tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in (10, 2, 1):
        cv2.imwrite(os.fspath(folder / f"img{i}.png"), np.full((20, 30), i * 10, np.uint8))  # gray files
    (folder / "readme.txt").write_text("not an image")
    src = open_video(folder)
    assert src.fps == DEFAULT_FPS and src.n_frames == 3 and src.n_frames_exact
    assert src.frame_size == (30, 20)
    out = list(src)
    assert [i for i, _, _ in out] == [0, 1, 2]
    assert [t for _, t, _ in out] == pytest.approx([0, 0.04, 0.08])
    assert [int(f[0, 0, 0]) for _, _, f in out] == [10, 20, 100]
    assert all(f.shape == (20, 30, 3) for _, _, f in out)
    assert open_video(folder, fps=10).fps == 10


def test_empty_folder(tmp_path):
    (tmp_path / "x.txt").write_text("")
    with pytest.raises(GlaamError, match="no images") as exc:
        open_video(tmp_path)
    _one_line(exc)


def test_folder_with_bad_image_and_size_change(tmp_path):
    cv2.imwrite(os.fspath(tmp_path / "a1.jpg"), np.zeros((10, 10, 3), np.uint8))
    cv2.imwrite(os.fspath(tmp_path / "a2.jpg"), np.zeros((12, 10, 3), np.uint8))
    with pytest.raises(GlaamError, match="a2.jpg"):
        list(open_video(tmp_path))
    (tmp_path / "a2.jpg").write_bytes(b"garbage")
    with pytest.raises(GlaamError, match="cannot decode"):
        list(open_video(tmp_path))


def test_natural_key():
    names = ["f10.png", "f9.png", "F1.png", "f100.png"]
    assert sorted(names, key=natural_key) == ["F1.png", "f9.png", "f10.png", "f100.png"]


@pytest.mark.skipif(not VIDEO_DIR.is_dir(), reason=f"shared videos not found at {VIDEO_DIR}")
@pytest.mark.parametrize("name, size, n", [("cap13_edit2.mp4", (400, 300), 765), ("grid/bbaf2n.mpg", (360, 288), 75)])
def test_shared_videos(name, size, n):
    src = open_video(VIDEO_DIR / name)
    assert src.frame_size == size and src.fps == pytest.approx(25.0)
    assert src.n_frames == pytest.approx(n, abs=2)
    count = 0
    for index, t, frame in src:
        assert frame.shape == (size[1], size[0], 3)
        count += 1
        if count >= 40:  # enough to show streaming; the mpg is read whole below
            break
    if n < 100:
        assert sum(1 for _ in src) == n


@pytest.mark.skipif(not VIDEO_DIR.is_dir(), reason=f"shared videos not found at {VIDEO_DIR}")
def test_shared_text_file_rejected():
    with pytest.raises(GlaamError):
        open_video(VIDEO_DIR / "PROVENANCE.txt")
