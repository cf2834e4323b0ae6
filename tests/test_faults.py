"""Fault injection: bad names, stop signals, full disks, bad --out, short videos, bad models.

Every case checks the promises of the command line: bad input gives one
``glaam: error:`` line and exit status 2, never a traceback; nothing
half-written appears under a final name and no temporary file is left; a
run that ends early keeps the frames done, and ``timing.json`` and the
printed line say how it ended.  Subprocesses are used only where a signal
or the real process (its stdout, its exit status) is the point.
"""

from __future__ import annotations

import csv
import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from glaam.cli import main
from glaam.fap.encode import read_fap

REPO = Path(__file__).resolve().parents[1]
FINAL = ("params.csv", "landmarks.csv", "track.fap", "overlay.mp4", "timing.json")
LONG = 1000  # frames of the image folder the signal tests stop


# -- fixtures and helpers -------------------------------------------------------------


@pytest.fixture(scope="module")
def clip(small_sequence) -> Path:
    """A 40-frame 320x240 synthetic video (HuffYUV AVI)."""
    return small_sequence(40) / "video.avi"


@pytest.fixture(scope="module")
def model(clip, candide, tmp_path_factory) -> Path:
    """A small gray model trained on the clip's sequence."""
    path = tmp_path_factory.mktemp("model") / "m.npz"
    assert main(["train", str(clip.parent), "--out", str(path), "--backend", "cpu"]) == 0
    return path


@pytest.fixture(scope="module")
def frames(clip) -> list[np.ndarray]:
    cap = cv2.VideoCapture(os.fspath(clip))
    out = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        out.append(frame)
    cap.release()
    assert len(out) == 40
    return out


@pytest.fixture(scope="module")
def long_folder(frames, tmp_path_factory) -> Path:
    """1000 images: the clip's 40 frames 25 times over (hard links), long enough to signal mid-run."""
    src = tmp_path_factory.mktemp("png40")
    for i, f in enumerate(frames):
        assert cv2.imwrite(os.fspath(src / f"{i:03d}.png"), f)
    folder = tmp_path_factory.mktemp("png1000")
    for i in range(LONG):
        target = folder / f"frame{i:04d}.png"
        try:
            os.link(src / f"{i % 40:03d}.png", target)
        except OSError:
            shutil.copyfile(src / f"{i % 40:03d}.png", target)
    return folder


def track(video, model, out, *extra) -> list[str]:
    return ["track", str(video), "--model", str(model), "--out", str(out), "--backend", "cpu", *extra]


def hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def rows(path: Path) -> list[list[str]]:
    with open(path, newline="") as f:
        return list(csv.reader(f))[1:]


def timing(out: Path) -> dict:
    return json.loads((out / "timing.json").read_text())


def video_frames(path: Path) -> int:
    cap = cv2.VideoCapture(os.fspath(path))
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    return n


def check_outputs(out: Path, overlay: bool = False) -> int:
    """Every output parses and they agree on the frames done; returns that count."""
    assert not hidden(out)
    params, landmarks = rows(out / "params.csv"), rows(out / "landmarks.csv")
    n = len(params)
    assert [r[0] for r in params] == [str(i) for i in range(n)]
    assert [r[0] for r in landmarks] == [str(i) for i in range(n)]
    header, fap = read_fap(out / "track.fap")
    assert header.n_frames == len(fap) == n
    assert timing(out)["frames"] == n
    if overlay and n:
        assert video_frames(out / "overlay.mp4") == n
    return n


def one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert "Traceback" not in err
    assert lines and lines[-1].startswith("glaam: error: "), err
    return lines[-1]


def seed_old_run(out: Path) -> None:
    """An earlier run's outputs, which must not survive beside the new ones."""
    out.mkdir(parents=True, exist_ok=True)
    for name in FINAL:
        (out / name).write_text("old\n")


def _default_signals():
    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):  # e.g. SIGHUP ignored under nohup
        signal.signal(s, signal.SIG_DFL)


