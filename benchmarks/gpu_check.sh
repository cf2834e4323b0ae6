#!/usr/bin/env bash
# The GL checks and Table 1 on the machine's own GL driver (a real GPU where there is one), then
# Table 1 again on Mesa llvmpipe, each labelled with the renderer it ran on.
#
#   bash benchmarks/gpu_check.sh [OUT]      (make gpu-check; OUT default glaam-out/gpu-check;
#                                            RUNS=3 FRAMES=300 by default)
#
# Mesa's EGL vendor file and LIBGL_ALWAYS_SOFTWARE select llvmpipe beside a GPU driver; on a
# machine without a GPU both runs are llvmpipe.  The GPU's figures are reported apart from
# llvmpipe's: they are different machines.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
out=${1:-glaam-out/gpu-check}
py=${PYTHON:-.venv/bin/python}
mkdir -p "$out"
mesa=/usr/share/glvnd/egl_vendor.d/50_mesa.json

echo "== GL tests on the default driver"
"$py" -m glaam info | grep -i "gl" || true
LP_NUM_THREADS=0 "$py" -m pytest -q -p no:cacheprovider tests/test_gl_context.py tests/test_warp.py \
  tests/test_residual.py tests/test_render.py tests/test_window.py \
  tests/test_tracker.py::test_the_compiled_search_tracks_alike_on_gl_and_cpu

echo "== Table 1 on the default driver"
LP_NUM_THREADS=0 "$py" -m glaam bench --runs "${RUNS:-3}" --frames "${FRAMES:-300}" --out "$out/default" >/dev/null
echo "== Table 1 on Mesa llvmpipe"
__EGL_VENDOR_LIBRARY_FILENAMES=$mesa LIBGL_ALWAYS_SOFTWARE=1 LP_NUM_THREADS=0 \
  "$py" -m glaam bench --runs "${RUNS:-3}" --frames "${FRAMES:-300}" --out "$out/llvmpipe" >/dev/null

"$py" - "$out" <<'PY'
import csv, json, sys
from pathlib import Path

out = Path(sys.argv[1])
rows = [("iterations", "iterations per frame"), ("ms_frame", "ms per frame"), ("ms_iteration", "ms per iteration")]
for run in ("default", "llvmpipe"):
    report = json.loads((out / run / "table1.json").read_text())
    print(f"\n{run}: GL renderer {report['machine'].get('gl_renderer')}")
    cols = report["columns"]
    print("| | " + " | ".join(f"{c['mode']} {c['backend']}" for c in cols) + " |")
    for key, label in rows:
        print(f"| {label} | " + " | ".join(f"{c['mean'][key]:.3f}" for c in cols) + " |")
    # the GL shader samples as the CPU does: each mode's gl track against its cpu track
    frames = {}
    with (out / run / "table1_frames.csv").open() as f:
        for r in csv.DictReader(f):
            frames.setdefault((r["mode"], r["backend"]), []).append((r["iterations"], r["error_px"]))
    for mode in ("rgb", "gray"):
        gl, cpu = frames.get((mode, "gl"), []), frames.get((mode, "cpu"), [])
        same = sum(a == b for a, b in zip(gl, cpu))
        print(f"{mode}: gl and cpu the same iterations and error on {same} of {len(cpu)} frames")
PY
