"""One headless OpenGL context per process, through moderngl.

Why one cached context: every GL object (textures, programs, framebuffers)
belongs to the context that made it, and making a context costs tens of
milliseconds, so the renderer, the trainer and the tests all share it.

Backends, tried in this order (``$GLAAM_GL_BACKEND=egl|osmesa`` forces one):

``egl``
    ``moderngl.create_standalone_context(backend="egl")``: a surfaceless EGL
    context; on a machine without a GPU Mesa gives llvmpipe, GL 4.5 core.
    Debian packages: libegl1 libegl-mesa0 libgl1-mesa-dri.
``osmesa``
    Mesa's off-screen library, for machines with no working EGL. glcontext
    3.1 has no OSMesa backend, so this module creates the context itself via
    ctypes (``OSMesaCreateContextAttribs`` asking for a 3.3 core profile, or
    ``OSMesaCreateContextExt`` on an old libOSMesa), makes it current on a
    small RGBA buffer it keeps alive, and hands moderngl a loader object:
    ``moderngl.init_context(loader)`` accepts any object with
    ``load_opengl_function(name) -> int`` (here ``OSMesaGetProcAddress``),
    ``release()`` and ``__enter__``/``__exit__`` (the same shape as
    ``glcontext.empty.GLContext`` and ``_moderngl.DefaultLoader``). Verified
    with Mesa 22.3 (Debian 12): llvmpipe, GL 4.5 core, compute shaders.
    Debian package: libosmesa6. OSMesa contexts are current on the thread
    that made them; ``with ctx:`` makes it current on another thread.

``LP_NUM_THREADS=0`` is set (unless the user set it) before either context
exists: llvmpipe then renders on the calling thread, which for our tiny
40x42 draws is about 4x faster and far less jittery than its thread pool.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import threading

import moderngl

from glaam.errors import BackendUnavailableError

ENV_BACKEND = "GLAAM_GL_BACKEND"
BACKENDS = ("egl", "osmesa")
REQUIRE = 330
PACKAGES = {"egl": "libegl1 libegl-mesa0 libgl1-mesa-dri", "osmesa": "libosmesa6"}

_lock = threading.Lock()
_context: moderngl.Context | None = None
_backend_of: dict[int, str] = {}  # id(ctx) -> backend name, for describe_context
_keep_alive: list = []  # OSMesa loaders (their buffer must outlive the context)
_loader_of: dict[int, "OSMesaLoader"] = {}  # id(ctx) -> its OSMesa loader
_egl_get_proc_address = None

# OSMesa constants (GL/osmesa.h)
_GL_RGBA = 0x1908
_GL_UNSIGNED_BYTE = 0x1401
_OSMESA_FORMAT = 0x22
_OSMESA_DEPTH_BITS = 0x30
_OSMESA_STENCIL_BITS = 0x31
_OSMESA_PROFILE = 0x33
_OSMESA_CORE_PROFILE = 0x34
_OSMESA_COMPAT_PROFILE = 0x35
_OSMESA_MAJOR = 0x36
_OSMESA_MINOR = 0x37


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class OSMesaLoader:
    """An OSMesa context made current on its own RGBA buffer.

    The object moderngl's ``init_context`` asks for: it resolves GL entry
    points with ``OSMesaGetProcAddress``; ``__enter__`` makes the context
    current (for use from another thread), ``release`` destroys it.
    """

    def __init__(self, width: int = 16, height: int = 16):
        lib = None
        errors = []
        for name in ("libOSMesa.so.8", ctypes.util.find_library("OSMesa")):
            if not name:
                continue
            try:
                lib = ctypes.CDLL(name)
                break
            except OSError as exc:
                errors.append(str(exc))
        if lib is None:
            raise OSError("cannot load libOSMesa: " + "; ".join(errors or ["not found"]))
        self._lib = lib
        lib.OSMesaMakeCurrent.restype = ctypes.c_ubyte
        lib.OSMesaMakeCurrent.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_uint,
                                          ctypes.c_int, ctypes.c_int]
        lib.OSMesaGetProcAddress.restype = ctypes.c_void_p
        lib.OSMesaGetProcAddress.argtypes = [ctypes.c_char_p]
        lib.OSMesaDestroyContext.argtypes = [ctypes.c_void_p]
        self._ctx = self._create(lib)
        if not self._ctx:
            raise OSError("OSMesa could not create a GL 3.3 context")
        self._size = (width, height)
        self._buffer = ctypes.create_string_buffer(width * height * 4)
        self.__enter__()

    @staticmethod
    def _create(lib):
        """Core 3.3 first (Mesa gives its highest core version), then compat."""
        if hasattr(lib, "OSMesaCreateContextAttribs"):
            lib.OSMesaCreateContextAttribs.restype = ctypes.c_void_p
            lib.OSMesaCreateContextAttribs.argtypes = [ctypes.POINTER(ctypes.c_int), ctypes.c_void_p]
            for profile in (_OSMESA_CORE_PROFILE, _OSMESA_COMPAT_PROFILE):
                attrs = [_OSMESA_FORMAT, _GL_RGBA, _OSMESA_DEPTH_BITS, 24, _OSMESA_STENCIL_BITS, 8,
                         _OSMESA_PROFILE, profile, _OSMESA_MAJOR, 3, _OSMESA_MINOR, 3, 0]
                ctx = lib.OSMesaCreateContextAttribs((ctypes.c_int * len(attrs))(*attrs), None)
                if ctx:
                    return ctx
        lib.OSMesaCreateContextExt.restype = ctypes.c_void_p
        lib.OSMesaCreateContextExt.argtypes = [ctypes.c_uint, ctypes.c_int, ctypes.c_int,
                                               ctypes.c_int, ctypes.c_void_p]
        return lib.OSMesaCreateContextExt(_GL_RGBA, 24, 8, 0, None)

    def load_opengl_function(self, name: str) -> int:
        return self._lib.OSMesaGetProcAddress(name.encode()) or 0

    def __enter__(self):
        if not self._lib.OSMesaMakeCurrent(self._ctx, self._buffer, _GL_UNSIGNED_BYTE, *self._size):
            raise OSError("OSMesaMakeCurrent failed")

    def __exit__(self, *args):
        pass

    def release(self):
        if self._ctx:
            self._lib.OSMesaDestroyContext(self._ctx)
            self._ctx = None


def _create_egl() -> moderngl.Context:
    return moderngl.create_standalone_context(backend="egl", require=REQUIRE)


def _create_osmesa() -> moderngl.Context:
    loader = OSMesaLoader()
    try:
        moderngl.init_context(loader)  # stores the context as moderngl's default
        ctx = moderngl.get_context()
        if ctx.version_code < REQUIRE:
            raise RuntimeError(f"OSMesa gives GL {ctx.version_code}, need {REQUIRE}")
    except BaseException:
        loader.release()
        raise
    _keep_alive.append(loader)
    _loader_of[id(ctx)] = loader
    return ctx


def create_context(backend: str | None = None) -> moderngl.Context:
    """A new standalone context (uncached; most code wants :func:`get_context`).

    ``backend`` is 'egl', 'osmesa', or None for ``$GLAAM_GL_BACKEND`` or else
    EGL then OSMesa. Raises :class:`BackendUnavailableError` with one line
    naming the Debian packages to install and why each backend failed.
    """
    os.environ.setdefault("LP_NUM_THREADS", "0")
    backend = backend or os.environ.get(ENV_BACKEND) or None
    if backend is not None and backend not in BACKENDS:
        raise BackendUnavailableError(
            f"unknown GL backend {backend!r} (from ${ENV_BACKEND} or the caller); "
            f"choose one of {', '.join(BACKENDS)}")
    reasons = []
    for name in [backend] if backend else BACKENDS:
        try:
            ctx = _create_egl() if name == "egl" else _create_osmesa()
        except Exception as exc:  # glcontext/ctypes raise assorted types
            reasons.append(f"{name}: {_one_line(exc)}")
            continue
        _backend_of[id(ctx)] = name
        return ctx
    packages = PACKAGES[backend] if backend else f"{PACKAGES['egl']} (or {PACKAGES['osmesa']})"
    raise BackendUnavailableError(
        f"no headless OpenGL {REQUIRE // 100}.{REQUIRE % 100 // 10} context; install the Debian "
        f"packages {packages}; reason: " + "; ".join(reasons))


def get_context() -> moderngl.Context:
    """The process's one shared context, created on first use (thread-safe)."""
    global _context
    with _lock:
        if _context is None:
            _context = create_context()
        return _context


