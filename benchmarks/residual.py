"""Per-iteration residual, CPU against GL: median microseconds per call.

Usage: ``.venv/bin/python benchmarks/residual.py [--repeat N] [--photo REL] [--components K]``

A 300-W photo scaled to 640x480 (the default one is 1024x768), a texture
model of K eigentextures (default 20; Table 1's person models have about
70) fitted on K + 16 warps of it, a random P = 12 update matrix.  Columns:
gray and rgb, with every sample on the image and with the face half off it
(CpuResidual's slower path with invalid samples).
Rows:

- ``cpu residual``: CpuResidual on a texture vector already on the host;
- ``cpu warp + cpu residual``: the CPU reference pipeline;
- ``gl warp (compute) + cpu residual``, ``gl warp (raster) + cpu residual``:
  GlWarp.warp (j computed and read back) + CpuResidual, by either kernel;
- ``gl draw + gl residual``: GlWarp.draw (the raster kernel) + GlResidual
  (P + 1 floats back);
- ``gl residual``: GlResidual alone on an already drawn texture.

Each path runs in blocks of 25 calls (warm caches, as in a search loop;
one call after another path's would measure cache misses instead), the
blocks of all paths interleaved, so that load from other processes hits
every row alike; medians are then stable to roughly 10%.
``LP_NUM_THREADS=0`` is set before the context is made (as glaam.gl.context
does), which matters on llvmpipe.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("LP_NUM_THREADS", "0")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from glaam.candide import load_default_model, pose_points  # noqa: E402
from glaam.gl import describe_context, get_context  # noqa: E402
from glaam.io.images import to_mode  # noqa: E402
from glaam.texture import CpuResidual, TextureModel, normalise_textures  # noqa: E402
from glaam.texture.gl_residual import GlResidual  # noqa: E402
from glaam.warp import CpuWarp, NormalisedLayout  # noqa: E402
from glaam.warp.gl import GlWarp  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "faces-300w"
SIZE = (640, 480)
N_PARAMS, N_COMPONENTS = 12, 20
EXTRA_WARPS = 16  # warps beyond K, so the K-th eigentexture is not the last of the sample


def median_us(fns: list, repeat: int, block: int = 25) -> list[float]:
    """Median time of each function over ``repeat`` calls.

    Calls run in blocks of ``block`` per function (warm caches, as in a
    search loop), the blocks interleaved so that load changes hit all alike.
    """
    times = [[] for _ in fns]
    for rnd in range(-1, -(-repeat // block)):  # round -1 warms up
        for i, fn in enumerate(fns):
            for _ in range(block):
                t = time.perf_counter_ns()
                fn()
                if rnd >= 0:
                    times[i].append(time.perf_counter_ns() - t)
    return [float(np.median(t[:repeat])) / 1e3 for t in times]


def vertices(model, centre, size, rng, n, off_image=False):
    out = []
    for _ in range(n):
        p = np.zeros(6 + model.n_action_units)
        p[:3] = rng.uniform(-0.15, 0.15, 3)
        p[3:5] = centre + rng.uniform(-0.05, 0.05, 2) * size
        if off_image:
            p[3] = 0.0  # face centre on the left border: about half the samples invalid
        p[5] = size
        p[6:] = rng.uniform(-0.3, 0.6, model.n_action_units)
        out.append(pose_points(model.shape(p[6:]), p)[:, :2])
    return np.array(out)


def paths(cpu_warp, gl_compute, gl_raster, cpu_res, gl_res, v, j, ok, drawn) -> list:
    """The table's rows for one column, as (name, function) (arguments bound here, not late)."""
    return [
        ("cpu residual", lambda: cpu_res(j, ok)),
        ("cpu warp + cpu residual", lambda: cpu_res(*cpu_warp.warp(v))),
        ("gl warp (compute) + cpu residual", lambda: cpu_res(*gl_compute.warp(v))),
        ("gl warp (raster) + cpu residual", lambda: cpu_res(*gl_raster.warp(v))),
        ("gl draw + gl residual", lambda: gl_res(gl_raster.draw(v[None]))),
        ("gl residual", lambda: gl_res(drawn)),
    ]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=500)
    ap.add_argument("--photo", default="afw/134212_1", help="path under faces-300w, without suffix")
    ap.add_argument("--components", type=int, default=N_COMPONENTS, help="eigentextures K")
    args = ap.parse_args(argv)

    image = cv2.imread(str(DATA / f"{args.photo}.jpg"))
    if image is None:
        raise SystemExit(f"cannot read {DATA / args.photo}.jpg")
    pts = np.loadtxt(DATA / f"{args.photo}.pts") * [SIZE[0] / image.shape[1], SIZE[1] / image.shape[0]]
    image = cv2.resize(image, SIZE, interpolation=cv2.INTER_AREA)
    candide = load_default_model()
    layout = NormalisedLayout(candide)
    ctx = get_context()
    info = describe_context(ctx)
    centre = pts.mean(axis=0)
    size = np.ptp(pts[:, 0]) / np.ptp(candide.standard_shape[:, 0])

    columns, rows, calls, objects = [], {}, [], []
    for mode in ("gray", "rgb"):
        frame = to_mode(image, mode)
        # two GL warps: one instance alternating compute warps and draws would
        # share its uniform bookkeeping between the two programs
        cpu_warp = CpuWarp(layout)
        gl_compute, gl_raster = GlWarp(layout, ctx, method="compute"), GlWarp(layout, ctx, method="raster")
        for w in (cpu_warp, gl_compute, gl_raster):
            w.set_frame(frame)
        rng = np.random.default_rng(0)
        tex, valid = cpu_warp.warp_many(vertices(candide, centre, size, rng, args.components + EXTRA_WARPS))
        model = TextureModel.fit(normalise_textures(tex, valid), mode, args.components)
        U = rng.normal(size=(N_PARAMS, model.dim)) / np.sqrt(model.dim)
        cpu_res, gl_res = CpuResidual(model, U), GlResidual(model, U, ctx, layout)
        for off_image in (False, True):
            v = vertices(candide, centre, size, rng, 1, off_image)[0]
            j, ok = cpu_warp.warp(v)
            drawn = gl_raster.draw(v[None])
            columns.append(f"{mode} ({ok.mean():.0%} valid)")
            calls += paths(cpu_warp, gl_compute, gl_raster, cpu_res, gl_res, v, j, ok, drawn)
        objects += [gl_res, gl_compute, gl_raster]

    for (name, _), us in zip(calls, median_us([fn for _, fn in calls], args.repeat)):
        rows.setdefault(name, []).append(us)
    for obj in objects:
        obj.close()

    print(f"renderer: {info['GL_RENDERER']} | {info['GL_VERSION']} | backend {info['backend']}"
          f" | LP_NUM_THREADS={os.environ.get('LP_NUM_THREADS')}")
    print(f"frame {SIZE[0]}x{SIZE[1]} ({args.photo}), N = {layout.n_pixels} pixels, P = {N_PARAMS}, "
          f"K = {args.components}; median us per call over {args.repeat} calls")
    width = max(map(len, rows))
    print(f"{'path':<{width}}  " + "  ".join(f"{c:>16}" for c in columns))
    for name, values in rows.items():
        print(f"{name:<{width}}  " + "  ".join(f"{x:16.1f}" for x in values))


if __name__ == "__main__":
    main()
