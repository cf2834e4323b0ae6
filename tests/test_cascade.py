"""dlib's shape predictor as arrays (glaam.person.cascade): reading, caching, and dlib's points."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from glaam.errors import GlaamError
from glaam.person import cascade as cm
from glaam.person.teacher import default_predictor_path, teacher_available

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
CLIPS = [SHARED / "data" / "video" / "grid" / "bbaf2n.mpg",
         SHARED / "data" / "video" / "expressive" / "vexpress_emo_talk_yomir.mp4"]

needs_teacher = pytest.mark.skipif(not teacher_available(), reason="dlib and its 68-point predictor not installed "
                                   "(pip install 'glaam[teacher]')")
needs_numba = pytest.mark.skipif(importlib.util.find_spec("numba") is None,
                                 reason="reading a predictor needs numba (pip install 'glaam[fast]')")


def pack(values) -> np.ndarray:
    """dlib's packed integers (a header byte: sign bit and byte count, then little-endian bytes)."""
    out = bytearray()
    for v in values:
        body = abs(int(v)).to_bytes(8, "little").rstrip(b"\0") or b"\0"
        out += bytes([len(body) | (0x80 if v < 0 else 0)]) + body
    return np.frombuffer(bytes(out), np.uint8)


def test_packed_integers_decode_compiled_as_in_plain_python():
    values = [0, 1, -1, 127, 128, -136, 65535, -(2 ** 40) - 3, 15808589, -29]
    data = pack(values)
    plain = np.empty(len(values), np.int64)
    assert cm._decode_ints(data, 0, plain) == len(data)
    assert plain.tolist() == values
    if importlib.util.find_spec("numba") is not None:
        compiled = np.empty(len(values), np.int64)
        assert cm._decoder()(data, 0, compiled) == len(data)
        assert compiled.tolist() == values
    # a header claiming more bytes than there are, or more than 8: not packed integers
    assert cm._decode_ints(data[:-1], 0, np.empty(len(values), np.int64)) == -1
    assert cm._decode_ints(np.array([9, 1, 2, 3, 4, 5, 6, 7, 8, 9], np.uint8), 0, np.empty(1, np.int64)) == -1


@needs_numba
@pytest.mark.parametrize("content", [b"", b"glaam\n" * 100, bytes([1, 1, 129, 136, 129, 1, 3, 77])])
def test_a_file_that_is_not_a_whole_predictor_is_refused(tmp_path, content, monkeypatch):
    monkeypatch.setenv("GLAAM_HOME", str(tmp_path / "home"))
    path = tmp_path / "predictor.dat"
    path.write_bytes(content)
    with pytest.raises(GlaamError):
        cm.read_dlib_predictor(path)
    assert cm.cascade_for(path) is None
    assert not (tmp_path / "home" / "cache").exists() or not any((tmp_path / "home" / "cache").iterdir())


@pytest.fixture(scope="module")
def cascade(tmp_path_factory):
    if not teacher_available() or importlib.util.find_spec("numba") is None:
        pytest.skip("needs dlib's 68-point predictor and numba (pip install 'glaam[teacher,fast]')")
    home = tmp_path_factory.mktemp("home")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("GLAAM_HOME", str(home))
        made = cm.load_cascade(default_predictor_path())
        cached = list((home / "cache").glob("*.npz"))
        assert len(cached) == 1
        # the second load reads the cache: a reader that would fail is never called
        mp.setattr(cm, "read_dlib_predictor", lambda *a, **k: pytest.fail("the cache was not used"))
        again = cm.load_cascade(default_predictor_path())
        for name in cm._ARRAYS:
            np.testing.assert_array_equal(getattr(again, name), getattr(made, name))
        # a damaged cache is made again
        cached[0].write_bytes(b"not an npz")
        mp.undo()
        mp.setenv("GLAAM_HOME", str(home))
        remade = cm.load_cascade(default_predictor_path())
        np.testing.assert_array_equal(remade.leaves, made.leaves)
    return made


def test_a_process_loads_each_predictors_cascade_once(cascade):
    path = default_predictor_path()
    first = cm.cascade_for(path)
    assert first is not None and cm.cascade_for(path) is first  # the teachers of a command share it
    np.testing.assert_array_equal(first.leaves, cascade.leaves)


