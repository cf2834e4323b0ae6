"""Training an active model: textures, eigentextures, and U by perturbation."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from glaam.activemodel import ActiveModel
from glaam.candide.model import CandideModel
from glaam.candide.pose import POSE_KEYS
from glaam.candide.projector import Projector
from glaam.errors import GlaamError
from glaam.io.threads import thread_budget
from glaam.numerics import median
from glaam.texture.model import TextureModel
from glaam.training.faces import FaceSource, TrainingFace, mirror_face
from glaam.training.perturbation import (
    GradientAccumulator,
    PerturbationProtocol,
    face_slopes,
    face_vertices,
    perturbed_params,
    update_matrix,
)
from glaam.warp.base import WarpBackend
from glaam.warp.cpu import CpuWarp
from glaam.warp.window import working_window

#: A face whose unperturbed warp sees less of the image than this is left out.
MIN_VALID_FRACTION = 0.9


@dataclass
class TrainingReport:
    faces_used: int = 0
    faces_skipped: list[tuple[str, str]] = field(default_factory=list)
    seconds: float = 0.0

    def to_json(self, model: ActiveModel) -> dict:
        return {
            "faces_used": self.faces_used,
            "faces_skipped": len(self.faces_skipped),
            "components": model.texture.n_components,
            "variance_kept": round(model.texture.variance_kept, 6),
            "seconds": round(self.seconds, 3),
        }


def training_views(model: CandideModel, face: TrainingFace, mirror: bool) -> list[TrainingFace]:
    return [face, mirror_face(model, face)] if mirror else [face]


class SamplePoints:
    """The layout's sample points of each person (:class:`~glaam.candide.projector.Projector`,
    what the tracker's search projects), shared between threads: the last :attr:`KEPT` shapes'
    are kept (a person model's faces share one shape; a generic model's each have their own,
    and a projector holds 0.3 MB)."""

    KEPT = 4

    def __init__(self, model: CandideModel, layout):
        self.model, self.layout = model, layout
        self._made: dict[bytes, Projector] = {}
        self._lock = threading.Lock()

    def __call__(self, shape_levels: np.ndarray) -> Projector:
        key = np.asarray(shape_levels, np.float64).tobytes()
        with self._lock:
            projector = self._made.get(key)
        if projector is None:
            projector = Projector(self.model, shape_levels, dtype=np.float32, weights=self.layout.barycentric_matrix)
            with self._lock:
                self._made[key] = projector
                while len(self._made) > self.KEPT:
                    del self._made[next(iter(self._made))]  # the oldest
        return projector


def warp_face(model: CandideModel, backend: WarpBackend, face: TrainingFace, rows_fn,
              points: SamplePoints | None = None):
    """Warp ``face`` at the parameter rows ``rows_fn(p_window)`` inside its working window.

    A backend that samples batches at positions (:attr:`~glaam.warp.base.WarpBackend.samples_batches`)
    gets them straight from the rows (``points``, else made here: the search's formula,
    :meth:`~glaam.candide.projector.Projector.rows_many`); another warps the projected vertices.
    """
    win = working_window(face.image, face.params)
    rows = rows_fn(win.to_window(face.params))
    backend.set_frame(win.image)
    if backend.samples_batches:
        points = points or SamplePoints(model, backend.layout)
        return backend.sample_many(points(face.shape_levels).rows_many(rows))
    return backend.warp_many(face_vertices(model, rows, face.shape_levels))


def training_threads(backend: WarpBackend) -> int:
    """Threads that warp training faces at once: on the CPU backend ``$GLAAM_THREADS``, else the
    cores this process may use (at most 4: NumPy's and OpenCV's calls release the GIL for most
    of a face's work); one on GL (a context is current on one thread)."""
    if backend.name != "cpu":
        return 1
    wanted = thread_budget()
    if wanted is not None:
        return wanted
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(4, cores))


class _ThreadBackends:
    """``backend`` for the thread that made it, a CPU backend of the same layout for each other one."""

    def __init__(self, backend: WarpBackend):
        self._backend, self._owner = backend, threading.get_ident()
        self._local, self._made = threading.local(), []
        self._lock = threading.Lock()

    def get(self) -> WarpBackend:
        if threading.get_ident() == self._owner:
            return self._backend
        mine = getattr(self._local, "backend", None)
        if mine is None:
            mine = self._local.backend = CpuWarp(self._backend.layout)
            with self._lock:
                self._made.append(mine)
        return mine

    def close(self) -> None:
        for b in self._made:
            b.close()


