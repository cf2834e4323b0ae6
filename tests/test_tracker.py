"""Search and tracker on synthetic sequences with ground truth; failure handling; the CLI."""

import json
from dataclasses import replace

import cv2
import numpy as np
import pytest

from glaam.candide.pose import compose
from glaam.cli import main
from glaam.eval.synthetic import evaluate_synthetic
from glaam.tracking import kernel
from glaam.tracking.search import FixedUpdateSearch, SearchSettings
from glaam.tracking.tracker import Tracker, TrackerSettings
from glaam.training.faces import collect_faces
from glaam.training.trainer import train_active_model
from glaam.warp import CpuWarp, NormalisedLayout
from glaam.warp.window import working_window


@pytest.fixture(scope="module")
def sequences(tmp_path_factory):
    """Two astronaut sequences with the default motion: seed 1 to train on, seed 0 to track."""
    pytest.importorskip("skimage")
    out = {}
    for seed in (0, 1):
        d = tmp_path_factory.mktemp(f"seq{seed}")
        assert main(["synth", "--out", str(d), "--frames", "90", "--seed", str(seed)]) == 0
        out[seed] = d
    return out


@pytest.fixture(scope="module")
def trained(candide, sequences, tmp_path_factory):
    layout = NormalisedLayout(candide)
    sources = collect_faces(candide, [sequences[1]], stride=1).sources
    active, _ = train_active_model(candide, sources, "gray", CpuWarp(layout), components=0.95, record_range=True)
    path = tmp_path_factory.mktemp("model") / "astronaut-gray.npz"
    active.save(path)
    return active, path


def test_search_lowers_the_error_to_the_truth(candide, sequences, trained):
    from glaam.synth.sequence import load_sequence

    active, _ = trained
    seq = load_sequence(sequences[0])
    warp = CpuWarp(NormalisedLayout(candide))
    search = FixedUpdateSearch(candide, active, warp)
    rng = np.random.default_rng(5)
    frames = list(seq.read_frames(rgb=False))
    for i in (10, 40, 70):
        truth = seq.params[i]
        dp = np.r_[rng.uniform(-0.05, 0.05, 6), rng.uniform(-0.1, 0.1, 6)]
        start = compose(truth, dp)
        window = working_window(frames[i], start, mode="gray")
        warp.set_frame(window.image)
        result = search.run(window.to_window(start), active.shape_levels)
        assert all(b <= a for a, b in zip(result.errors, result.errors[1:]))  # accepted steps only go down
        assert result.iterations <= search.settings.max_iterations
        found = search.vertices(window.to_frame(result.params), active.shape_levels)
        assert np.median(np.linalg.norm(found - seq.landmarks[i], axis=1)) < 1.0


def test_search_keeps_the_lips_from_crossing(candide, sequences, trained):
    """From a start with the chin pushed through the upper lip, every fit has the lips apart or touching."""
    from glaam.candide.lips import TOUCH, LipContact
    from glaam.synth.sequence import load_sequence

    active, _ = trained
    seq = load_sequence(sequences[0])
    warp = CpuWarp(NormalisedLayout(candide))
    lips = LipContact(candide, active.shape_levels)
    jaw = 6 + candide.action_unit_keys.index("jaw_drop")
    frames = list(seq.read_frames(rgb=False))
    for i in (10, 40):
        start = np.array(seq.params[i], float)
        start[jaw] = -0.6
        assert lips.opening(start).min() < -0.1
        window = working_window(frames[i], start, mode="gray")
        warp.set_frame(window.image)
        search = FixedUpdateSearch(candide, active, warp)
        result = search.run(window.to_window(start), active.shape_levels)
        assert lips.opening(result.params).min() >= -TOUCH
        found = search.vertices(window.to_frame(result.params), active.shape_levels)
        assert np.median(np.linalg.norm(found - seq.landmarks[i], axis=1)) < 1.0


def test_window_holds_the_face_and_its_margin(candide, sequences, trained):
    """Tracker.window: the face's projected extent at p0 plus window_margin * scale, shrunk as usual."""
    from glaam.synth.sequence import load_sequence

    active, _ = trained
    seq = load_sequence(sequences[0])
    frame = next(iter(seq.read_frames(rgb=False)))
    tracker = Tracker(candide, active, CpuWarp(NormalisedLayout(candide)), detector=lambda f: [])
    p0 = np.asarray(seq.params[0], float)
    window = tracker.window(frame, p0)
    v = tracker.search.vertices(p0, tracker.shape_levels)
    margin = tracker.settings.window_margin * p0[5]
    assert (window.x0, window.y0) == tuple(np.floor(v.min(axis=0) - margin).astype(int))
    h, w = window.image.shape[:2]
    far = window.to_frame(np.r_[0, 0, 0, w - 0.5, h - 0.5, 1.0])[3:5]  # the window's far corner in frame pixels
    assert np.all(far >= v.max(axis=0) + margin - 1 / window.factor)  # up to the dropped partial block
    assert window.image.ndim == 2 and window.factor < 1  # gray, and this face is shrunk


