"""Detectors as the tracker uses them: a frame in, starting parameter vectors out.

Convention: ``detector(frame_bgr) -> list`` of ``(6 + k,)`` parameter vectors in
frame pixels (:mod:`glaam.candide.pose`), best first; ``[]`` when there is no
face.  Frames are OpenCV BGR ``uint8``.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from glaam.candide.model import CandideModel
from glaam.detect.face import CALIBRATION, FaceDetection, detect_face, initial_params
from glaam.detect.finder import VIEW_FRONT, VIEW_LEFT, VIEW_RIGHT, FaceBox, FaceFinder, default_finder

#: ``detector(frame_bgr) -> list of starting parameter vectors (frame pixels)``.
Detector = Callable[[np.ndarray], list]


#: The starting yaw (radians) over a box of each :attr:`~glaam.detect.finder.FaceBox.view`: the
#: faces dlib's turned sub-detectors find on the shared clips are tracked at a median yaw of
#: -0.30 (left) and +0.38 (right), nine in ten beyond 0.18 and 0.32 (the frontal ones' within
#: -0.17 and 0.13: ``benchmarks/detector_views.py``), where a frontal start lies outside the
#: reach of an update matrix learnt within +-0.1
VIEW_YAW = {VIEW_FRONT: 0.0, VIEW_LEFT: -0.35, VIEW_RIGHT: 0.35}


def box_start(model: CandideModel, box: FaceBox) -> np.ndarray:
    """A frontal, upright starting pose ``(6 + k,)`` over a :class:`~glaam.detect.finder.FaceBox`.

    Convention: ``box`` in frame pixels; the result in the same pixels
    (:data:`glaam.detect.face.CALIBRATION` of the box's detector).
    """
    return initial_params(model, FaceDetection(box.center, (box.w, box.h), 0.0, 1.0, box.method))


def view_starts(model: CandideModel, box: FaceBox) -> list[np.ndarray]:
    """The starts beside :func:`box_start` that the detector's view of the face calls for: over a
    box of a face it saw turned, the frontal start turned by :data:`VIEW_YAW`; none over a
    frontal one.  (The frontal start stays: from it the search may still reach a turned face.)

    Convention: ``box`` in frame pixels; each start ``(6 + k,)`` in the same pixels, as
    :func:`box_start`'s.
    """
    yaw = VIEW_YAW.get(box.view, 0.0)
    if yaw == 0.0:
        return []
    p = box_start(model, box)
    p[1] = yaw
    return [p]


def params_box(p: np.ndarray, method: str) -> FaceBox:
    """The box ``method``'s detector would give the face at ``p`` (the inverse of :func:`box_start`).

    Convention: ``p`` ``(6 + k,)`` in frame pixels; the box in the same
    pixels, upright (roll is left out: under 30 degrees it moves the box's
    centre by less than a tenth of its width).
    """
    c = CALIBRATION[method]
    w = float(p[5]) / c["k"]
    return FaceBox(float(p[3]) - w / 2, float(p[4]) + c["dy"] * float(p[5]) - w / 2, w, w, method)


def default_detector(model: CandideModel) -> Detector:
    """Starting points over the faces :func:`glaam.detect.finder.default_finder` finds."""
    return finder_detector(model, default_finder())


def finder_detector(model: CandideModel, finder: FaceFinder) -> Detector:
    """Starting points over every face ``finder`` finds, most prominent first."""
    def detect(frame_bgr: np.ndarray) -> list:
        return [box_start(model, b) for b in finder.find(frame_bgr)]

    return detect


def colour_first_detector(model: CandideModel, finder: FaceFinder | None = None) -> Detector:
    """The colour detector's start (:func:`colour_detector`, with the skin blob's roll) when it has
    one, else starts over the faces ``finder`` finds (default :func:`~glaam.detect.finder.default_finder`)."""
    colour = colour_detector(model)
    faces = finder_detector(model, finder or default_finder())

    def detect(frame_bgr: np.ndarray) -> list:
        return colour(frame_bgr) or faces(frame_bgr)

    return detect


def colour_detector(model: CandideModel) -> Detector:
    """Starting points from :func:`glaam.detect.detect_face` (colour, then Haar): one region, no face check."""
    def detect(frame_bgr: np.ndarray) -> list:
        found = detect_face(frame_bgr)
        return [] if found is None else [initial_params(model, found)]

    return detect


def haar_detector(model: CandideModel) -> Detector:
    """The largest face of OpenCV's frontal-face Haar cascade as a frontal pose.

    Box ``(x, y, w, h)`` -> ``tx = x + w/2``, ``ty = y + 0.42 h``, ``scale =
    w / 1.3``; no face (or no cascade in this OpenCV build) gives ``[]``.
    """
    cascade = None
    if hasattr(cv2, "CascadeClassifier") and hasattr(cv2, "data"):
        cascade = cv2.CascadeClassifier(cv2.data.haarcascades + "haarcascade_frontalface_default.xml")
        if cascade.empty():
            cascade = None
    n = 6 + len(model.action_unit_keys)

    def detect(frame_bgr: np.ndarray) -> list:
        if cascade is None:
            return []
        gray = frame_bgr if frame_bgr.ndim == 2 else cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2GRAY)
        faces = cascade.detectMultiScale(gray, 1.1, 4, minSize=(40, 40))
        if len(faces) == 0:
            return []
        x, y, w, h = max(faces, key=lambda b: b[2] * b[3])
        p = np.zeros(n)
        p[3], p[4], p[5] = x + w / 2, y + 0.42 * h, w / 1.3
        return [p]

    return detect


def truth_start_detector(p0, fallback=None):
    """A detector whose first call returns ``[p0]`` (the truth of frame 0) and whose
    later calls (re-initialisation after a loss) go to ``fallback`` (or find nothing)."""
    state = {"first": True}
    p0 = np.array(p0, float)

    def detect(frame_bgr):
        if state["first"]:
            state["first"] = False
            return [p0.copy()]
        return fallback(frame_bgr) if fallback is not None else []

    return detect
