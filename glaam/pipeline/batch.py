"""Many videos: :func:`glaam.pipeline.track.track` on each, in worker processes or on a Dask cluster.

Every input becomes one job: track the video into ``OUT/<name>/`` exactly as
``glaam track VIDEO --out OUT/<name>`` does (the same code, the same files).
A job that fails (a corrupt or truncated file, something that is not a
video) becomes a row of ``OUT/summary.csv`` with its error; the others go
on.  A folder whose ``timing.json`` says its input was tracked to the end
(``complete``, or ``input ended early``, where a rerun would stop at the
same frame) is skipped on the next run; an interrupted or failed one is
redone (every output is written under a temporary name and renamed when
complete, so nothing of it is mistaken for done); ``force`` redoes them all.

Workers are processes (``spawn``: each makes its own GL context, none is
inherited), or the workers of a Dask distributed cluster, which must see the
inputs and ``OUT`` at the same paths (shared storage).
"""

from __future__ import annotations

import contextlib
import csv
import glob
import io
import json
import os
import sys
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, fields
from multiprocessing import get_context
from pathlib import Path

from tqdm import tqdm

from glaam.errors import GlaamError
from glaam.io import heap
from glaam.io.atomic import atomic_write_text
from glaam.io.suffixes import IMAGE_SUFFIXES

#: File suffixes a folder's videos are recognised by (a file named on the command line is
#: taken whatever its suffix).
VIDEO_SUFFIXES = (".mp4", ".mpg", ".mpeg", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".wmv", ".flv")
SUMMARY_FIELDS = ("video", "out", "status", "frames", "found", "seconds", "message")
#: The status of a row an earlier run finished, before that run's status.
SKIPPED = "skipped: "


@dataclass
class BatchRow:
    """One input's line of ``summary.csv``."""

    video: str
    out: str
    status: str  # "complete", "skipped: complete", "interrupted", "input ended early ...", "failed"
    frames: int = 0  # frames tracked
    found: int = 0  # frames with a face
    seconds: float = 0.0  # the job's wall time (0 when skipped)
    message: str = ""  # the error of a failed job, or the warnings of a finished one

    @property
    def ok(self) -> bool:
        """Tracked to the end (now or by an earlier run); an input that ended early is not."""
        return self.status in ("complete", f"{SKIPPED}complete")


def _is_image_folder(path: Path) -> bool:
    return any(p.suffix.lower() in IMAGE_SUFFIXES for p in path.iterdir() if p.is_file())


def expand_inputs(inputs: Iterable[str | os.PathLike]) -> list[Path]:
    """Videos, image folders, folders of videos (and of image folders) and glob patterns, as one
    list of inputs in the order given (each folder's and pattern's sorted), without repeats.

    A name that is neither a file, a folder nor a pattern matching something raises
    :class:`GlaamError`.
    """
    out: list[Path] = []
    for given in inputs:
        text = os.fspath(given)
        path = Path(text)
        if path.is_file():
            found = [path]
        elif path.is_dir():
            if _is_image_folder(path):
                found = [path]
            else:
                entries = sorted(path.iterdir())
                found = [p for p in entries if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES]
                found += [p for p in entries if p.is_dir() and _is_image_folder(p)]
                if not found:
                    raise GlaamError(f"{path}: no videos ({', '.join(VIDEO_SUFFIXES)}) or image folders in it")
        elif glob.has_magic(text):
            found = [Path(p) for p in sorted(glob.glob(text, recursive=True))]
            if not found:
                raise GlaamError(f"no file matches {text}")
        else:
            raise GlaamError(f"input not found: {text}")
        out += [p for p in found if p not in out]
    return out


def output_names(videos: list[Path]) -> list[str]:
    """A distinct folder name per input: its stem, with parent folders prepended where stems repeat.

    >>> output_names([Path("a/x.mp4"), Path("b/x.mp4"), Path("b/y.mpg")])
    ['a_x', 'b_x', 'y']
    """
    depth = [1] * len(videos)

    def name(v: Path, d: int) -> str:
        parts = v.resolve().with_suffix("").parts if v.suffix else v.resolve().parts
        return "_".join(parts[-d:])

    while True:
        names = [name(v, d) for v, d in zip(videos, depth)]
        repeated = {n for n in names if names.count(n) > 1}
        if not repeated:
            return names
        grown = False
        for i, n in enumerate(names):
            if n in repeated and depth[i] < len(videos[i].resolve().parts):
                depth[i] += 1
                grown = True
        if not grown:
            return [f"{n}_{i}" for i, n in enumerate(names)]