def cli_process(*args) -> subprocess.Popen:
    """``glaam ARGS`` in a child process with the stop signals at their defaults."""
    env = dict(os.environ, LP_NUM_THREADS="0", PYTHONPATH=os.fspath(REPO))
    return subprocess.Popen([sys.executable, "-m", "glaam.cli", *map(os.fspath, args)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, preexec_fn=_default_signals)


def wait_for_frame_loop(p: subprocess.Popen, out: Path) -> None:
    """Until the run's temporary files appear (its frame loop has begun) or it exits."""
    deadline = time.monotonic() + 120  # a guard against a hung child, not a measurement
    while not list(out.glob(".params.*.csv")) and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)


# -- 1. file names that are not ASCII -----------------------------------------------


def test_non_ascii_video_name_tracks_and_replaces_an_earlier_run(clip, model, tmp_path, capsys):
    video = tmp_path / "ñé vidéo.avi"
    os.link(clip, video)
    out = tmp_path / "out ñ"
    seed_old_run(out)
    assert main(track(video, model, out, "--max-frames", "6")) == 0
    assert "status: complete" in capsys.readouterr().out
    assert check_outputs(out) == 6
    assert read_fap(out / "track.fap")[0].name == "ñé_vidéo"  # UTF-8, whitespace as _
    assert timing(out)["status"] == "complete" and timing(out)["video"] == str(video)


def test_undecodable_file_name_bytes(clip, model, tmp_path):
    """A name that is not valid UTF-8: OpenCV gets the bytes, the FAP header an escape."""
    video = os.fsdecode(os.fsencode(tmp_path) + b"/clip\xff.avi")
    try:
        os.link(clip, video)
    except (OSError, UnicodeEncodeError):
        pytest.skip("this file system refuses names that are not UTF-8")
    out = os.fsdecode(os.fsencode(tmp_path) + b"/out\xfe")
    p = cli_process(*track(video, model, out, "--max-frames", "4"))
    stdout, stderr = p.communicate(timeout=120)
    assert p.returncode == 0, stderr.decode(errors="replace")
    assert b"Traceback" not in stderr
    assert os.fsencode(out) in stdout  # printed as the OS gave it
    assert check_outputs(Path(out)) == 4
    assert read_fap(Path(out) / "track.fap")[0].name == "clip\\xff"


# -- 2. stop signals ------------------------------------------------------------------


@pytest.mark.parametrize("signum, seed", [(signal.SIGTERM, 11), (signal.SIGHUP, 12), (signal.SIGINT, 13)])
def test_stop_signal_mid_run_leaves_complete_outputs(long_folder, model, tmp_path, signum, seed):
    out = tmp_path / "out"
    seed_old_run(out)
    p = cli_process(*track(long_folder, model, out, "--overlay"))
    wait_for_frame_loop(p, out)
    time.sleep(float(np.random.default_rng(seed).uniform(0.0, 0.3)))
    p.send_signal(signum)
    stdout, stderr = p.communicate(timeout=120)
    name = signal.Signals(signum).name
    assert p.returncode == 128 + signum, stderr.decode(errors="replace")
    assert b"Traceback" not in stderr
    n = check_outputs(out, overlay=True)
    assert 0 < n < LONG
    t = timing(out)
    assert t["status"] == "interrupted" and t["signal"] == name
    assert f"{n} frames".encode() in stdout and f"status: interrupted by {name}".encode() in stdout


def test_two_quick_ctrl_c_still_close_every_output(long_folder, model, tmp_path):
    out = tmp_path / "out"
    p = cli_process(*track(long_folder, model, out, "--overlay"))
    wait_for_frame_loop(p, out)
    time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    p.send_signal(signal.SIGINT)  # the second lands while the first is being handled
    stdout, stderr = p.communicate(timeout=120)
    assert p.returncode == 130 and b"Traceback" not in stderr
    check_outputs(out, overlay=True)
    assert timing(out)["status"] == "interrupted"


# -- 3. a full disk ---------------------------------------------------------------------


