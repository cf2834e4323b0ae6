"""What ``glaam track`` writes: per-frame CSVs, the FAP stream, an overlay video, timing.

Convention (files in ``out_dir``, one row / frame per :meth:`TrackOutputs.write`):
    ``params.csv``: ``frame,timestamp,success,confidence,reinit,iterations,error,
    pose_Rx,pose_Ry,pose_Rz,pose_Tx,pose_Ty,pose_scale,au_<key>...``
    (OpenFace style; radians, frame pixels of the model origin with the
    origin top-left, pixels per model unit, action-unit levels as
    :mod:`glaam.candide.pose`); ``success`` 1 for a face the detector has
    confirmed, ``confidence`` in [0, 1] (0.5 and above exactly where
    ``success`` is 1, higher the further the error is under the tracker's
    threshold; 0 where no face); the pose and AU fields are empty when the
    frame has no parameters, ``error`` is empty when not finite.
    ``landmarks.csv``: ``frame,x_0..x_{n-1},y_0..y_{n-1}``, the projected
    CANDIDE-3 vertices in frame pixels; empty fields where ``success`` is 0.
    ``track.fap``: MPEG-4 FAPs (:mod:`glaam.fap.encode`), an all-zero mask for
    frames without success; its frame numbers count the frames written.
    ``overlay.mp4`` (``overlay=True``, codec mp4v; a run without it removes
    an earlier run's): the wireframe over the
    frame, green when tracked, orange on a re-initialised frame, red when
    lost, with ``frame, iterations, error, REINIT / LOST`` in the corner; not
    written when no frame was.
    ``timing.json`` (see :func:`timing_summary`), with the run's
    ``status``: ``complete``, ``interrupted`` (and ``signal``), ``input ended
    early at frame N of M`` or ``failed: <reason>``.

Convention (completeness): every file is written under a hidden temporary
name and renamed at :meth:`TrackOutputs.close`, which ``__exit__`` calls on
any exit, Ctrl-C included, so the frames written so far always form complete
files (and nothing half-written is ever visible under the final names);
``timing.json`` is written last.  A frame counts once :meth:`TrackOutputs.write`
has returned; an interruption inside it drops that frame from the CSVs and
the FAP file (the overlay may keep it; the command line defers signals to
the end of a frame, see :mod:`glaam.io.signals`).  Frames are kept and
their rows formatted and written together every :data:`FLUSH_FRAMES` frames
and at the close; an interrupted block of rows is written again.  When an
output cannot be written (:class:`OSError`: a full disk), no file can be
trusted: every temporary file and every output of the set under its final
name (an earlier run's included) is removed, and ``timing.json`` is written,
if it still can be, with only the video, mode, backend and the ``failed``
status.  Memory stays flat whatever the length of the video (the block of
frames, and six floats a frame for the timing).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import tempfile
import time
from array import array
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from glaam.candide.model import CandideModel
from glaam.errors import GlaamError, OutputError
from glaam.fap.encode import AuToFap, FapWriter
from glaam.io import signals
from glaam.io.atomic import atomic_path, atomic_write_text, output_folder
from glaam.io.cvpath import cv_path
from glaam.io.video import check_written_video, opencv_quiet
from glaam.numerics import median
from glaam.outputs.csvcells import fixed_point_rows
from glaam.tracking.result import FrameResult, TrackInfo

PARAMS_HEADER = (
    "frame,timestamp,success,confidence,reinit,iterations,error,"
    "pose_Rx,pose_Ry,pose_Rz,pose_Tx,pose_Ty,pose_scale"
)
_OK, _REINIT, _LOST = (90, 220, 90), (0, 170, 255), (40, 40, 255)  # BGR
#: frames kept by :class:`TrackOutputs` before their rows are formatted together and written
FLUSH_FRAMES = 64


class _Row(NamedTuple):
    """A frame kept for the next block of rows (copies: the tracker may reuse its arrays)."""

    index: int
    timestamp: float
    success: bool
    confidence: float
    reinit: bool
    iterations: int
    error: float
    params: np.ndarray | None  # (6 + k,)
    points: np.ndarray | None  # (2 n,): x_0..x_{n-1}, y_0..y_{n-1}; None without success


def _num(x) -> str:
    x = float(x)
    return f"{x:.7g}" if math.isfinite(x) else ""


def draw_overlay(frame_bgr: np.ndarray, result: FrameResult, edges: np.ndarray) -> np.ndarray:
    """A copy of the frame with the wireframe (antialiased) and a status line."""
    img = np.ascontiguousarray(frame_bgr).copy()
    color = _LOST if not result.success else _REINIT if result.reinit else _OK
    if result.landmarks is not None:
        pts = np.asarray(result.landmarks, float)[:, :2]
        if np.all(np.isfinite(pts)):
            seg = np.round(np.clip(pts, -1e5, 1e5) * 16).astype(np.int32)[edges]  # 4 fractional bits
            cv2.polylines(img, seg, False, color, 1, cv2.LINE_AA, 4)
    text = f"frame {result.index}  it {result.iterations}  err {result.error:.3g}"
    if result.reinit:
        text += "  REINIT"
    if not result.success:
        text += "  LOST"
    font, size = cv2.FONT_HERSHEY_SIMPLEX, 0.4
    (tw, th), base = cv2.getTextSize(text, font, size, 1)
    cv2.rectangle(img, (2, 2), (8 + tw, 8 + th + base), (0, 0, 0), cv2.FILLED)
    cv2.putText(img, text, (5, 5 + th), font, size, color, 1, cv2.LINE_AA)
    return img


class _Overlay:
    """mp4v writer on a temporary name; opened at the first frame."""

    def __init__(self, path: Path, fps: float):
        self.path, self.fps = path, fps if fps and fps > 0 else 25.0
        self.writer = self.tmp = self.size = None
        self.frames = 0

    def write(self, img: np.ndarray) -> None:
        if self.writer is None:
            fd, tmp = tempfile.mkstemp(prefix=f".{self.path.stem}.", suffix=".mp4", dir=self.path.parent)
            os.close(fd)
            self.tmp, self.size = Path(tmp), (img.shape[1], img.shape[0])
            self.writer = cv2.VideoWriter(cv_path(self.tmp), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, self.size)
            if not self.writer.isOpened():
                self.finish(commit=False)
                raise GlaamError(f"{self.path}: cannot open an mp4v video writer")
        if (img.shape[1], img.shape[0]) != self.size:
            img = cv2.resize(img, self.size)
        with opencv_quiet():
            self.writer.write(img)
        self.frames += 1

    def finish(self, commit: bool) -> None:
        if self.writer is not None:
            with opencv_quiet():
                self.writer.release()
            self.writer = None
        if self.tmp is not None:
            if commit and self.frames:
                try:
                    check_written_video(self.tmp, self.frames, self.path)
                except BaseException:
                    self.tmp.unlink(missing_ok=True)
                    self.tmp = None
                    raise
                mask = os.umask(0)
                os.umask(mask)
                os.chmod(self.tmp, 0o666 & ~mask)  # mkstemp makes 0600
                os.replace(self.tmp, self.path)
            else:
                self.tmp.unlink(missing_ok=True)
            self.tmp = None


def _stats(values) -> tuple[float | None, float | None]:
    if not len(values):
        return None, None
    a = np.frombuffer(values, dtype=np.float64) if isinstance(values, array) else np.asarray(values, float)
    return float(a.mean()), float(median(a))


class _Timing:
    """Per-frame timing samples (floats only), summarised at close."""

    KEYS = ("iterations_per_frame", "ms_per_frame", "ms_detect", "ms_verify", "ms_decode", "ms_per_iteration", "ms_delta_p", "ms_warp",
            "ms_window")

    def __init__(self):
        self.samples = {k: array("d") for k in self.KEYS}
        self.first: dict | None = None
        self.frames = self.successes = self.reinits = 0
        self.t_first = self.t_last = 0.0  # perf_counter at the first and the last frame written

    def add(self, r: FrameResult) -> None:
        self.t_last = time.perf_counter()
        if not self.frames:
            self.t_first = self.t_last
        s = {
            "iterations_per_frame": float(r.iterations),
            "ms_per_frame": r.ms_search + r.ms_detect + r.ms_verify,
            "ms_detect": r.ms_detect,
            "ms_verify": r.ms_verify,
            "ms_decode": r.ms_decode,
        }
        if r.iterations > 0:
            s["ms_per_iteration"] = r.ms_search / r.iterations
            s["ms_delta_p"] = r.ms_delta_p / r.iterations
            s["ms_warp"] = r.ms_warp / r.iterations
            s["ms_window"] = r.ms_window / r.iterations
        self.frames += 1
        self.successes += bool(r.success)
        self.reinits += bool(r.reinit)
        if self.first is None:
            self.first = s  # warm-up: kept aside, used only if it is the only frame
            return
        for k, v in s.items():
            self.samples[k].append(float(v))


def timing_summary(timing: _Timing, info: TrackInfo) -> dict:
    """The ``timing.json`` content.

    Means (and medians under ``"median"``) over all frames except the first
    (warm-up: GL shader compilation, caches, the detector's first run),
    failed frames included since they cost time too; with a single frame
    that frame is used.  ``ms_per_frame`` is search + detection
    + verification (no decode, no output writing), ``ms_detect`` and
    ``ms_verify`` those two parts; ``ms_per_iteration``, ``ms_delta_p``,
    ``ms_warp`` and ``ms_window`` are per iteration (a frame's totals divided by its
    iterations, frames with at least one); ``ms_decode`` per frame.
    """
    samples = timing.samples
    warmup = 1
    if timing.frames == 1 and timing.first is not None:
        samples = {k: array("d", [timing.first[k]] if k in timing.first else []) for k in _Timing.KEYS}
        warmup = 0
    means, medians = {}, {}
    for k in _Timing.KEYS:
        means[k], medians[k] = _stats(samples[k])
    span = timing.t_last - timing.t_first

    def rate(ms):
        return round(1e3 / ms, 1) if ms else None

    fps = {"decode": rate(means["ms_decode"]), "track": rate(means["ms_per_frame"]),
           "overall": round((timing.frames - 1) / span, 1) if timing.frames > 1 and span > 0 else None}
    return {
        "mode": info.mode,
        "backend": info.backend,
        "video": info.video,
        "frames": timing.frames,
        "successes": timing.successes,
        "reinits": timing.reinits,
        "warmup_frames_excluded": warmup if timing.frames else 0,
        **means,
        "median": medians,
        "fps": fps,
        "units": {
            "ms_per_frame": "ms per frame, search + detection + verification",
            "ms_detect": "ms per frame, the face detector and the starts over its boxes on frames that "
                         "re-initialise",
            "ms_verify": "ms per frame, the detector's confirmations of kept tracks",
            "ms_per_iteration": "ms per iteration, whole search / iterations",
            "ms_delta_p": "ms per iteration, residual + error + dp = U r",
            "ms_warp": "ms per iteration, warp (sample positions, sampling, readback)",
            "ms_window": "ms per iteration, working windows (crop, conversion, shrink, upload)",
            "ms_decode": "ms per frame, video decode and the reader thread's shot-cut thumbnail (0 for frames "
                         "held in memory)",
            "fps": "frames per second: decoding alone, tracking alone (search + detection), and overall "
                   "(frames written per second of the run; decoding runs beside tracking)",
        },
    }


class TrackOutputs:
    """Writes a tracking run's outputs into ``out_dir`` (see the module docstring).

    ``model``'s wireframe gives the edges and FAP units; the action units are
    ``info.action_units``, the order of ``params[6:]``.  ``neutral_shape``
    (the person's neutral shape, ``(n, 3)``) sets the FAP units; default the
    standard shape.  Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, out_dir, info: TrackInfo, model: CandideModel, overlay: bool = False,
                 neutral_shape=None):
        self.out_dir = output_folder(out_dir)
        self.info = info
        keys = tuple(info.action_units)
        if tuple(model.action_unit_keys) != keys:
            model = CandideModel(model.wireframe, keys)
        self.model = model
        self.n_params = 6 + len(keys)
        self.paths = {name: self.out_dir / name for name in ("params.csv", "landmarks.csv", "track.fap", "timing.json")}
        self.closed = False
        self._timing = _Timing()
        self._stack = contextlib.ExitStack()
        try:
            self._params = self._open_text("params.csv")
            self._landmarks = self._open_text("landmarks.csv")
            self._au2fap = AuToFap(model, neutral=neutral_shape)
            self._fap = FapWriter(self.paths["track.fap"], Path(info.video).stem or "glaam", info.fps or 25.0)
            self._stack.push(lambda et, e, tb: self._fap.close() if et is None else self._fap.discard())
            self._overlay = None
            if overlay:
                self.paths["overlay.mp4"] = self.out_dir / "overlay.mp4"
                self._overlay = _Overlay(self.paths["overlay.mp4"], info.fps)
                self._stack.push(lambda et, e, tb: self._overlay.finish(commit=et is None))
                self._edges = model.edges
            n = model.n_vertices
            self._params_format = ",".join(["%.7g"] * self.n_params)
            self._landmark_decimals = [0] + [3] * (2 * n)  # the frame, then x and y in pixels
            p0 = self._put(self._params, PARAMS_HEADER + "".join(f",au_{k}" for k in keys))
            l0 = self._put(self._landmarks, "frame," + ",".join([f"x_{i}" for i in range(n)] + [f"y_{i}" for i in range(n)]))
        except BaseException as exc:
            self._stack.__exit__(type(exc), exc, exc.__traceback__)
            raise
        # (frames, params bytes, landmarks bytes, FAP state) of the rows written, then the frames
        # not written yet; replaced by one assignment so an interrupt never splits it.
        self._mark = (0, p0, l0, self._fap.state, ())

    def _open_text(self, name: str):
        tmp = self._stack.enter_context(atomic_path(self.paths[name]))
        return self._stack.enter_context(open(tmp, "wb"))

    @staticmethod
    def _put(f, line: str) -> int:
        data = (line + "\n").encode("ascii")
        f.write(data)
        return len(data)

    @property
    def n_frames(self) -> int:
        return self._mark[0] + len(self._mark[4])

    def write(self, frame_bgr: np.ndarray | None, result: FrameResult) -> None:
        """Add one frame's rows (and overlay frame when ``frame_bgr`` is given)."""
        if self.closed:
            raise ValueError("TrackOutputs is closed")
        r = result
        p = None if r.params is None else np.array(r.params, float).ravel()
        if p is not None and p.shape != (self.n_params,):
            raise ValueError(f"frame {r.index}: expected {self.n_params} parameters, got {p.shape}")
        nv = self.model.n_vertices
        xy = None
        if r.success and r.landmarks is not None:
            pts = np.asarray(r.landmarks, float)[:, :2]
            if pts.shape != (nv, 2):
                raise ValueError(f"frame {r.index}: expected ({nv}, 2) landmarks, got {pts.shape}")
            xy = np.concatenate([pts[:, 0], pts[:, 1]])
        row = _Row(int(r.index), float(r.timestamp), bool(r.success), float(r.confidence), bool(r.reinit),
                   int(r.iterations), float(r.error), p, xy)
        if self._overlay is not None and frame_bgr is not None:
            self._overlay.write(draw_overlay(frame_bgr, r, self._edges))
        *written, pending = self._mark
        self._mark = (*written, pending + (row,))
        self._timing.add(r)
        if len(pending) + 1 >= FLUSH_FRAMES:
            self.flush()

    def flush(self) -> None:
        """Format the frames not written yet and write their rows to the (temporary) files."""
        n, pp, pl, fs, rows = self._mark
        if not rows:
            return
        if any(pos != f.tell() for pos, f in ((pp, self._params), (pl, self._landmarks))):
            self._truncate()  # an earlier flush was interrupted half-way
        nv = self.model.n_vertices
        finite = [r.params is not None and bool(np.isfinite(r.params).all()) for r in rows]
        lines = []
        for r, whole in zip(rows, finite):
            head = (f"{r.index},{r.timestamp:.4f},{int(r.success)},{r.confidence:.3f},{int(r.reinit)},"
                    f"{r.iterations},{_num(r.error)},")
            if r.params is None:
                lines.append(head + "," * (self.n_params - 1))
            elif whole:
                lines.append(head + self._params_format % tuple(r.params.tolist()))
            else:
                lines.append(head + ",".join(_num(v) for v in r.params))
        params = ("\n".join(lines) + "\n").encode("ascii")
        table = np.full((len(rows), 1 + 2 * nv), np.nan)  # NaN: an empty cell
        table[:, 0] = [r.index for r in rows]
        with_points = [i for i, r in enumerate(rows) if r.points is not None]
        if with_points:
            table[with_points, 1:] = [rows[i].points for i in with_points]
        landmarks = fixed_point_rows(table, self._landmark_decimals)
        animated = [i for i, (r, whole) in enumerate(zip(rows, finite)) if r.success and whole]
        faps = [None] * len(rows)  # None: a frame without FAPs
        if animated:
            for i, values in zip(animated, self._au2fap.fap_rows([rows[i].params for i in animated]).tolist()):
                faps[i] = values
        self._params.write(params)
        self._landmarks.write(landmarks)
        self._fap.write_rows(self._au2fap.mask_faps(), faps)
        self._mark = (n + len(rows), pp + len(params), pl + len(landmarks), self._fap.state, ())

    def _truncate(self) -> None:
        _, pp, pl, fs, _ = self._mark
        for f, pos in ((self._params, pp), (self._landmarks, pl)):
            f.flush()
            f.seek(pos)
            f.truncate()
        self._fap.restore(fs)

    def close(self, status: str = "complete", signum: int | None = None) -> None:
        """Finish every file and rename it into place, ``timing.json`` last (idempotent).

        ``status`` goes into ``timing.json`` (see the module docstring), with
        ``signal`` (its name) when ``signum`` is given.  Stop signals wait
        until the files are closed.  An output that cannot be written
        removes them all (see the module docstring) and raises
        :class:`~glaam.errors.OutputError`.
        """
        if self.closed:
            return
        self.closed = True
        with signals.deferred():
            try:
                self.flush()
                self._truncate()
                self._stack.close()
                if self._overlay is None:  # an earlier run's overlay shows another track
                    (self.out_dir / "overlay.mp4").unlink(missing_ok=True)
                summary = {"status": status}
                if signum is not None:
                    summary["signal"] = signals.signal_name(signum)
                summary.update(timing_summary(self._timing, self.info))
                atomic_write_text(self.paths["timing.json"], json.dumps(summary, indent=2) + "\n")
            except (OSError, OutputError) as exc:
                raise self._abandon(exc) from exc

    def _abandon(self, exc: BaseException) -> OutputError:
        """Remove every temporary file and every output under its final name, write a
        ``timing.json`` with the failure if possible; the :class:`OutputError` to raise."""
        self.closed = True
        with contextlib.suppress(Exception):
            self._stack.__exit__(type(exc), exc, exc.__traceback__)
        if isinstance(exc, OutputError):
            error = exc
        else:
            reason = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
            error = OutputError(f"cannot write the outputs in {self.out_dir}: {reason}")
        for path in {*self.paths.values(), self.out_dir / "overlay.mp4"}:  # an earlier run's overlay too
            with contextlib.suppress(OSError):
                path.unlink(missing_ok=True)
        info = self.info
        failure = {"status": f"failed: {error}", "mode": info.mode, "backend": info.backend, "video": info.video,
                   "frames": 0}
        with contextlib.suppress(Exception):
            atomic_write_text(self.paths["timing.json"], json.dumps(failure, indent=2) + "\n")
        return error

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        # also on errors and Ctrl-C: the frames written are complete, the status says why they end
        if exc_type is None:
            self.close()
        elif issubclass(exc_type, KeyboardInterrupt):
            self.close("interrupted", getattr(exc, "signum", signal.SIGINT))
        elif issubclass(exc_type, (OSError, OutputError)):
            if not self.closed:
                raise self._abandon(exc) from exc
        else:
            self.close(f"failed: {' '.join(str(exc).split()) or exc_type.__name__}")
            if isinstance(exc, GlaamError):  # bad input found mid-run: say what the files hold
                raise GlaamError(f"{exc}; status: failed after {self.n_frames} frames, "
                                 f"which {self.out_dir} holds") from exc
        return False
