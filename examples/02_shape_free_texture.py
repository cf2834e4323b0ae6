"""02: a face image rendered into the 40x42 shape-free texture j(p), on every backend.

    python examples/02_shape_free_texture.py [--out texture.png]

The astronaut of scikit-image with glaam's own adaptation of CANDIDE-3 to it
(``glaam/assets/astronaut.adaptation.json``).  The CPU backend is the reference;
the GL one (EGL, or OSMesa) samples the same positions in a shader.
"""

import argparse

import cv2
import numpy as np

from glaam.candide.adaptation import load_adaptation
from glaam.candide.locate import load_default_model
from glaam.candide.projector import PersonGeometry
from glaam.errors import BackendUnavailableError
from glaam.synth.sequence import DEFAULT_ADAPTATION, adaptation_image_spec, load_face_image
from glaam.warp import NormalisedLayout, make_backend


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="texture.png")
    args = ap.parse_args(argv)

    model = load_default_model()
    adaptation = load_adaptation(DEFAULT_ADAPTATION)
    image = load_face_image(adaptation_image_spec(adaptation))  # RGB uint8
    p, levels = adaptation.params(model), adaptation.shape_levels(model)
    layout = NormalisedLayout(model)
    positions = PersonGeometry(model, layout, levels).samples.rows(p)  # (2, 1280) frame x, y

    textures = {}
    for name in ("cpu", "gl"):
        try:
            backend = make_backend(name, layout)
        except BackendUnavailableError as exc:
            print(f"{name}: unavailable ({exc})")
            continue
        backend.set_frame(image)
        j, valid = backend.sample_at(positions)  # (1280, 3) in [0, 1], all valid here
        textures[name] = j
        backend.close()
        print(f"{name}: {valid.sum()} of {layout.n_pixels} samples on the image")
    if "gl" in textures:
        print(f"gl vs cpu: mean |difference| {np.abs(textures['gl'] - textures['cpu']).mean() * 255:.2f} / 255")

    tiles = [cv2.resize(layout.to_image(j), None, fx=4, fy=4, interpolation=cv2.INTER_NEAREST)
             for j in textures.values()]
    picture = (np.concatenate(tiles, axis=1) * 255).round().astype(np.uint8)
    cv2.imwrite(args.out, cv2.cvtColor(picture, cv2.COLOR_RGB2BGR))
    print(f"wrote {args.out}: {' | '.join(textures)}")


if __name__ == "__main__":
    main()
