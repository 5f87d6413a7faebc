#!/usr/bin/env python3
"""Best MRSE speed-up any per-pixel sample allocation can reach over uniform sampling, from the
variance chain's error estimate (docs/variance-sampler.md, "What a noise threshold gains").

    tessera render SCENE --chain variance --set threshold=0 --resolution 256x256 --frames 64 \
        --out e.exr --aov variance.error
    python3 scripts/variance-bound.py e.exr        # needs `pip install OpenEXR numpy`

With n samples, e = s / sqrt(n) for every pixel, so E[e^2] / E[e]^2 over the pixels that cost
(e > 0.02: not the free background) is E[s^2] / E[s]^2, the speed-up of the MRSE-optimal
allocation n_i ~ s_i at equal cost per sample.
"""
import sys

import numpy as np
import OpenEXR

e = next(
    np.asarray(c.pixels, dtype=np.float64).ravel()
    for name, c in OpenEXR.File(sys.argv[1]).channels().items()
    if name.startswith("variance.error")
)
costly = e[e > 0.02]
print(
    f"costly pixels {len(costly) / len(e):.3f}, "
    f"E[s^2]/E[s]^2 = {np.mean(costly**2) / np.mean(costly) ** 2:.3f}"
)