def test_the_68_point_predictor_reads_as_full_trees(cascade):
    levels, trees, splits, _ = cascade.split_pixels.shape
    assert cascade.points == 68 and cascade.initial.shape == (68, 2)
    assert cascade.leaves.shape == (levels, trees, splits + 1, 136)
    assert cascade.anchors.max() < 68 and cascade.split_pixels.max() < cascade.deltas.shape[1]
    # the mean shape lies in the face box's unit square; leaves are small increments of it
    assert (cascade.initial > -0.1).all() and (cascade.initial < 1.1).all()
    assert np.abs(cascade.leaves).max() < 0.5


@pytest.mark.slow
@needs_teacher
def test_the_cascade_places_dlibs_points(cascade):
    """On real frames the cascade's points, rounded as dlib rounds them, are dlib's.

    The arithmetic follows dlib's step for step, so a point can only differ
    where a feature pixel lands within a float rounding error of a pixel's
    edge and a split flips: allowed on 2% of the faces, by at most 2 pixels.
    """
    import cv2
    import dlib

    from glaam.detect.finder import hog_detector

    clips = [c for c in CLIPS if c.is_file()]
    if not clips:
        pytest.skip(f"the shared clips are missing ({SHARED})")
    predictor = dlib.shape_predictor(str(default_predictor_path()))
    detector = hog_detector()
    faces = same = 0
    worst = 0.0
    for clip in clips:
        cap = cv2.VideoCapture(str(clip))
        for _ in range(40):
            ok, frame = cap.read()
            if not ok:
                break
            gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
            rects = detector(gray, 0)
            if not len(rects):
                continue
            r = max(rects, key=lambda r: r.area())
            box = (r.left(), r.top(), r.right(), r.bottom())
            theirs = np.array([[p.x, p.y] for p in predictor(gray, r).parts()], float)
            ours = cascade.predict(gray, box, rounded=False)
            faces += 1
            same += bool((cascade.predict(gray, box) == theirs).all())
            assert (np.floor(ours + 0.5) == cascade.predict(gray, box)).all()
            worst = max(worst, float(np.abs(ours - theirs).max()))
        cap.release()
    assert faces >= 40
    assert same >= 0.98 * faces
    assert worst <= 2.0  # the unrounded points: dlib's within its rounding but where a split flipped


def test_several_faces_at_once_are_each_face_alone(cascade):
    """``predict_many`` runs the faces through each level together; each face's points are its own
    (one face per image, images of different sizes, a box partly outside its image)."""
    rng = np.random.default_rng(3)
    grays = [np.clip(rng.normal(120, 40, (h, w)), 0, 255).astype(np.uint8) for h, w in ((200, 240), (120, 90))]
    grays = [np.ascontiguousarray(np.repeat(np.repeat(g, 2, 0), 2, 1)) for g in grays]  # some structure
    boxes = [(60, 50, 300, 290), (-30, 40, 120, 190)]
    both = cascade.predict_many(grays, boxes, rounded=False)
    for k in range(2):
        alone = cascade.predict(grays[k], boxes[k], rounded=False)
        # the same float operations in the same order on each face's own rows
        np.testing.assert_allclose(both[k], alone, atol=1e-9)
        assert np.isfinite(alone).all()


def test_face_pixels_read_each_faces_frame():
    """The faces' cuts, read in one gather, give each frame's own values: on the cut, off the cut
    but on the frame (read from the frame), and 0 off the frame, as dlib reads them."""
    rng = np.random.default_rng(5)
    grays = [rng.integers(0, 256, (h, w), dtype=np.uint8) for h, w in ((90, 120), (200, 160))]
    corners = np.array([[40.0, 30.0, 70.0, 60.0], [-20.0, 150.0, 40.0, 210.0]])
    pixels = cm._FacePixels(grays, corners)
    ix = rng.integers(-30, 230, (2, 400))
    iy = rng.integers(-30, 230, (2, 400))
    values = pixels.read(ix, iy)
    for k, gray in enumerate(grays):
        h, w = gray.shape
        on = (ix[k] >= 0) & (ix[k] < w) & (iy[k] >= 0) & (iy[k] < h)
        expected = np.zeros(400, np.float32)
        expected[on] = gray[iy[k, on], ix[k, on]]
        np.testing.assert_array_equal(values[k], expected)
    # both cases occur: positions on a face's cut and positions on its frame off the cut
    u = ix[0] - pixels.origin[0, 0]
    assert ((u >= 0) & (u < pixels.size[0, 0])).any() and ((u < 0) & (ix[0] >= 0)).any()