def describe_context(ctx: moderngl.Context) -> dict:
    """Renderer, version, vendor and backend ('egl', 'osmesa' or 'unknown')."""
    info = ctx.info
    return {
        "GL_RENDERER": info["GL_RENDERER"],
        "GL_VERSION": info["GL_VERSION"],
        "GL_VENDOR": info["GL_VENDOR"],
        "version_code": ctx.version_code,
        "backend": _backend_of.get(id(ctx), "unknown"),
    }


def proc_address(ctx: moderngl.Context, name: str) -> int:
    """The address of GL function ``name`` for ``ctx``, from the library that made it
    (``OSMesaGetProcAddress``, else ``eglGetProcAddress``); ``OSError`` where it has none."""
    global _egl_get_proc_address
    loader = _loader_of.get(id(ctx))
    if loader is not None:
        address = loader.load_opengl_function(name)
    else:
        if _egl_get_proc_address is None:
            lib = ctypes.CDLL("libEGL.so.1")
            lib.eglGetProcAddress.restype = ctypes.c_void_p
            lib.eglGetProcAddress.argtypes = [ctypes.c_char_p]
            _egl_get_proc_address = lib.eglGetProcAddress
        address = _egl_get_proc_address(name.encode())
    if not address:
        raise OSError(f"the GL library has no {name}")
    return int(address)


def is_software_renderer(ctx: moderngl.Context) -> bool:
    """True on Mesa's CPU rasterisers, where timings and trade-offs differ."""
    renderer = ctx.info["GL_RENDERER"].lower()
    return any(word in renderer for word in ("llvmpipe", "softpipe", "swrast"))
