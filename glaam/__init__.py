"""glaam: a real-time facial feature tracker built on the CANDIDE-3 active model.

The Python API in one call: ``glaam.track(video, model=None, out=None, ...)``
(:func:`glaam.pipeline.track.track`) returns a
:class:`~glaam.tracking.video.TrackResult`; ``glaam.load_model(path)`` reads
an active model file.
"""

from glaam._version import __version__
from glaam.errors import GlaamError

__all__ = ["GlaamError", "__version__", "load_model", "track"]


def __getattr__(name: str):
    # The API pulls in the whole stack (NumPy, OpenCV, moderngl: about 0.7 s);
    # importing it on first use keeps `glaam --help` and `import glaam.errors` at 0.1 s.
    if name == "track":
        from glaam.pipeline.track import track

        return track
    if name == "load_model":
        from glaam.activemodel import load_active_model

        return load_active_model
    raise AttributeError(f"module 'glaam' has no attribute {name!r}")
