"""What a benchmark report says about the machine it ran on."""

from __future__ import annotations

import os
import platform

from glaam.gl.context import describe_context, get_context


def machine_description() -> dict:
    """CPU model, core count and (if a context can be made) the GL renderer."""

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    info = {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "LP_NUM_THREADS": os.environ.get("LP_NUM_THREADS")}
    try:
        gl = describe_context(get_context())
        info["gl_renderer"] = gl.get("GL_RENDERER")
        info["gl_version"] = gl.get("GL_VERSION")
    except Exception as exc:  # a benchmark reports what it cannot run, it does not fail
        info["gl_renderer"] = f"unavailable ({exc})"
    return info
