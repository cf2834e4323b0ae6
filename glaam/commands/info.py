"""``glaam info``: what glaam will run with on this machine.

The first thing to run on a new machine or in a bug report: library
versions, which CANDIDE-3 file would be used, and which GL renderer (or why
there is none). Missing pieces are reported, not fatal; only an explicit
``--candide`` that does not exist or does not parse is an error.
"""

from __future__ import annotations

import os
import platform
import sys

from glaam.errors import GlaamError


def add_parser(subparsers):
    p = subparsers.add_parser("info", help="show versions, the CANDIDE-3 file and the GL renderer")
    p.add_argument("--candide", metavar="PATH", help="CANDIDE-3 model file to check (must exist and parse)")
    p.set_defaults(func=run)


def _version(module_name: str) -> str:
    try:
        module = __import__(module_name)
    except Exception as exc:  # report, don't fail: this command diagnoses installs
        return f"not importable ({type(exc).__name__}: {exc})"
    return getattr(module, "__version__", "unknown")


def run(args) -> int:
    from glaam._version import __version__
    from glaam.candide.locate import find_model_file

    if args.candide:
        from glaam.candide.locate import load_default_model

        model = find_model_file(args.candide)  # ModelNotFoundError: exit 2, before any output
        parsed = load_default_model(model)  # WfmFormatError (file:line): exit 2 likewise
        model = f"{model} ({parsed.n_vertices} vertices, {len(parsed.wireframe.faces)} faces)"
    else:
        try:
            model = find_model_file()
        except GlaamError as exc:
            model = f"not found: {exc}"

    print(f"glaam      {__version__}")
    print(f"python     {platform.python_version()} ({sys.executable})")
    for name in ("numpy", "cv2", "moderngl", "glcontext"):
        label = "opencv" if name == "cv2" else name
        print(f"{label:<10} {_version(name)}")
    print(f"candide    {model}")

    try:
        from glaam.gl import describe_context, get_context, is_software_renderer

        ctx = get_context()
        d = describe_context(ctx)
        kind = "software" if is_software_renderer(ctx) else "hardware"
        print(f"gl         {d['GL_RENDERER']} | {d['GL_VERSION']} | {d['GL_VENDOR']} "
              f"(backend {d['backend']}, {kind})")
    except GlaamError as exc:
        print(f"gl         unavailable: {exc}")
    print(f"LP_NUM_THREADS={os.environ.get('LP_NUM_THREADS', '(unset)')}")
    return 0