def enospc():
    return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_enospc_while_writing_rows(clip, model, tmp_path, capsys, monkeypatch):
    from glaam.outputs import files

    real = files.TrackOutputs.flush
    calls = []

    def flush(self):
        calls.append(1)
        if len(calls) > 2:  # the blocks of frames 0-3 and 4-7 go through
            raise enospc()
        return real(self)

    monkeypatch.setattr(files, "FLUSH_FRAMES", 4)
    monkeypatch.setattr(files.TrackOutputs, "flush", flush)
    out = tmp_path / "out"
    seed_old_run(out)
    assert main(track(clip, model, out, "--overlay", "--max-frames", "20")) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "No space left on device" in line and str(out) in line
    assert sorted(p.name for p in out.iterdir()) == ["timing.json"]  # nothing old, nothing half-written
    assert timing(out)["status"].startswith("failed: ") and "No space left" in timing(out)["status"]


def test_enospc_while_closing(clip, model, tmp_path, capsys, monkeypatch):
    import glaam.fap.encode

    def copy(src, dst, *a):
        raise enospc()

    monkeypatch.setattr(glaam.fap.encode.shutil, "copyfileobj", copy)
    out = tmp_path / "out"
    seed_old_run(out)
    assert main(track(clip, model, out, "--max-frames", "5")) == 2  # no --overlay: the old one goes too
    line = one_error_line(capsys.readouterr().err)
    assert "track.fap" in line and "No space left on device" in line
    assert sorted(p.name for p in out.iterdir()) == ["timing.json"]
    assert timing(out)["status"].startswith("failed: ")


def test_animate_refuses_a_video_the_writer_cut_short(clip, model, tmp_path, capsys, monkeypatch):
    out = tmp_path / "run"
    assert main(track(clip, model, out, "--max-frames", "8")) == 0
    real = cv2.VideoWriter

    class FullDisk:  # OpenCV's writer on a full disk: frames silently dropped
        def __init__(self, *args):
            self.writer, self.n = real(*args), 0

        def isOpened(self):
            return self.writer.isOpened()

        def write(self, img):
            self.n += 1
            if self.n <= 3:
                self.writer.write(img)

        def release(self):
            self.writer.release()

    monkeypatch.setattr(cv2, "VideoWriter", FullDisk)
    anim = tmp_path / "anim.mp4"
    assert main(["animate", str(out / "track.fap"), "--out", str(anim), "--size", "64x64",
                 "--backend", "cpu", "--texture", "skin"]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert str(anim) in line and "3 of 8 frames" in line
    assert not anim.exists() and not hidden(tmp_path)


@pytest.fixture
def tiny_disk(tmp_path):
    mount = tmp_path / "tiny"
    mount.mkdir()
    try:
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", os.fspath(mount)],
                              capture_output=True)
    except OSError:
        pytest.skip("no mount command")
    if done.returncode:
        pytest.skip("mounting a tmpfs is not permitted here")
    try:
        yield mount
    finally:
        subprocess.run(["umount", os.fspath(mount)], check=True)