def train_active_model(
    model: CandideModel,
    sources: Iterable[FaceSource],
    mode: str,
    backend: WarpBackend,
    components: int | float = 0.95,
    protocol: PerturbationProtocol | None = None,
    mirror: bool | None = None,
    progress: Callable[[], None] | None = None,
    on_skip: Callable[[str, str], None] | None = None,
    ridge: float = 0.0,
    record_range: bool = False,
) -> tuple[ActiveModel, TrainingReport]:
    """Train on every face of ``sources`` (and its mirror image).

    ``mirror``: add each face mirrored; ``None`` (auto) mirrors faces of many
    people (landmarks, adaptations) but not a synthetic sequence: one
    person's face is rarely symmetric, and its mirror image is a second
    person the texture model would have to span.

    ``record_range``: a person model (no face mirrored) records its labels'
    action-unit range (:func:`label_range`), within which the tracker keeps
    its fits (:func:`glaam.tracking.tracker.action_unit_bounds`): for labels
    that are the truth or a landmark teacher's, not for a model trained on its
    own fits (the self-bootstrap's rounds), whose labels are what it should
    outgrow.

    Faces that fail to load, or that lie mostly outside their image, are
    skipped, passed to ``on_skip(name, reason)`` and listed in the report;
    fewer than two usable faces is an error.
    """
    protocol = protocol or PerturbationProtocol()
    names = tuple(POSE_KEYS) + tuple(model.action_unit_keys)
    acc = GradientAccumulator(len(names), protocol)
    report = TrainingReport()
    shape_sum = np.zeros(model.n_shape_units)
    mirrored = 0  # faces added mirrored: photos of many people
    labels = []  # the faces' parameters, for record_range
    t0 = time.perf_counter()

    def skip(name: str, reason: str) -> None:
        report.faces_skipped.append((name, reason))
        if on_skip:
            on_skip(name, reason)

    backends = _ThreadBackends(backend)
    points = SamplePoints(model, backend.layout)

    def work(src: FaceSource):
        """One source's faces (loaded, mirrored, warped, their slopes): thread-safe."""
        try:
            face = src.load(mode)
        except GlaamError as exc:
            return None, str(exc)
        flip = src.kind != "synthetic" if mirror is None else mirror
        done = []
        for view in training_views(model, face, flip):
            tex, valid = warp_face(model, backends.get(), view, lambda p: perturbed_params(p, protocol), points)
            slopes = face_slopes(tex, valid, protocol, len(names)) if valid[0].mean() >= MIN_VALID_FRACTION \
                else None
            done.append((view, slopes))
        return flip, done

    sources = list(sources)
    threads = training_threads(backend)
    pool = ThreadPoolExecutor(threads, thread_name_prefix="glaam-train") if threads > 1 else None
    try:
        # the faces' BLAS calls on one BLAS thread, however many threads warp them: BLAS's own
        # threads on top of the training's would oversubscribe the cores (Projector.rows_many:
        # 0.6 ms a face alone, 3-4 ms in each of two threads with OpenBLAS's two, 1 ms with one),
        # and one BLAS thread gives the same bits with any number of training threads; summed in
        # the sources' order whichever thread warped them: the model is the same
        with threadpool_limits(1, user_api="blas"):
            for src, (flip, done) in zip(sources, pool.map(work, sources) if pool else map(work, sources)):
                if flip is None:
                    skip(src.name, done)
                else:
                    mirrored += flip
                    for view, slopes in done:
                        if slopes is None:
                            skip(view.name, "face mostly outside the image")
                            continue
                        acc.add_slopes(view.name, slopes)
                        shape_sum += view.shape_levels
                        labels.append(view.params)
                if progress:
                    progress()
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)  # an error or Ctrl-C: the faces not begun are dropped
        backends.close()
    if acc.n_faces < 2:
        raise GlaamError(f"only {acc.n_faces} usable training faces; need at least 2")
    stacked = np.stack(acc.textures)
    texture = TextureModel.fit(stacked, mode, components)
    G = texture.project_out(acc.texture_gradient().T).T  # (D, P)
    # errors of the training faces at their own adaptation: the scale the
    # tracker's failure threshold is set against
    r = texture.project_out(stacked - texture.mean)
    train_errors = (r * r).mean(axis=1)
    report.faces_used = acc.n_faces
    report.seconds = time.perf_counter() - t0
    active = ActiveModel(
        texture=texture,
        update=update_matrix(G, ridge).astype(np.float32),
        gradient=G.astype(np.float32),
        param_names=names,
        action_units=tuple(model.action_unit_keys),
        shape_levels=shape_sum / acc.n_faces,
        layout_size=(backend.layout.width, backend.layout.height),
        protocol=protocol,
    )
    active.training = report.to_json(active) | {
        "backend": backend.name,
        "mirrored": "auto" if mirror is None else mirror,
        "person": not mirrored,  # one person's faces (see ActiveModel.is_person_model)
        "ridge": ridge,
        "error_median": float(median(train_errors)),
        "error_p90": float(np.percentile(train_errors, 90)),
    }
    if record_range and not mirrored:
        active.training |= label_range(np.array(labels))
    return active, report


def label_range(params: np.ndarray) -> dict:
    """A person model's record of its training labels' range: ``{"action_unit_range": [low, high]}``,
    each action unit's least and greatest level (JSON-ready lists, 4 decimals).

    Convention: ``params`` ``(n, 6 + k)`` the labels' parameters; ``low``, ``high`` ``(k,)``.

    >>> label_range(np.array([[0.0] * 6 + [0.1, -1.0], [0.0] * 6 + [0.9, 0.5]]))
    {'action_unit_range': [[0.1, -1.0], [0.9, 0.5]]}
    """
    aus = np.asarray(params, float)[:, 6:]
    return {"action_unit_range": [aus.min(axis=0).round(4).tolist(), aus.max(axis=0).round(4).tolist()]}
