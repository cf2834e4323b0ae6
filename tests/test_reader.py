"""ReadAhead: the frames of reading in turn, errors where they happen, a clean stop; InTurn: the same items
read in the caller's thread."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from glaam.errors import GlaamError
from glaam.io.reader import InTurn, ReadAhead
from glaam.io.video import open_video


class _Source:
    """A stand-in video: ``n`` frames numbered in their pixels, an error at ``fail_at``."""

    def __init__(self, n: int, fail_at: int | None = None):
        self.n, self.fail_at, self.last_decode_ms, self.read = n, fail_at, 0.0, 0

    def __iter__(self):
        for i in range(self.n):
            if i == self.fail_at:
                raise GlaamError(f"frame {i}: corrupt")
            self.read += 1
            self.last_decode_ms = float(i)
            yield i, i / 25.0, np.full((4, 4, 3), i % 256, np.uint8)


def _readers() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name == "glaam-reader"]


def test_yields_what_reading_in_turn_yields(shared_dir):
    clip = shared_dir / "data" / "video" / "grid" / "bbaf2n.mpg"
    with open_video(clip) as v:
        in_turn = [(i, t, f) for i, t, f in v if i < 30]
    with open_video(clip) as v, ReadAhead(v, max_frames=30) as frames:
        ahead = list(frames)
    assert [(i, t) for i, t, _ in in_turn] == [(i, t) for i, t, _, _ in ahead]
    for (_, _, a), (_, _, b, ms) in zip(in_turn, ahead):
        np.testing.assert_array_equal(a, b)  # the same decoder on the same bytes
        assert ms >= 0


def test_every_nth_frame_read_ahead(shared_dir):
    """``every``: the reader yields the frames of a full pass whose index is a multiple of it."""
    clip = shared_dir / "data" / "video" / "grid" / "bbaf2n.mpg"
    with open_video(clip) as v:
        in_turn = [(i, f) for i, _, f in v if i < 30]
    with open_video(clip) as v, ReadAhead(v, max_frames=30, every=4) as frames:
        ahead = [(i, f) for i, _, f, _ in frames]
    assert [i for i, _ in ahead] == list(range(0, 30, 4))
    for i, f in ahead:
        np.testing.assert_array_equal(f, in_turn[i][1])
    with ReadAhead(_Source(10), every=3) as frames:  # any iterable source: filtered by index
        assert [i for i, _, _, _ in frames] == [0, 3, 6, 9]


def test_stays_a_few_frames_ahead_only():
    source = _Source(1000)
    with ReadAhead(source, depth=3) as frames:
        it = iter(frames)
        next(it)
        for _ in range(100):  # give the reader time to run ahead as far as it may
            if source.read >= 5:
                break
            threading.Event().wait(0.01)
        assert source.read <= 1 + 3 + 1  # the frame taken, the queue, the one being put
    assert not _readers()


def test_an_error_arrives_after_the_frames_before_it():
    got = []
    with pytest.raises(GlaamError, match="frame 7: corrupt"), ReadAhead(_Source(20, fail_at=7)) as frames:
        for index, _, frame, ms in frames:
            got.append(index)
            assert frame[0, 0, 0] == index and ms == index
    assert got == list(range(7))
    assert not _readers()


def test_leaving_early_or_ctrl_c_stops_the_reader():
    with ReadAhead(_Source(10_000)) as frames:
        for index, *_ in frames:
            if index == 3:
                break
    assert not _readers()
    with pytest.raises(KeyboardInterrupt), ReadAhead(_Source(10_000)) as frames:
        for index, *_ in frames:
            if index == 2:
                raise KeyboardInterrupt
    assert not _readers()


def test_max_frames_and_depth():
    with ReadAhead(_Source(50), max_frames=5) as frames:
        assert [i for i, *_ in frames] == [0, 1, 2, 3, 4]
    with pytest.raises(ValueError):
        ReadAhead(_Source(1), depth=0)


def test_prepare_runs_in_the_reader_and_its_errors_arrive_in_order():
    """``prepare`` replaces each frame by its result, made in the reader thread; its time counts as decoding."""
    threads = []

    def prepare(frame):
        threads.append(threading.current_thread().name)
        if frame[0, 0, 0] == 5:
            raise GlaamError("frame 5: cannot prepare")
        return ("prepared", int(frame[0, 0, 0]))

    got = []
    with ReadAhead(_Source(10), prepare=prepare) as frames:
        with pytest.raises(GlaamError, match="frame 5"):
            for index, _, item, ms in frames:
                got.append((index, item))
                assert ms >= float(index)  # the source's decode time, plus prepare's
    assert got == [(i, ("prepared", i)) for i in range(5)]
    assert set(threads) == {"glaam-reader"}
    assert not _readers()


def test_in_turn_yields_read_aheads_items_in_the_callers_thread():
    """The same frames, every n-th, prepared, as ReadAhead's, read by no thread of its own; its
    decode time is the decoding's alone (prepare runs in the caller's thread); an error arrives
    after the frames before it."""
    prepare = lambda f: f[:2, :2].copy()  # noqa: E731
    with ReadAhead(_Source(10), every=3, prepare=prepare) as frames:
        ahead = list(frames)
    before = set(threading.enumerate())
    with InTurn(_Source(10), every=3, prepare=prepare) as frames:
        in_turn = list(frames)
        assert set(threading.enumerate()) == before
    assert [(i, t) for i, t, _, _ in in_turn] == [(i, t) for i, t, _, _ in ahead] == [(k, k / 25.0) for k in (0, 3, 6, 9)]
    assert all(np.array_equal(a[2], b[2]) and a[2].shape == (2, 2, 3) for a, b in zip(in_turn, ahead))
    assert [ms for *_, ms in in_turn] == [0.0, 3.0, 6.0, 9.0]  # the stand-in's decode times
    got = []
    with pytest.raises(GlaamError, match="frame 4"):
        for item in InTurn(_Source(10, fail_at=4), max_frames=8):
            got.append(item[0])
    assert got == [0, 1, 2, 3]

