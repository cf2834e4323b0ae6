"""The shared clips as a benchmark: finding them, tracking each with ``glaam track``, the
results table and the acceptance criteria that ``glaam eval --clips`` prints.

A clip's name is its reference's: ``<stem>`` for a video at the top of the
data folder, ``<folder>_<stem>`` one folder down (``grid_bbaf2n``); its
reference keypoints are ``<data>/reference/<name>.csv``.
"""

from __future__ import annotations

import math
import shlex
import subprocess
import sys
import time
from pathlib import Path

from glaam.errors import GlaamError
from glaam.eval.reference import PROXIES
from glaam.io.paths import shared_dir

DEFAULT_DATA = shared_dir() / "data" / "video"
VIDEO_SUFFIXES = (".mp4", ".mpg", ".avi", ".mov", ".mkv")
#: (summary key, bound, "max" | "min", which clips) -- the issue's acceptance criteria.
CRITERIA = (("median_error", 0.05, "max", "all"), ("frac_above_0.10", 0.02, "max", "all"),
            ("lip_r", 0.85, "min", "grid"))


def discover_clips(data: Path) -> list[tuple[str, Path, Path]]:
    """``(name, video, reference csv)`` for each clip in ``data`` (top level and one folder down)."""
    if not data.is_dir():
        raise GlaamError(f"video data folder not found: {data} (pass --data DIR)")
    videos = sorted(v for v in data.iterdir() if v.suffix.lower() in VIDEO_SUFFIXES)
    videos += sorted(v for d in sorted(data.iterdir()) if d.is_dir() and d.name != "reference"
                     for v in d.iterdir() if v.suffix.lower() in VIDEO_SUFFIXES)
    clips = []
    for v in videos:
        name = v.stem if v.parent == data else f"{v.parent.name}_{v.stem}"
        clips.append((name, v, data / "reference" / f"{name}.csv"))
    if not clips:
        raise GlaamError(f"no video clips ({', '.join(VIDEO_SUFFIXES)}) in {data}")
    return clips


def track_clip(video: Path, out: Path, model: str | None, extra: str) -> tuple[int, float]:
    """Run ``glaam track`` in a subprocess (its output goes to stderr); ``(exit status, seconds)``."""
    cmd = [sys.executable, "-m", "glaam", "track", str(video), "--out", str(out)]
    if model:
        cmd += ["--model", str(model)]
    cmd += shlex.split(extra)
    print("$ " + shlex.join(cmd), file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    status = subprocess.run(cmd, stdout=sys.stderr.fileno() if _has_fileno(sys.stderr) else None).returncode
    return status, time.perf_counter() - t0


def _has_fileno(stream) -> bool:
    try:
        stream.fileno()
        return True
    except (AttributeError, OSError, ValueError):
        return False


def _fmt(value, kind: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    return {"int": f"{int(value)}", "err": f"{value:.4f}", "pct": f"{100 * value:.1f}%",
            "r": f"{value:.3f}"}[kind]


def table(rows: list[tuple[str, dict]], errors: dict[str, str]) -> str:
    """The markdown results table: one row per clip, pooled rows (their r the
    mean of the clips' r), then the clips that could not be evaluated.  The
    r columns after lip r are the action-unit proxies
    (:data:`glaam.eval.reference.PROXIES`)."""

    lines = ["| clip | frames | failed | median | p90 | >0.10 | lip r | brow r | width r | corner r | upper lip r |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, s in rows:
        lip = _fmt(s["lip_r"], "r")
        if "lip_r_min" in s and lip != "—":
            lip = f"mean {lip}"
        proxies = " | ".join(_fmt(s.get(f"{k}_r"), "r") for k in PROXIES)
        lines.append(f"| {name} | {_fmt(s['frames'], 'int')} | {_fmt(s['failed'], 'int')} | "
                     f"{_fmt(s['median_error'], 'err')} | {_fmt(s['p90'], 'err')} | "
                     f"{_fmt(s['frac_above_0.10'], 'pct')} | {lip} | {proxies} |")
    for name, msg in errors.items():
        msg = " ".join(msg.replace("|", "/").split())
        lines.append(f"| {name}: {msg} |" + " — |" * 10)
    return "\n".join(lines)


def acceptance(per_clip: dict[str, dict], pooled: dict[str, dict], errors: dict[str, str],
               grid: set[str]) -> list[dict]:
    """Each criterion read per clip (the worst clip decides; a clip that could not be
    evaluated fails it), with the pooled value for information.  ``passed`` is None
    where no clip is concerned (no GRID clip for lip r)."""
    out = []
    for key, bound, sense, which in CRITERIA:
        concerned = lambda n: which == "all" or n in grid  # noqa: E731
        vals = {n: s[key] for n, s in per_clip.items() if concerned(n)}
        meets = (lambda v: v <= bound) if sense == "max" else (lambda v: v >= bound)
        bad = [n for n, v in vals.items() if not (math.isfinite(v) and meets(v))]
        bad += [n for n in errors if concerned(n)]
        finite = {n: v for n, v in vals.items() if math.isfinite(v)}
        worst = (max if sense == "max" else min)(finite, key=finite.get) if finite else None
        if which == "grid":  # the mean of the GRID clips' r
            pool = sum(finite.values()) / len(finite) if finite else None
        else:  # all frames of all clips together
            pool = pooled["all"][key] if "all" in pooled else (next(iter(vals.values())) if vals else None)
        out.append({"criterion": f"{key} {'<=' if sense == 'max' else '>='} {bound}", "clips": which,
                    "passed": (not bad) if (vals or bad) else None, "failing_clips": bad,
                    "worst_clip": worst, "worst": finite.get(worst) if worst else None, "pooled": pool})
    return out


def acceptance_text(acc: list[dict]) -> str:
    lines = []
    for a in acc:
        kind = "pct" if "frac" in a["criterion"] else ("r" if "lip" in a["criterion"] else "err")
        scope = "every GRID clip" if a["clips"] == "grid" else "every clip"
        pooled = f"; pooled {'mean ' if kind == 'r' else ''}{_fmt(a['pooled'], kind)}"
        failing = f"; failing: {', '.join(a['failing_clips'])}" if a["failing_clips"] else ""
        verdict = {True: "PASS", False: "FAIL", None: "n/a"}[a["passed"]]
        lines.append(f"- {a['criterion']} on {scope}: {verdict} (worst "
                     f"{a['worst_clip'] or '—'} {_fmt(a['worst'], kind)}{pooled}{failing})")
    return "\n".join(lines)


def json_safe(value):
    """JSON-safe: NaN / inf -> None, numpy scalars -> Python."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if hasattr(value, "item"):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
