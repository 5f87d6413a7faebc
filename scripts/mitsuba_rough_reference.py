"""Reference values of Mitsuba 3's rough BSDFs for host/src/scene/bsdf/rough_tests.rs.

Run with a Mitsuba 3 installation (3.9.1 was used):
    python scripts/mitsuba_rough_reference.py
and paste the printed table into `MITSUBA_REFERENCE`. Mitsuba's si.wi is tessera's wo (towards
the viewer) and its eval returns f * |cos| of the light direction; the test divides it out.
"""
import math

import mitsuba as mi

mi.set_variant("scalar_rgb")

CASES = [
    ("conductor_beckmann", {"type": "roughconductor", "distribution": "beckmann", "alpha": 0.3,
      "eta": {"type": "rgb", "value": [0.2, 0.4, 1.4]}, "k": {"type": "rgb", "value": [3.5, 2.4, 1.8]},
      "specular_reflectance": {"type": "rgb", "value": [0.9, 0.8, 0.7]}}),
    ("conductor_ggx_aniso", {"type": "roughconductor", "distribution": "ggx", "alpha_u": 0.1, "alpha_v": 0.4}),
    ("conductor_ggx_all_normals", {"type": "roughconductor", "distribution": "ggx", "alpha": 0.3,
      "sample_visible": False}),
    ("dielectric_beckmann", {"type": "roughdielectric", "distribution": "beckmann", "alpha": 0.2,
      "int_ior": 1.5, "ext_ior": 1.0}),
    ("dielectric_ggx_aniso_all_normals", {"type": "roughdielectric", "distribution": "ggx", "alpha_u": 0.1,
      "alpha_v": 0.3, "int_ior": 1.33, "ext_ior": 1.0, "sample_visible": False,
      "specular_transmittance": {"type": "rgb", "value": [0.9, 0.7, 0.5]}}),
    ("plastic_default", {"type": "roughplastic"}),
    ("plastic_ggx_nonlinear", {"type": "roughplastic", "distribution": "ggx", "alpha": 0.3, "int_ior": 1.6,
      "ext_ior": 1.0, "diffuse_reflectance": {"type": "rgb", "value": [0.2, 0.5, 0.8]}, "nonlinear": True}),
]


def d(theta, phi):
    t, p = math.radians(theta), math.radians(phi)
    return mi.ScalarVector3f(math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t))


PAIRS = [((30, 0), (40, 180)), ((60, 20), (50, 210)), ((10, 90), (20, 260)), ((70, 45), (65, 230)),
         ((45, 10), (30, 100))]
# Transmission pairs (light below) and pairs seen from inside, for the dielectrics.
PAIRS_T = [((30, 0), (160, 170)), ((50, 20), (145, 190)), ((160, 30), (30, 200)), ((150, 0), (140, 180))]

ctx = mi.BSDFContext()
for name, spec in CASES:
    bsdf = mi.load_dict(spec)
    pairs = PAIRS + (PAIRS_T if "dielectric" in name else [])
    for wo_a, wi_a in pairs:
        wo, wi = d(*wo_a), d(*wi_a)
        si = mi.SurfaceInteraction3f()
        si.wi = wo
        si.n = mi.ScalarVector3f(0, 0, 1)
        si.sh_frame = mi.Frame3f(si.n)
        f = bsdf.eval(ctx, si, wi)
        p = bsdf.pdf(ctx, si, wi)
        print(f'    ("{name}", [{wo[0]:.9e}, {wo[1]:.9e}, {wo[2]:.9e}], [{wi[0]:.9e}, {wi[1]:.9e}, {wi[2]:.9e}], '
              f'[{f[0]:.9e}, {f[1]:.9e}, {f[2]:.9e}], {p:.9e}),')
