"""Face detection: the face finder (dlib's HOG detector or Haar cascades) and the skin-colour stage."""

from glaam.detect.face import FaceDetection, detect_face, initial_params
from glaam.detect.finder import FaceBox, FaceFinder, default_finder

__all__ = ["FaceBox", "FaceDetection", "FaceFinder", "default_finder", "detect_face", "initial_params"]