def test_prepared_frames_give_the_same_windows_and_thumbnail(candide, sequences, trained):
    """Tracker.prepare: the gray frame converted whole (the reader thread's) or each crop converted.

    The gray conversion is an integer formula per pixel, so the two windows are the same
    pixels; the thumbnail is the frame's green channel on a grid in both.
    """
    from glaam.synth.sequence import load_sequence

    active, _ = trained
    seq = load_sequence(sequences[0])
    frame = next(iter(seq.read_frames(rgb=False)))
    tracker = Tracker(candide, active, CpuWarp(NormalisedLayout(candide)), detector=lambda f: [])
    whole, crops = tracker.prepare(frame), tracker.prepare(frame, convert=False)
    assert whole.bgr is frame and crops.image is frame and whole.image.shape == frame.shape[:2]
    np.testing.assert_array_equal(whole.thumb, crops.thumb)
    np.testing.assert_array_equal(whole.thumb, frame[frame.shape[0] // 48 :: frame.shape[0] // 24,
                                                     frame.shape[1] // 64 :: frame.shape[1] // 32, 1])
    for scale in (0.7, 1.0, 2.5):  # shrink factors 1 to 3 and more
        p0 = np.r_[seq.params[0][:5], seq.params[0][5] * scale, seq.params[0][6:]]
        a, b = tracker.window(whole.image, p0), tracker.window(crops.image, p0)
        assert (a.x0, a.y0, a.factor) == (b.x0, b.y0, b.factor)
        np.testing.assert_array_equal(a.image, b.image)
    # process takes either; a cut is told by the thumbnails
    tracker.detector = lambda f: [seq.params[0]]
    first = tracker.process(whole, 0, 0.0)
    second = tracker.process(frame, 1, 0.04)
    assert first.success and second.success and not second.reinit


def test_the_preparers_change_decides_a_cut_only_for_the_frame_it_followed(candide, sequences, trained):
    """Tracker.preparer measures each thumbnail's change from the frame before, as the reader thread does.

    The tracker takes it when it processed that frame before too; fed other frames,
    it compares the thumbnails itself (here: a preparer that saw a black frame between
    two alike, against a tracker that did not see it).
    """
    from glaam.synth.sequence import load_sequence
    from glaam.tracking.tracker import thumbnail_change

    active, _ = trained
    seq = load_sequence(sequences[0])
    frame = next(iter(seq.read_frames(rgb=False)))
    make = lambda: Tracker(candide, active, CpuWarp(NormalisedLayout(candide)),  # noqa: E731
                           detector=lambda f: [seq.params[0]], finder=None)
    tracker = make()
    preparer = tracker.preparer()
    prepared = [preparer(f) for f in (frame, np.zeros_like(frame), frame)]
    assert prepared[0].change is None and prepared[1].previous is prepared[0].thumb
    for a, b in zip(prepared, prepared[1:]):
        assert b.change == pytest.approx(thumbnail_change(b.thumb, a.thumb), rel=1e-12)
        assert b.change > tracker.settings.shot_cut  # the black frame, and back
    in_order = [tracker.process(p, i, i / 25) for i, p in enumerate(prepared)]
    assert [r.reinit for r in in_order] == [True, True, True]  # the first frame, then two cuts
    skipping = make()
    first, third = skipping.process(prepared[0], 0, 0.0), skipping.process(prepared[2], 2, 0.08)
    assert first.success and third.success and not third.reinit  # the same frame again: no cut


@pytest.mark.slow
@pytest.mark.parametrize("search", ["numpy", "compiled"])
def test_tracking_a_synthetic_sequence(candide, sequences, trained, tmp_path, monkeypatch, search):
    """The issue's criteria: median vertex error <= 1 px, AU RMSE <= 0.05, no frame lost.

    The AU RMSE criterion is the reference search's (``GLAAM_KERNEL=numpy``) on this sequence.
    One 90-frame track's worst AU RMSE is chaotic at float rounding: a track is a chain of
    searches whose choices flip on it, and the poorly determined units follow.  Over 36
    sequences (seeds 0 and 2-36), the model holding its fits within its labels' range, the
    reference's ranges over 0.015-0.071 and exceeds 0.05 on 1; the compiled search's (the
    default with numba) over 0.015-0.065, on 1, with means 0.0316 and 0.0320 (paired
    difference 0.0004 +- 0.0006), and the reference with only its float order changed parts
    from itself as much (``benchmarks/kernel_seeds.py``).  So the compiled track is held to the
    criteria that both searches met on all 36 (no frame lost, the vertex error under 0.3 px),
    and the two are compared search by search in ``tests/test_kernel.py``.
    """
    if search == "compiled":
        pytest.importorskip("numba")
    monkeypatch.setenv("GLAAM_KERNEL", search)
    _, path = trained
    out = tmp_path / "track"
    assert main(["track", str(sequences[0] / "video.avi"), "--model", str(path), "--out", str(out),
                 "--backend", "cpu"]) == 0
    acc = evaluate_synthetic(out, sequences[0])
    assert acc["lost"] == 0
    assert acc["median_vertex_error_px"] <= 1.0
    if search == "numpy":
        assert max(acc["au_rmse"].values()) <= 0.05
    timing = json.loads((out / "timing.json").read_text())
    assert timing["frames"] == 90 and timing["iterations_per_frame"] <= 10


def test_a_video_without_a_face_reports_every_frame(candide, trained, tmp_path):
    active, path = trained
    video = tmp_path / "blank.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 25, (160, 120))
    rng = np.random.default_rng(0)
    for _ in range(8):
        writer.write(cv2.GaussianBlur(rng.integers(0, 255, (120, 160, 3), dtype=np.uint8), (9, 9), 3))
    writer.release()
    out = tmp_path / "out"
    assert main(["track", str(video), "--model", str(path), "--out", str(out), "--backend", "cpu"]) == 0
    rows = (out / "params.csv").read_text().splitlines()[1:]
    assert len(rows) == 8 and all(r.split(",")[2] == "0" for r in rows)
    assert all(line.count(",") == 2 * 113 for line in (out / "landmarks.csv").read_text().splitlines()[1:])


def test_implausible_fits_and_shot_cuts(candide, trained, sequences):
    active, _ = trained
    warp = CpuWarp(NormalisedLayout(candide))
    starts = []
    tracker = Tracker(candide, active, warp, detector=lambda f: list(starts))
    from glaam.synth.sequence import load_sequence

    seq = load_sequence(sequences[0])
    p = seq.params[0]
    shape = (480, 640, 3)
    assert tracker.plausible(p, 0.0, shape)
    assert not tracker.plausible(np.where(np.arange(len(p)) == 3, np.nan, p), 0.0, shape)
    assert not tracker.plausible(p, tracker.max_error * 2, shape)
    assert not tracker.plausible(compose(p, np.r_[0, 2.0, 0, 0, 0, 0, np.zeros(6)]), 0.0, shape)  # yaw 2 rad
    far = p.copy()
    far[3] = 900.0
    assert not tracker.plausible(far, 0.0, shape)
    # a cut to a black frame: the tracker re-initialises (and finds nothing there)
    frame = cv2.cvtColor(next(iter(seq.read_frames(rgb=True))), cv2.COLOR_RGB2BGR)
    starts.append(p)
    first = tracker.process(frame, 0, 0.0)
    assert first.success and first.reinit
    assert not tracker.process(frame, 1, 0.04).reinit
    starts.clear()
    cut = tracker.process(np.zeros_like(frame), 2, 0.08)
    assert cut.reinit and not cut.success


def test_prediction_and_the_retry_from_the_last_fit(candide, trained, sequences):
    """The start is the constant-velocity prediction; when the search from it ends well
    above the last frame's error, the last fit itself is tried too and the better kept."""
    from glaam.synth.sequence import load_sequence
    from glaam.texture.structure import Structure
    from glaam.tracking.search import SearchResult

    active, _ = trained
    tracker = Tracker(candide, active, CpuWarp(NormalisedLayout(candide)), detector=lambda f: [])
    seq = load_sequence(sequences[0])
    before, now = seq.params[0], seq.params[1]
    tracker.params, tracker._previous, tracker._last_error = now, before, 0.01
    predicted = tracker.predicted()
    np.testing.assert_allclose(predicted, 2 * now - before)
    starts = []

    def fake_fit(frame, p0, stats):  # the prediction lands badly, the last fit well
        starts.append(p0.copy())
        stats["iterations"] += 1
        error = 0.01 if np.array_equal(p0, now) else 5 * tracker.settings.retry_factor * 0.01
        face_like = Structure(contrast=0.2, sharpness=1.0)  # the frame is a stand-in: its texture is not measured
        return p0.copy(), SearchResult(p0.copy(), error, 1, True, structure=face_like)

    tracker._fit = fake_fit
    frame = np.zeros((480, 640, 3), np.uint8)
    tracker._shot_cut(tracker.prepare(frame))  # a reference thumbnail: the next frame is no cut
    tracker.params, tracker._previous, tracker._last_error = now, before, 0.01
    result = tracker.process(frame, 2, 0.08)
    np.testing.assert_allclose(starts[0], predicted)
    np.testing.assert_array_equal(starts[1], now)
    assert result.success and result.error == pytest.approx(0.01) and result.iterations == 2
    np.testing.assert_array_equal(result.params, now)


def _frame_and_truth(directory, index):
    """Frame ``index`` of a synthetic sequence (BGR) and its true parameters."""
    from glaam.synth.sequence import load_sequence

    seq = load_sequence(directory)
    return next(f for i, f in enumerate(seq.read_frames(rgb=False)) if i == index), seq.params[index]


def test_restarts_search_again_from_moved_action_units(candide, trained, sequences):
    """With restarts a fit is searched again from its result with the units moved; the lowest error wins."""
    from glaam.tracking.tracker import TrackerSettings

    active, _ = trained
    warp = CpuWarp(NormalisedLayout(candide))
    frame, truth = _frame_and_truth(sequences[0], 40)
    jaw = 6 + candide.action_unit_keys.index("jaw_drop")
    start = truth.copy()
    start[jaw] += 1.0  # the mouth far open: beyond what one search from here undoes
    plain = Tracker(candide, active, warp, detector=lambda f: [])
    settings = TrackerSettings(restarts=((("jaw_drop", -1.0),), (("no_such_unit", 1.0),)))
    restarting = Tracker(candide, active, warp, detector=lambda f: [], settings=settings)
    assert len(restarting._restarts) == 1  # units the model lacks are left out
    stats = [{"iterations": 0, "ms_window": 0.0, "ms_warp": 0.0, "ms_delta_p": 0.0} for _ in range(2)]
    (p1, r1), (p2, r2) = plain._fit(frame, start, stats[0]), restarting._fit(frame, start, stats[1])
    assert stats[1]["iterations"] > stats[0]["iterations"]
    assert r2.error < 0.9 * r1.error
    # Where the plain search also undoes the displacement (it can, on another BLAS),
    # both land within the tracker's AU accuracy of the truth; 0.05 levels is 5% of the
    # displacement and three times the synthetic AU RMSE (about 0.016).
    assert abs(p2[jaw] - truth[jaw]) < max(0.5 * abs(p1[jaw] - truth[jaw]), 0.05)


def test_a_person_models_label_range_bounds_its_action_units(candide, trained, sequences):
    """A person model that records its labels' action-unit range: a tracked fit outside the
    widened range (kept, or lost for its action units) is re-initialised with the searches held
    within it, from the last good pose with each recorded expression too; where nothing fits
    there, it is searched again from itself held within the range, and kept as it was (where
    plausible) when that fails too.  A model without the record, or a generic one, has no such
    bounds."""
    import copy

    from glaam.synth.sequence import load_sequence
    from glaam.texture.structure import Structure
    from glaam.tracking.search import SearchResult
    from glaam.tracking.tracker import Plausibility, action_unit_bounds

    active, _ = trained
    bare = copy.copy(active)
    bare.training = {k: v for k, v in active.training.items() if k != "action_unit_range"}
    assert bare.is_person_model and action_unit_bounds(bare, Plausibility()) is None  # no record
    person = copy.copy(active)
    k = len(active.action_units)
    examples = [[0.1] * k, [0.2] * k]
    person.training = dict(active.training) | {"action_unit_range": [[-0.1] * k, [0.3] * k],
                                               "action_unit_examples": examples}
    low, high = action_unit_bounds(person, Plausibility())
    # widened by a quarter of the 0.4 range plus 0.1 units on each side
    np.testing.assert_allclose(low, -0.1 - 0.25 * 0.4 - 0.1)
    np.testing.assert_allclose(high, 0.3 + 0.25 * 0.4 + 0.1)
    wide = copy.copy(person)
    wide.training = dict(person.training) | {"action_unit_range": [[-5.0] * k, [5.0] * k]}
    np.testing.assert_allclose(action_unit_bounds(wide, Plausibility())[1], Plausibility().au_range[1])
    generic = copy.copy(person)
    generic.training = dict(person.training) | {"person": False}
    assert action_unit_bounds(generic, Plausibility()) is None
    broken = copy.copy(person)
    broken.training = dict(person.training) | {"action_unit_range": [[0.0], [1.0]]}
    assert action_unit_bounds(broken, Plausibility()) is None

    seq = load_sequence(sequences[0])
    p = seq.params[0].copy()
    p[6:] = 0.2
    det = p.copy()
    det[3] += 5.0
    tracker = Tracker(candide, person, CpuWarp(NormalisedLayout(candide)), detector=lambda f: [det], finder=None)
    shape = (480, 640, 3)
    out = p.copy()
    out[6] = high[0] + 0.05
    assert tracker.plausible(out, 0.0, shape)  # plausible as a face ...
    assert tracker._within_person_range(p) and not tracker._within_person_range(out)  # ... not as this person

    starts, bounds_seen = [], []
    errors = {}  # the error of each kind of search: "tracked", "reinit", "held"
    held_start = out.copy()  # the held search's start: the tracked fit, its units clipped into the range

    def fake_fit(frame, p0, stats):  # the tracked search leaves the range; the others do not
        starts.append(p0.copy())
        bounds_seen.append(tracker.search.bounds)
        face_like = Structure(contrast=0.2, sharpness=1.0)  # the frame is a stand-in
        kind = "tracked" if len(starts) == 1 else "held" if np.array_equal(p0, held_start) else "reinit"
        q = tracked.copy() if kind == "tracked" else p0.copy()
        return q, SearchResult(q, errors[kind], 1, True, structure=face_like)

    tracker._fit = fake_fit
    frame = np.zeros(shape, np.uint8)
    recall = p.copy()
    recall[6:] = 0.25
    good, bad = 0.5 * tracker.max_error, 2.0 * tracker.max_error
    beyond = out.copy()
    beyond[6] = Plausibility().au_range[1] + 0.5  # implausible as a face too: the track would be lost
    # (the tracked fit, the re-initialisation's error, the held search's error): what comes out
    cases = [(out, good, bad, "reinit"), (out, bad, good, "held"), (out, bad, bad, "kept"),
             (beyond, bad, good, "held"), (beyond, bad, bad, "lost")]
    for tracked, reinit_error, held_error, outcome in cases:
        held_start[:] = np.r_[tracked[:6], np.clip(tracked[6:], low, high)]
        errors.update(tracked=0.3 * tracker.max_error, reinit=reinit_error, held=held_error)
        starts.clear()
        bounds_seen.clear()
        tracker.reset()
        tracker._shot_cut(tracker.prepare(frame))  # a reference thumbnail: the next frame is no cut
        tracker.params, tracker._last_error = recall.copy(), 0.3 * tracker.max_error
        tracker._last_good = (9, recall)
        result = tracker.process(frame, 10, 0.4)
        np.testing.assert_array_equal(starts[0], recall)  # the tracked search, unbounded
        assert bounds_seen[0] is None
        np.testing.assert_array_equal(starts[1], recall)  # the re-initialisation: the last good fit,
        for start, aus in zip(starts[2:4], examples):  # its pose with each recorded expression,
            np.testing.assert_array_equal(start, np.r_[recall[:6], aus])
        n_reinit = 4 + len(tracker.settings.init_scales)  # then the detector's start at each scale
        assert all(b is not None and np.array_equal(b[1], high) for b in bounds_seen[1:])
        assert tracker.search.bounds is None
        if outcome == "reinit":
            assert len(starts) == n_reinit
            assert result.success and result.reinit and tracker._within_person_range(result.params)
            continue
        # nothing fits within the range from the detector's starts: the track goes on from its
        # fit, searched again held within the range (the action units clipped into it)
        assert len(starts) == n_reinit + 1
        np.testing.assert_array_equal(starts[-1], held_start)
        if outcome == "held":
            assert result.success and not result.reinit
            np.testing.assert_array_equal(result.params, held_start)
        elif outcome == "kept":  # nor within it from there: the fit as it was
            assert result.success and not result.reinit
            np.testing.assert_array_equal(result.params, out)
        else:
            assert not result.success


def test_bounded_search_keeps_action_units_in_range(candide, trained, sequences):
    """With :attr:`FixedUpdateSearch.bounds` a search from outside the range ends inside it."""
    active, _ = trained
    warp = CpuWarp(NormalisedLayout(candide))
    frame, truth = _frame_and_truth(sequences[0], 40)
    search = FixedUpdateSearch(candide, active, warp)
    k = len(active.action_units)
    low, high = truth[6:] - 0.05, truth[6:] + 0.05
    search.bounds = (low, high)
    start = truth.copy()
    start[6:] += 0.8  # every unit far above its range
    win = working_window(frame, start, mode="gray")
    warp.set_frame(win.image)
    r = search.run(win.to_window(start), active.shape_levels)
    assert r.params.shape == (6 + k,)
    assert (r.params[6:] >= low - 1e-12).all() and (r.params[6:] <= high + 1e-12).all()


def test_residual_choice_is_measured(candide, trained, gl):
    from glaam.tracking.residual_choice import choose_residual
    from glaam.warp.gl import GlWarp

    active, _ = trained
    residual, timings = choose_residual(active, GlWarp(NormalisedLayout(candide), gl), repeats=5)
    assert set(timings) == {"cpu", "gl"} and all(t > 0 for t in timings.values())
    assert residual.name == min(timings, key=timings.get)


@pytest.mark.parametrize("argv, words", [
    (["track", "/nonexistent.mp4"], "not found"),
    (["track", "{video}", "--mode", "rgb"], "not rgb"),
    (["track", "{empty}"], "empty"),
    (["track", "{video}", "--max-frames", "0"], "max-frames"),
    (["track", "{empty}", "--adapt"], "empty"),
    (["track", "/nonexistent.mp4", "--adapt"], "not found"),
    (["track", "{video}", "--adapt", "--adapt-frames", "2"], "adapt-frames"),
])
def test_track_bad_input_exits_2(trained, sequences, tmp_path, capsys, argv, words):
    _, path = trained
    empty = tmp_path / "empty.mp4"
    empty.write_bytes(b"")
    argv = [a.format(video=sequences[0] / "video.avi", empty=empty) for a in argv]
    assert main(argv + ["--model", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0]


@pytest.mark.slow
def test_track_adapt_bootstraps_a_person_model_first(candide, trained, sequences, tmp_path, capsys):
    """--adapt --no-teacher: the person model is saved beside the outputs, carries the bootstrap's
    report, and tracks the sequence within the synthetic criteria."""
    from glaam.activemodel import load_active_model

    _, path = trained
    out = tmp_path / "adapted"
    assert main(["track", str(sequences[0] / "video.avi"), "--model", str(path), "--out", str(out),
                 "--backend", "cpu", "--adapt", "--no-teacher"]) == 0
    person = load_active_model(out / "model.npz")
    assert person.texture.n_components == 0 and len(person.training["bootstrap"]["rounds"]) == 3
    assert person.training["bootstrap"]["rounds"][0]["frames"] == 90
    assert "person-specific model" in capsys.readouterr().err
    acc = evaluate_synthetic(out, sequences[0])
    assert acc["lost"] == 0 and acc["median_vertex_error_px"] <= 1.0


@pytest.mark.slow
def test_the_person_model_is_cached_and_rebuilt_when_its_inputs_change(candide, trained, sequences, tmp_path,
                                                                        capsys):
    """A second run on the same video and generic model reuses OUT/model.npz; another video or
    another generic model makes it again."""
    import shutil

    from glaam.activemodel import load_active_model

    _, path = trained
    video = tmp_path / "clip.avi"
    shutil.copy(sequences[0] / "video.avi", video)
    out = tmp_path / "out"
    argv = ["track", str(video), "--model", str(path), "--out", str(out), "--backend", "cpu", "--adapt",
            "--adapt-frames", "30", "--max-frames", "30"]
    assert main(argv) == 0
    first = load_active_model(out / "model.npz")
    capsys.readouterr()
    assert main(argv) == 0
    assert "reused" in capsys.readouterr().err
    np.testing.assert_array_equal(load_active_model(out / "model.npz").update, first.update)
    shutil.copy(sequences[1] / "video.avi", video)  # the same name, another video
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "reused" not in err and "person-specific model" in err
    second = load_active_model(out / "model.npz")
    assert second.training["cache"]["video"] != first.training["cache"]["video"]
    generic = load_active_model(path)
    generic.update = generic.update * np.float32(1.001)  # another generic model
    other = tmp_path / "other-generic.npz"
    generic.save(other)
    assert main(argv[:3] + [str(other)] + argv[4:]) == 0
    assert "reused" not in capsys.readouterr().err
    assert load_active_model(out / "model.npz").training["cache"]["generic"] != second.training["cache"]["generic"]


def test_adapting_is_the_default_for_generic_models_only(candide, trained, sequences, tmp_path, capsys):
    """A model trained on one person's faces is used as it is; a generic one (mirrored faces of
    many people) first gets a person model, unless --no-adapt."""
    from glaam.activemodel import load_active_model

    _, path = trained
    person = load_active_model(path)
    assert person.is_person_model  # trained on a synthetic sequence of one face
    generic = load_active_model(path)
    generic.training = dict(generic.training) | {"person": False}
    generic_path = tmp_path / "generic.npz"
    generic.save(generic_path)
    video = sequences[0] / "video.avi"
    out = tmp_path / "o"
    for model, flag in ((path, []), (generic_path, ["--no-adapt"])):
        capsys.readouterr()
        assert main(["track", str(video), "--model", str(model), "--out", str(out), "--max-frames", "5",
                     "--backend", "cpu", *flag]) == 0
        err = capsys.readouterr().err
        assert "cannot adapt" not in err and "round 1/3" not in err and not (out / "model.npz").exists()
    assert main(["track", str(video), "--model", str(generic_path), "--out", str(out), "--max-frames", "5",
                 "--backend", "cpu", "--adapt-frames", "5"]) == 0
    # a person model was attempted (teacher or bootstrap): 5 frames are too few for either to finish
    assert "cannot adapt the model to this video" in capsys.readouterr().err
    assert main(["track", str(video), "--model", str(generic_path), "--out", str(out), "--no-adapt",
                 "--adapt-frames", "5"]) == 2


@pytest.mark.slow
def test_track_adapt_frames_limits_the_bootstrap(trained, sequences, tmp_path):
    from glaam.activemodel import load_active_model

    _, path = trained
    out = tmp_path / "adapted"
    assert main(["track", str(sequences[0] / "video.avi"), "--model", str(path), "--out", str(out),
                 "--backend", "cpu", "--adapt", "--no-teacher", "--adapt-frames", "40"]) == 0
    rounds = load_active_model(out / "model.npz").training["bootstrap"]["rounds"]
    assert all(r["frames"] == 40 for r in rounds)
    assert len((out / "params.csv").read_text().splitlines()) == 1 + 90  # the whole video tracked


@pytest.mark.slow
def test_track_adapt_without_a_face_falls_back_to_the_generic_model(trained, tmp_path, capsys):
    _, path = trained
    video = tmp_path / "blank.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 25, (160, 120))
    for _ in range(6):
        writer.write(np.full((120, 160, 3), 90, np.uint8))
    writer.release()
    out = tmp_path / "out"
    assert main(["track", str(video), "--model", str(path), "--out", str(out), "--backend", "cpu",
                 "--adapt"]) == 0
    assert "tracking with the generic model" in capsys.readouterr().err
    assert not (out / "model.npz").exists()
    rows = (out / "params.csv").read_text().splitlines()[1:]
    assert len(rows) == 6 and all(r.split(",")[2] == "0" for r in rows)


def test_reading_ahead_tracks_as_reading_in_turn(candide, trained, sequences):
    """The reader thread changes when frames are decoded, not what is tracked."""
    from glaam.synth.sequence import load_sequence
    from glaam.tracking.video import track_video

    active, _ = trained
    seq = load_sequence(sequences[0])
    warp = CpuWarp(NormalisedLayout(candide))
    runs = [track_video(Tracker(candide, active, warp, detector=lambda f: [seq.params[0]]), seq.video_path,
                        max_frames=40, read_ahead=ahead, decode_batch=batch)
            for ahead, batch in ((False, None), (True, None), (True, 16))]
    in_turn, ahead, batched = runs
    assert ahead.n_frames == in_turn.n_frames == batched.n_frames == 40
    assert ahead.found == in_turn.found == batched.found
    assert batched.index.tolist() == list(range(40))  # 16, 16, then the last 8, in order
    # the reader thread (and the batches) convert whole frames to gray, reading in turn converts
    # each crop: the same windows (a per-pixel integer formula,
    # test_prepared_frames_give_the_same_windows_and_thumbnail) through the same search, so the
    # same parameters far below a pixel's millionth
    for run in (ahead, batched):
        np.testing.assert_allclose(run.params, in_turn.params, rtol=0, atol=1e-9)
        assert (run.ms_frame > 0).all() and all(r.ms_decode > 0 for r in run.frames)


@pytest.mark.skipif(not kernel.available(), reason="numba not installed (glaam[fast])")
def test_the_compiled_search_tracks_alike_on_gl_and_cpu(candide, trained, sequences, gl):
    """GL samples as the compiled kernel does (frame_sample.glsl: the positions rounded to 1/32
    px, the same float32 interpolation), so the same track comes from either backend.

    A track is a chain of searches whose stopping rule flips on a rounding, so with a texture
    unit's 8-bit filter the two parted within frames (Table 1's sequence: the same iterations
    on 39% of its frames, fits up to 0.25 px apart; here, with the shader's rounding to 1/32 px
    left out, on 22%, 0.35 px apart on the median frame).  Here the same operations in the same
    order give the same track (every frame, 0 px on this host); a GL whose float rounding
    differed in a last bit would part from some frame on, hence a share of frames and a median.
    """
    from glaam.synth.sequence import load_sequence
    from glaam.tracking.video import track_video
    from glaam.warp.gl import GlWarp

    active, _ = trained
    seq = load_sequence(sequences[0])
    layout = NormalisedLayout(candide)
    settings = TrackerSettings(search=SearchSettings(kernel="compiled"))
    runs = {}
    for name, warp in (("cpu", CpuWarp(layout)), ("gl", GlWarp(layout, gl))):
        tracker = Tracker(candide, active, warp, detector=lambda f: [seq.params[0]], settings=settings)
        runs[name] = track_video(tracker, seq.video_path, max_frames=60)
        warp.close()
    cpu, gl_run = runs["cpu"], runs["gl"]
    assert cpu.found == gl_run.found == 60
    same = np.mean([a.iterations == b.iterations for a, b in zip(gl_run.frames, cpu.frames)])
    v = [np.array([FixedUpdateSearch(candide, active, CpuWarp(layout)).vertices(p, active.shape_levels)
                   for p in run.params]) for run in (cpu, gl_run)]
    apart = np.linalg.norm(v[0] - v[1], axis=2).max(axis=1)  # per frame, the farthest vertex
    assert same >= 0.95 and np.median(apart) < 1e-4, (same, np.median(apart))


class _StubFinder:
    """A face finder that finds nothing and confirms as told, counting its crop checks: the
    detector's box is the one asked about, moved right by ``shift`` of its width."""

    method = "dlib"

    def __init__(self, confirm=True, shift=0.0):
        self.answer, self.shift, self.checks = confirm, shift, []

    def find(self, frame):
        return []

    def confirm(self, frame, box):
        self.checks.append(box)
        return replace(box, x=box.x + self.shift * box.w) if self.answer else None


def _astronaut(sequences, n):
    from glaam.synth.sequence import load_sequence

    seq = load_sequence(sequences[0])
    frames = [cv2.cvtColor(f, cv2.COLOR_RGB2BGR) for _, f in zip(range(n), seq.read_frames(rgb=True))]
    return seq, frames


def test_a_face_rolled_beyond_the_first_starts_is_found_from_the_wide_ones(candide, trained, sequences):
    """A frame turned by 40 degrees about the face, the detector's box upright over it: the starts
    rolled by up to 15 degrees settle elsewhere, the wide ones (30) reach the face."""
    from glaam.detect.detectors import params_box

    active, _ = trained
    seq, frames = _astronaut(sequences, 31)
    p = np.array(seq.params[30], float)
    turn = cv2.getRotationMatrix2D((float(p[3]), float(p[4])), 40.0, 1.0)
    frame = cv2.warpAffine(frames[30], turn, frames[30].shape[1::-1], flags=cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_REPLICATE)
    finder = _StubFinder(confirm=True)
    finder.find = lambda f: [params_box(p, "dlib")]
    found = {}
    for wide in (TrackerSettings().wide_rolls, ()):
        tracker = Tracker(candide, active, CpuWarp(NormalisedLayout(candide)), finder=finder,
                          settings=TrackerSettings(wide_rolls=wide))
        found[wide] = tracker.process(frame, 0, 0.0)
    with_wide, without = found[TrackerSettings().wide_rolls], found[()]
    assert with_wide.success and abs(with_wide.params[2] - (p[2] + np.radians(40.0))) < 0.02
    assert not without.success


def test_verification_at_the_interval_drops_an_unconfirmed_track(candide, trained, sequences):
    """The finder re-confirms a kept track every verify_interval frames; a track it does not confirm is lost."""
    active, _ = trained
    seq, frames = _astronaut(sequences, 12)
    finder = _StubFinder(confirm=True)
    tracker = Tracker(candide, active, CpuWarp(NormalisedLayout(candide)), detector=lambda f: [seq.params[0]],
                      settings=TrackerSettings(verify_interval=4), finder=finder)
    results = [tracker.process(f, i, i / 25) for i, f in enumerate(frames)]
    assert all(r.success for r in results)
    # frame 0 re-initialises (confirmed there), then a check at 4 and 8 (no error jump on this sequence)
    assert len(finder.checks) == 3 and [r.ms_verify > 0 for r in results].count(True) == 2
    assert all(0.5 <= r.confidence <= 1.0 for r in results)
    finder.answer = False
    late = [tracker.process(f, 12 + i, (12 + i) / 25) for i, f in enumerate(frames[:5])]
    assert not late[0].success and late[0].confidence == 0.0  # frame 12 is due: not confirmed, lost
    assert all(not r.success and r.landmarks is None for r in late)  # and the re-initialisations need a confirmation


def test_verification_drops_a_fit_beside_the_detectors_box(candide, trained, sequences):
    """A face in the crop is not enough: the fit's box must lie on the detector's (agree_offset of
    its width); a fit beside it is dropped and the frame re-initialised from the detector's box."""
    from glaam.detect.detectors import params_box

    active, _ = trained
    seq, frames = _astronaut(sequences, 9)
    settings = TrackerSettings(verify_interval=4, verify_error_jump=1e9)
    finder = _StubFinder(shift=0.5 * settings.agree_offset)  # the detector's jitter: agrees
    tracker = Tracker(candide, active, CpuWarp(NormalisedLayout(candide)), detector=lambda f: [seq.params[0]],
                      settings=settings, finder=finder)
    early = [tracker.process(f, i, i / 25) for i, f in enumerate(frames[:5])]
    assert all(r.success for r in early) and early[4].ms_verify > 0 and not early[4].reinit
    # two tolerances off: half an inter-ocular distance, the same face still in the crop (within
    # FaceBox.matches' default half width, which says whether two boxes are one face)
    finder.shift = 2 * settings.agree_offset
    late = [tracker.process(f, i, i / 25) for i, f in zip(range(5, 9), frames[5:])]
    checked = [r for r in late if r.ms_verify > 0]
    assert checked and checked[0].reinit  # dropped at its check
    for r in late[late.index(checked[0]):]:
        # every fit reported from then on lies on a box the (stub) detector gave
        if r.success:
            box = params_box(r.params, "dlib")
            assert any(b.matches(box, settings.agree_offset, settings.agree_ratio)
                       for b in (replace(c, x=c.x + finder.shift * c.w) for c in finder.checks)), r.index


def test_an_error_jump_calls_for_a_check_only_above_the_noise_floor(candide, trained, sequences):
    """An error 2.5 times the track's recent level calls for a confirmation only above retry_floor
    of the failure threshold: a well-fitted face's errors lie far under it, where noise doubles them."""
    active, _ = trained
    seq, frames = _astronaut(sequences, 6)
    tracker = Tracker(candide, active, CpuWarp(NormalisedLayout(candide)), detector=lambda f: [seq.params[0]],
                      finder=_StubFinder())
    assert all(tracker.process(f, i, i / 25).success for i, f in enumerate(frames))
    level, floor = tracker._level, tracker.settings.retry_floor * tracker.max_error
    jump = tracker.settings.verify_error_jump
    assert 0 < 2 * jump * level < floor  # the synthetic face's fits: errors far under the floor
    index = 6  # long before the interval's check
    assert not tracker._verification_due(index, 2 * jump * level)
    assert tracker._verification_due(index, 1.01 * floor)


@pytest.mark.parametrize("kind", ["black", "gray", "blur"])
def test_a_texture_without_structure_is_never_a_face(candide, trained, sequences, kind):
    """Black, flat and blurred frames after a good track: no success, whatever the error."""
    active, _ = trained
    seq, frames = _astronaut(sequences, 6)
    tracker = Tracker(candide, active, CpuWarp(NormalisedLayout(candide)), detector=lambda f: [seq.params[0]],
                      finder=None)
    assert all(tracker.process(f, i, i / 25).success for i, f in enumerate(frames))
    last = frames[-1]
    bad = {"black": np.zeros_like(last), "gray": np.full_like(last, 128),
           "blur": cv2.GaussianBlur(last, (0, 0), 12.0)}[kind]
    tracker.settings = type(tracker.settings)(shot_cut=1.0)  # no cut: the track itself meets the frame
    for i in range(6, 10):
        r = tracker.process(bad, i, i / 25)
        assert not r.success and r.landmarks is None and r.confidence == 0.0
