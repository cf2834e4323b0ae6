"""What the compiled search costs before its first frame: numba's compilation, then its cache.

Usage: ``.venv/bin/python benchmarks/kernel_compile.py MODEL.npz [--runs N]``

Starts a fresh Python process that builds one
:class:`glaam.tracking.kernel.CompiledSearch` for ``MODEL.npz`` (a person
model, e.g. ``glaam bench``'s ``models/person-gray.npz``), first with an empty
``NUMBA_CACHE_DIR`` (compilation), then ``N`` more times with that cache
filled (loading), and prints the seconds of each: the import of numba and
the first build (compile or load, the warm-up search, the tick-rate
measurement).  Exit status 2 with one line when numba or the model is missing.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

CHILD = r"""
import json, sys, time
from glaam.activemodel import load_active_model
from glaam.candide import load_default_model
from glaam.candide.projector import PersonGeometry
from glaam.texture.residual import CpuResidual
from glaam.warp import NormalisedLayout
model = load_default_model()
active = load_active_model(sys.argv[1])
geometry = PersonGeometry(model, NormalisedLayout(model), active.shape_levels)
residual = CpuResidual(active.texture, active.update)
t0 = time.perf_counter()
from glaam.tracking import _jit  # numba's import
t1 = time.perf_counter()
from glaam.tracking.kernel import CompiledSearch
CompiledSearch(residual, geometry)
t2 = time.perf_counter()
print(json.dumps({"import": t1 - t0, "first_build": t2 - t1}))
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", help="a person model (.npz)")
    ap.add_argument("--runs", type=int, default=2, help="processes with the filled cache (default 2)")
    args = ap.parse_args(argv)
    from glaam.tracking import kernel

    if not kernel.available():
        print("kernel_compile.py: numba is not installed (pip install 'glaam[fast]')", file=sys.stderr)
        return 2
    if not os.path.isfile(args.model):
        print(f"kernel_compile.py: no such model: {args.model}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for k in range(1 + args.runs):
            out = subprocess.run([sys.executable, "-c", CHILD, args.model], env=env, capture_output=True,
                                 text=True, check=True)
            t = json.loads(out.stdout.strip().splitlines()[-1])
            label = "empty cache (compiles)" if k == 0 else "filled cache (loads)"
            print(f"{label}: import numba {t['import']:.2f} s, first CompiledSearch {t['first_build']:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