def test_a_real_full_disk(clip, model, tmp_path, tiny_disk, capsys):
    out = tiny_disk / "out"
    assert main(track(clip, model, out, "--overlay")) == 2
    assert "No space left on device" in one_error_line(capsys.readouterr().err)
    assert not hidden(out)
    assert not [n for n in FINAL[:-1] if (out / n).exists()]
    run = tmp_path / "run"
    assert main(track(clip, model, run, "--max-frames", "12")) == 0
    st = os.statvfs(tiny_disk)
    (tiny_disk / "filler").write_bytes(bytes(st.f_bavail * st.f_frsize - 4096))  # 4 KiB left
    anim = tiny_disk / "anim.mp4"
    assert main(["animate", str(run / "track.fap"), "--out", str(anim), "--backend", "cpu",
                 "--texture", "skin", "--size", "160x160"]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert str(anim) in line and "No space left on device" in line
    assert not anim.exists() and not hidden(tiny_disk)


# -- 4. bad --out ---------------------------------------------------------------------------


@pytest.fixture
def read_only_folder(tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    if os.geteuid() != 0:
        folder.chmod(0o555)
        yield folder
        folder.chmod(0o755)
        return
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", os.fspath(folder)],
                          capture_output=True)
    if done.returncode:
        pytest.skip("root, and mounting a read-only tmpfs is not permitted here")
    yield folder
    subprocess.run(["umount", os.fspath(folder)], check=True)


def _face(tmp_path) -> Path:
    """A landmark file with an image beside it (the --out check comes before any fit)."""
    folder = tmp_path / "face"
    folder.mkdir()
    xy = np.stack(np.meshgrid(np.linspace(20, 80, 17), np.linspace(20, 80, 4)), -1).reshape(-1, 2)[:68]
    (folder / "f.pts").write_text("version: 1\nn_points: 68\n{\n"
                                  + "\n".join(f"{x:.1f} {y:.1f}" for x, y in xy) + "\n}\n")
    assert cv2.imwrite(os.fspath(folder / "f.png"), np.full((100, 100, 3), 128, np.uint8))
    return folder / "f.pts"


@pytest.mark.parametrize("command", ["track", "train", "fit"])
@pytest.mark.parametrize("where", ["regular file", "/dev/null", "under /proc", "read-only folder"])
def test_bad_out(command, where, clip, model, tmp_path, capsys, request):
    """The output folder (train: the model file's folder) is a file, a device, under /proc, read-only."""
    if where == "regular file":
        folder = tmp_path / "file"
        folder.write_text("x")
    elif where == "/dev/null":
        folder = Path("/dev/null")
    elif where == "under /proc":
        if not Path("/proc/self").is_dir():
            pytest.skip("no /proc on this system")
        folder = Path("/proc/glaam-out")
    else:
        folder = request.getfixturevalue("read_only_folder") / "out"
    if command == "train":
        args = ["train", str(clip.parent), "--out", str(folder / "m.npz"), "--backend", "cpu"]
    elif command == "track":
        args = track(clip, model, folder, "--max-frames", "2")
    else:
        args = ["fit", str(_face(tmp_path)), "--out", str(folder)]
    assert main(args) == 2
    line = one_error_line(capsys.readouterr().err)
    assert line.startswith("glaam: error: cannot ") and str(folder) in line


def test_train_out_an_existing_folder(clip, tmp_path, capsys):
    out = tmp_path / "x.npz"
    out.mkdir()
    assert main(["train", str(clip.parent), "--out", str(out), "--backend", "cpu"]) == 2
    assert one_error_line(capsys.readouterr().err) == f"glaam: error: cannot write {out}: it is a folder"


# -- 5. a truncated video ---------------------------------------------------------------------


def test_truncated_video_warns_and_says_where_it_ended(clip, model, tmp_path, capsys):
    cut = tmp_path / "cut.avi"
    data = clip.read_bytes()
    cut.write_bytes(data[: int(0.4 * len(data))])  # the AVI header still declares 40 frames
    cap = cv2.VideoCapture(os.fspath(cut))
    declared = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    cap.release()
    out = tmp_path / "out"
    assert main(track(cut, model, out)) == 0
    captured = capsys.readouterr()
    n = check_outputs(out)
    status = f"input ended early at frame {n} of {declared}"
    assert 0 < n < declared - 2
    assert timing(out)["status"] == status
    assert f"status: {status}" in captured.out
    assert f"glaam: warning: {cut}: {status}" in captured.err and "Traceback" not in captured.err


# -- 6. runs that end early say so in their files ---------------------------------------------


def test_mixed_sizes_are_refused_before_tracking(frames, model, tmp_path, capsys):
    pytest.importorskip("PIL")
    folder = tmp_path / "imgs"
    folder.mkdir()
    for i in range(6):
        img = frames[i] if i != 4 else cv2.resize(frames[i], (160, 120))
        cv2.imwrite(os.fspath(folder / f"{i}.png"), img)
    out = tmp_path / "out"
    assert main(track(folder, model, out)) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "4.png: image is 160x120, the folder's first is 320x240" in line
    assert not out.exists() or not list(out.iterdir())


def test_undecodable_image_mid_run_keeps_the_frames_done(frames, model, tmp_path, capsys):
    folder = tmp_path / "imgs"
    folder.mkdir()
    for i in range(8):
        cv2.imwrite(os.fspath(folder / f"{i}.png"), frames[i])
    bad = folder / "5.png"
    bad.write_bytes(bad.read_bytes()[:200])  # its header (the size) is intact, its pixels cut off
    out = tmp_path / "out"
    assert main(track(folder, model, out, "--overlay")) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "5.png: cannot decode image" in line and "status: failed after 5 frames" in line
    assert check_outputs(out, overlay=True) == 5
    assert timing(out)["status"] == f"failed: {bad}: cannot decode image"


def test_interrupt_in_process_marks_the_status(clip, model, tmp_path, capsys, monkeypatch):
    """A KeyboardInterrupt raised inside the loop (no handler: as in a library caller's thread)."""
    from glaam.tracking.tracker import Tracker

    real, seen = Tracker.process, []

    def process(self, frame, index, timestamp):
        seen.append(index)
        if index == 7:
            raise KeyboardInterrupt
        return real(self, frame, index, timestamp)

    monkeypatch.setattr(Tracker, "process", process)
    out = tmp_path / "out"
    assert main(track(clip, model, out, "--overlay")) == 130
    assert "status: interrupted" in capsys.readouterr().out
    assert check_outputs(out, overlay=True) == 7
    assert timing(out)["status"] == "interrupted"


# -- 7. a model holding NaN ------------------------------------------------------------------


def _edited_model(model, tmp_path, name, edit) -> Path:
    z = dict(np.load(model))
    edit(z)
    path = tmp_path / name
    np.savez(path, **z)
    return path


def test_nan_model_is_refused(clip, model, tmp_path, capsys):
    def nan(z):
        z["update"] = z["update"].copy()
        z["update"][3, 5] = np.nan

    bad = _edited_model(model, tmp_path, "nan.npz", nan)
    assert main(track(clip, bad, tmp_path / "out", "--max-frames", "2")) == 2
    assert one_error_line(capsys.readouterr().err) == \
        f"glaam: error: {bad}: corrupt model file ('update' holds NaN or infinite values)"
    assert not (tmp_path / "out" / "params.csv").exists()


# -- 8. the smaller ones ---------------------------------------------------------------------


def test_folder_as_model_or_candide(clip, model, tmp_path, capsys):
    assert main(track(clip, tmp_path, tmp_path / "out")) == 2
    assert one_error_line(capsys.readouterr().err) == f"glaam: error: {tmp_path}: a folder, not a model file"
    assert main(track(clip, model, tmp_path / "out", "--candide", str(tmp_path))) == 2
    assert "is a folder" in one_error_line(capsys.readouterr().err)


def test_random_and_pickled_npz(clip, model, tmp_path, capsys):
    noise = tmp_path / "noise.npz"
    noise.write_bytes(np.random.default_rng(5).bytes(2000))
    assert main(track(clip, noise, tmp_path / "out")) == 2
    line = one_error_line(capsys.readouterr().err)
    assert line == f"glaam: error: {noise}: not a glaam model file (not an .npz archive)"
    objects = _edited_model(model, tmp_path, "obj.npz", lambda z: z.update(mean=np.array([{}, 1], object)))
    assert main(track(clip, objects, tmp_path / "out")) == 2
    line = one_error_line(capsys.readouterr().err)
    assert line == f"glaam: error: {objects}: not a glaam model file (it holds Python objects, not arrays)"


def test_gray_model_labelled_rgb_names_the_file(clip, model, tmp_path, capsys):
    def relabel(z):
        meta = json.loads(str(z["meta"]))
        meta["mode"] = "rgb"
        z["meta"] = np.array(json.dumps(meta))

    bad = _edited_model(model, tmp_path, "rgb.npz", relabel)
    assert main(track(clip, bad, tmp_path / "out", "--max-frames", "2")) == 2
    line = one_error_line(capsys.readouterr().err)
    assert line.startswith(f"glaam: error: {bad}: ") and "rgb" in line


def test_info_parses_the_candide_file(tmp_path, capsys, candide):
    bad = tmp_path / "bad.wfm"
    bad.write_text("# a comment\nnot a number\n")
    assert main(["info", "--candide", str(bad)]) == 2
    assert one_error_line(capsys.readouterr().err).startswith(f"glaam: error: {bad}:2: expected")
    assert main(["info", "--candide", str(candide.wireframe.source)]) == 0
    assert f"({candide.n_vertices} vertices" in capsys.readouterr().out


def test_adapt_where_every_face_fails_exits_2(tmp_path, capsys, candide):
    pts = _face(tmp_path)
    pts.write_text("version: 1\nn_points: 67\n{\n" + "50 50\n" * 67 + "}\n")  # one point short
    assert main(["fit", str(pts), "--out", str(tmp_path / "out")]) == 2
    assert "none of the 1 face(s) could be fitted" in one_error_line(capsys.readouterr().err)


def test_adapt_frames_needs_adapt(clip, model, tmp_path, capsys):
    assert main(track(clip, model, tmp_path / "out", "--adapt-frames", "10")) == 2
    assert "--adapt-frames is for learning a person model" in one_error_line(capsys.readouterr().err)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("fps", ["1e308", "inf", "0", "-5", "1001"])
def test_fps_out_of_range_is_a_usage_error(clip, model, tmp_path, capsys, fps):
    with pytest.raises(SystemExit) as exc:
        main(track(clip, model, tmp_path / "out", "--fps", fps))
    assert exc.value.code == 2 and "--fps" in capsys.readouterr().err


def test_fps_replaces_a_video_files_rate_as_its_help_says(clip, model, tmp_path, capsys):
    from glaam.cli import build_parser

    with pytest.raises(SystemExit):
        build_parser().parse_args(["track", "--help"])
    assert "for a video file it replaces" in " ".join(capsys.readouterr().out.split())
    assert main(track(clip, model, tmp_path / "out", "--max-frames", "3", "--fps", "10")) == 0
    assert read_fap(tmp_path / "out" / "track.fap")[0].fps == 10
    p = [float(r[1]) for r in rows(tmp_path / "out" / "params.csv")]
    assert p == pytest.approx([0.0, 0.1, 0.2], abs=5e-5)  # timestamps written with 4 decimals


def _until(condition, seconds: float = 2.0) -> None:
    """Wait for ``condition()``: a signal sent to this process may reach another of its threads
    first (a library's worker thread), and Python runs the handler in the main thread a moment later."""
    end = time.monotonic() + seconds
    while not condition() and time.monotonic() < end:
        time.sleep(0.005)


def test_signal_policy_outside_and_inside_a_frame_loop():
    """Outside deferred() a stop signal raises at once (temporary files unwind); inside it waits.

    The signals used are those this process does not ignore: a job started in the background by
    a shell ignores SIGINT, and the policy leaves an ignored signal ignored.
    """
    from glaam.io import signals

    before = {s: signal.getsignal(s) for s in signals.STOP_SIGNALS}
    live = [s for s in signals.STOP_SIGNALS if before[s] is not signal.SIG_IGN]
    if len(live) < 2:
        pytest.skip("fewer than two of SIGINT, SIGTERM, SIGHUP are handled in this process")
    first, second = live[-1], live[0]
    with signals.stop_signals():
        for s in signals.STOP_SIGNALS:
            if before[s] is signal.SIG_IGN:
                assert signal.getsignal(s) is signal.SIG_IGN  # stays ignored
        with pytest.raises(signals.Interrupted) as exc:
            os.kill(os.getpid(), first)
            time.sleep(1)  # the handler runs before this returns
        assert exc.value.exit_status == 128 + first
        with signals.deferred() as stop:
            os.kill(os.getpid(), first)
            _until(lambda: stop)
            os.kill(os.getpid(), second)  # later ones are ignored: the first is the one
            time.sleep(0.05)
            assert stop.signum == first
            assert stop.take() == first and not stop
        with pytest.raises(signals.Interrupted) as exc:
            with signals.deferred() as stop:
                os.kill(os.getpid(), second)
                _until(lambda: stop)
        assert exc.value.exit_status == 128 + second
    assert {s: signal.getsignal(s) for s in signals.STOP_SIGNALS} == before  # handlers restored