def finished_run(out: Path) -> dict | None:
    """``timing.json`` of a run in ``out`` that tracked its whole input (``complete``, or ``input
    ended early``: a rerun would stop at the same frame), else None (none, interrupted, failed)."""
    try:
        timing = json.loads((out / "timing.json").read_text(encoding="utf-8"))
        status = str(timing["status"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return timing if status == "complete" or status.startswith("input ended early") else None


def track_job(video: str, out: str, options: dict) -> BatchRow:
    """Track one input into ``out`` (a worker's job); every failure becomes the row's status.

    ``options`` are :func:`glaam.pipeline.track.track`'s keyword arguments.
    """
    # imported by the job, in its worker: the batch's own process lists and schedules the inputs
    # only, and starts without OpenCV, NumPy and the tracker (a rerun of a batch done is that alone)
    from glaam.pipeline.track import track

    notes: list[str] = []
    t0 = time.perf_counter()
    try:
        result = track(video, out=out, keep_frames=False, progress=False, log=notes.append, **options)
    except GlaamError as exc:
        return BatchRow(video, out, "failed", seconds=time.perf_counter() - t0, message=str(exc))
    except Exception as exc:  # one bad input must not take the batch down
        return BatchRow(video, out, "failed", seconds=time.perf_counter() - t0,
                        message=f"{type(exc).__name__}: {exc}")
    status = result.status
    warnings = [n for n in notes if n.startswith("warning")]
    return BatchRow(video, out, status, result.n_frames, result.found, time.perf_counter() - t0,
                    " | ".join(warnings))


def summary_csv(rows: list[BatchRow]) -> str:
    """``summary.csv``'s text: :data:`SUMMARY_FIELDS`, one row per input."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(SUMMARY_FIELDS)
    for r in rows:
        writer.writerow([r.video, r.out, r.status, r.frames, r.found, f"{r.seconds:.3f}", r.message])
    return buf.getvalue()


#: The BLAS threads every worker runs with: one, as Dask's workers have; beside it
#: :func:`_worker_environment` sets glaam's own threads (``$GLAAM_THREADS``, :mod:`glaam.io.threads`:
#: the training's, and the labelling's and the tracker's decoding and landmark threads) as
#: :func:`worker_threads` shares ``--jobs`` out.  The files depend on neither: the training sums in
#: the sources' order on one BLAS thread however many threads warp its faces, so a job's files are
#: ``glaam track``'s whichever worker ran it.
WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def worker_threads(jobs: int, inputs: int) -> int:
    """glaam's threads in each local worker: ``jobs`` (the cores the batch may take) shared out
    among the workers that ``inputs`` to track keep busy, at least one.

    A batch of many inputs runs ``jobs`` workers of one thread each; one of fewer inputs than
    ``jobs`` gives each worker the spare cores for its decoding and landmark threads (``glaam
    track``'s own), and ``--jobs 1`` keeps to one core either way.

    >>> worker_threads(2, 14), worker_threads(2, 1), worker_threads(1, 1), worker_threads(8, 3)
    (1, 2, 1, 2)
    """
    return max(1, jobs // max(1, min(jobs, inputs)))


@contextlib.contextmanager
def _worker_environment(threads: int = 1):
    """:data:`WORKER_ENV` and ``threads`` as ``$GLAAM_THREADS`` in ``os.environ`` while workers are
    spawned (they inherit it)."""
    env = WORKER_ENV | {"GLAAM_THREADS": str(threads)}
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _local_executor(jobs: int):
    # glaam's own workers keep freed memory as the command does (a Dask cluster's workers are left as they are)
    return ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn"), initializer=heap.keep_freed_memory)


def run_batch(inputs, out, options: dict | None = None, jobs: int | None = None, dask: str | None = None,
              force: bool = False, progress: bool = True,
              on_row: Callable[[BatchRow], None] | None = None) -> list[BatchRow]:
    """Track every input of ``inputs`` (see :func:`expand_inputs`) into ``out/<name>/``.

    Parameters
    ----------
    inputs
        Videos, image folders, folders of videos, glob patterns.
    out
        The batch folder: one output folder per input, and ``summary.csv``
        (rewritten as each job ends, so an interrupted batch still has one).
    options
        Keyword arguments of :func:`glaam.pipeline.track.track` for every job.
    jobs
        Worker processes (default: the core count); with ``dask="local"``, the
        local cluster's workers.
    dask
        ``None`` for local processes, ``"local"`` for a Dask ``LocalCluster``
        on this machine, or a scheduler address (``tcp://host:8786``).
    force
        Redo inputs whose outputs are complete.
    on_row
        Called with each input's row as it is known.

    Returns
    -------
    list of BatchRow
        In the order of the inputs.
    """
    options = dict(options or {})
    jobs = jobs or os.cpu_count() or 1
    if jobs < 1:
        raise GlaamError("--jobs must be >= 1")
    videos = expand_inputs(inputs)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[BatchRow | None] = [None] * len(videos)
    pending = []
    for i, (video, name) in enumerate(zip(videos, output_names(videos))):
        target = out / name
        done = None if force else finished_run(target)
        if done is not None:
            rows[i] = BatchRow(str(video), str(target), SKIPPED + done["status"], int(done.get("frames") or 0),
                               int(done.get("successes") or 0))
            if on_row:
                on_row(rows[i])
        else:
            pending.append((i, str(video), str(target)))

    def finish(i: int, row: BatchRow) -> None:
        rows[i] = row
        atomic_write_text(out / "summary.csv", summary_csv([r for r in rows if r is not None]))
        if on_row:
            on_row(row)

    atomic_write_text(out / "summary.csv", summary_csv([r for r in rows if r is not None]))
    if pending:
        # videos as they end, their frames beside: a frame total would open every video first
        frames = 0
        with tqdm(total=len(pending), unit="video", desc="batch", file=sys.stderr,
                  disable=None if progress else True) as bar:
            for i, row in _run_jobs(pending, options, jobs, dask):
                frames += row.frames
                bar.update()
                bar.set_postfix(frames=frames)
                finish(i, row)
    return [r for r in rows if r is not None]


def _run_jobs(pending, options: dict, jobs: int, dask: str | None):
    """``(index, BatchRow)`` as each job of ``pending`` ``(index, video, out)`` ends."""
    if dask is None:
        with _worker_environment(worker_threads(jobs, len(pending))), \
                _local_executor(min(jobs, len(pending))) as pool:
            futures = {pool.submit(track_job, video, target, options): i for i, video, target in pending}
            for future in as_completed(futures):
                yield futures[future], _row_of(future, pending, futures[future])
        return
    try:
        from distributed import Client, LocalCluster, as_completed as dask_completed
    except ImportError:
        raise GlaamError("--dask needs dask's distributed scheduler: pip install 'glaam[cluster]'") from None
    cluster = None
    if dask == "local":  # its workers are this machine's processes, started with the local workers' environment
        with _worker_environment():
            cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=None)
    try:
        with Client(cluster if cluster is not None else dask) as client:
            futures = {client.submit(track_job, video, target, options, pure=False): i
                       for i, video, target in pending}
            for future in dask_completed(list(futures)):
                yield futures[future], _row_of(future, pending, futures[future])
    except OSError as exc:
        raise GlaamError(f"cannot reach the Dask scheduler {dask}: {exc}") from None
    finally:
        if cluster is not None:
            cluster.close()


def _row_of(future, pending, i: int) -> BatchRow:
    """The job's row, or a failed row when the worker itself died."""
    try:
        return future.result()
    except Exception as exc:  # the worker process died (killed, out of memory)
        _, video, target = next(p for p in pending if p[0] == i)
        return BatchRow(video, target, "failed", message=f"worker died: {type(exc).__name__}: {exc}")


def rows_from_csv(text: str) -> list[BatchRow]:
    """``summary.csv``'s rows back as :class:`BatchRow` (numbers parsed)."""
    types = {f.name: f.type for f in fields(BatchRow)}
    rows = []
    for rec in csv.DictReader(io.StringIO(text)):
        kw = {k: (int(v) if types[k] in ("int", int) else float(v) if types[k] in ("float", float) else v)
              for k, v in rec.items()}
        rows.append(BatchRow(**kw))
    return rows

