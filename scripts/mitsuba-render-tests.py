#!/usr/bin/env python3
"""Mitsuba 3's render tests, run by tessera and judged by Mitsuba's own rule.

Usage:
    scripts/mitsuba-render-tests.py DATA_DIR [--tessera BIN] [--threads N] [--only SUBSTR]...
                                    [--mitsuba-python PY] [--keep DIR] [--markdown FILE]

DATA_DIR is a checkout of github.com/mitsuba-renderer/mitsuba-data (it is fetched, never copied
into this repository). Every `tests/scenes/*/*.xml` with a reference (`refs/*_ref_rgb.exr` and
`*_ref_rgb_var.exr`) is rendered by `tessera render` and compared with the reference by the rule of
Mitsuba's `src/render/tests/test_renders.py`, written here from its description:

- a budget of 2e6 samples per image: spp = 2e6 // pixels, seed 0, and the integrator named by the
  file's suffix (`scene_path.xml` -> `-D integrator=path`), as Mitsuba's test passes them;
- both images (and the reference's variance image) converted from linear sRGB to XYZ;
- per pixel channel a two-sided z-test of the rendered mean against the reference,
  z = |mean - ref| * sqrt(spp / max(var, 1e-4));
- Sidak's correction of the significance 0.01 over the pixels, alpha = 1 - 0.99^(1/pixels);
- the image passes when at least 99.75% of the pixels' channels accept (p > alpha), counting
  accepted channels / 3 against the pixel count as Mitsuba does.

`participating_media` (volumes) is skipped: tessera renders surfaces only. With
`--mitsuba-python` (a Python with `mitsuba` installed) each scene is also rendered by Mitsuba 3
(`scalar_rgb`, or `--variant`) at the same spp for its time beside tessera's.

It prints one line per scene (PASS, FAIL, ERROR with tessera's one-line refusal, or SKIP; the
accepted fraction; the relative difference of the mean luminance; tessera's render time and
Mitsuba's) and a total. Needs numpy and the `OpenEXR` package (pip install numpy OpenEXR).
"""

import argparse
import glob
import json
import math
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

try:
    import OpenEXR
except ImportError:  # pragma: no cover - message for the user
    sys.exit("mitsuba-render-tests.py needs the OpenEXR package: pip install OpenEXR numpy")

SAMPLE_BUDGET = 2_000_000
SIGNIFICANCE = 0.01
ACCEPT_FRACTION = 0.9975
SKIP_FOLDERS = {"participating_media": "volumes (tessera renders surfaces only)"}

# Mitsuba's srgb_to_xyz (include/mitsuba/core/spectrum.h).
SRGB_TO_XYZ = np.array(
    [
        [0.412453, 0.357580, 0.180423],
        [0.212671, 0.715160, 0.072169],
        [0.019334, 0.119193, 0.950227],
    ]
)


def read_rgb(path):
    """The image's linear RGB as an (H, W, 3) float64 array."""
    f = OpenEXR.File(path)
    ch = f.channels()
    if "RGB" in ch:
        rgb = ch["RGB"].pixels
    elif "RGBA" in ch:
        rgb = ch["RGBA"].pixels[..., :3]
    elif all(c in ch for c in "RGB"):
        rgb = np.stack([ch[c].pixels for c in "RGB"], axis=-1)
    elif "Y" in ch:
        rgb = np.repeat(ch["Y"].pixels[..., None], 3, axis=-1)
    else:
        raise ValueError(f"{path}: no R, G, B channels (has {sorted(ch)})")
    return np.asarray(rgb, dtype=np.float64)


def to_xyz(rgb):
    return rgb @ SRGB_TO_XYZ.T


def z_test(mean, spp, ref, ref_var):
    """p-values of the two-sided z-test, per pixel channel (Mitsuba's z_test)."""
    ref_var = np.maximum(ref_var, 1e-4)
    z = np.abs(mean - ref) * np.sqrt(spp / ref_var)
    erfc = np.vectorize(math.erfc)
    return erfc(z / math.sqrt(2.0))


def judge(img_rgb, ref_rgb, var_rgb, spp):
    """(passed, accepted fraction, relative mean-luminance difference) by Mitsuba's rule."""
    if img_rgb.shape != ref_rgb.shape:
        raise ValueError(f"image is {img_rgb.shape[1]}x{img_rgb.shape[0]}, reference "
                         f"{ref_rgb.shape[1]}x{ref_rgb.shape[0]}")
    img, ref, var = to_xyz(img_rgb), to_xyz(ref_rgb), to_xyz(var_rgb)
    pixels = ref.shape[0] * ref.shape[1]
    p = z_test(img, spp, ref, var)
    alpha = 1.0 - (1.0 - SIGNIFICANCE) ** (1.0 / pixels)
    accepted = np.count_nonzero(p > alpha) / 3.0
    fraction = accepted / pixels
    ref_mean = ref[..., 1].mean()
    rel = (img[..., 1].mean() - ref_mean) / ref_mean if ref_mean > 0 else float("nan")
    return fraction >= ACCEPT_FRACTION, fraction, rel


def scene_integrator(xml):
    return os.path.splitext(os.path.basename(xml))[0].rsplit("_", 1)[-1]


def reference_paths(xml):
    base = os.path.splitext(os.path.basename(xml))[0].rsplit("_", 1)[0]
    ref = os.path.join(os.path.dirname(xml), "refs", base + "_ref_rgb.exr")
    return ref, ref.replace(".exr", "_var.exr")


def run_tessera(args, xml, spp, integrator, out_dir):
    out = os.path.join(out_dir, "tessera.exr")
    stats = os.path.join(out_dir, "tessera.json")
    cmd = [args.tessera, "render", xml, "-D", f"spp={spp}", "-D", f"integrator={integrator}",
           "--frames", str(spp), "--seed", "0", "--out", out, "--stats", stats, "--quiet"]
    if args.threads:
        cmd += ["--threads", str(args.threads)]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.monotonic() - t0
    if proc.returncode != 0:
        lines = [l for l in (proc.stderr or proc.stdout).splitlines() if l.strip()]
        raise RuntimeError(lines[-1] if lines else f"exit {proc.returncode}")
    with open(stats) as f:
        seconds = json.load(f).get("seconds", wall)
    return read_rgb(out), seconds, wall


MITSUBA_SNIPPET = r"""
import sys, time, mitsuba as mi
mi.set_variant(sys.argv[4])
scene = mi.load_file(sys.argv[1], spp=int(sys.argv[2]), integrator=sys.argv[3])
t0 = time.monotonic()
img = mi.render(scene, spp=int(sys.argv[2]), seed=0)
import drjit as dr; dr.eval(img)
print(time.monotonic() - t0)
"""


def run_mitsuba(args, xml, spp, integrator):
    proc = subprocess.run([args.mitsuba_python, "-c", MITSUBA_SNIPPET, xml, str(spp), integrator,
                           args.variant], capture_output=True, text=True)
    if proc.returncode != 0:
        return None
    try:
        return float(proc.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        return None


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data_dir", help="a checkout of mitsuba-renderer/mitsuba-data")
    ap.add_argument("--tessera", default=None,
                    help="the tessera binary (default: target/release/tessera of this checkout)")
    ap.add_argument("--threads", type=int, default=0, help="render threads (default: all)")
    ap.add_argument("--only", action="append", default=[],
                    help="run the scenes whose path contains this (repeatable)")
    ap.add_argument("--mitsuba-python", default=None,
                    help="a Python with mitsuba installed, to time Mitsuba on the same scenes")
    ap.add_argument("--variant", default="scalar_rgb", help="Mitsuba variant (scalar_rgb)")
    ap.add_argument("--keep", default=None, help="keep tessera's images in this directory")
    ap.add_argument("--markdown", default=None, help="also write the table as Markdown here")
    args = ap.parse_args()
    if args.tessera is None:
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        args.tessera = os.path.join(root, "target", "release", "tessera")
    if not os.access(args.tessera, os.X_OK):
        sys.exit(f"{args.tessera}: not an executable (build it: cargo build --release)")
    scenes = sorted(glob.glob(os.path.join(args.data_dir, "tests", "scenes", "*", "*.xml")))
    if not scenes:
        sys.exit(f"{args.data_dir}: no tests/scenes/*/*.xml (is it a mitsuba-data checkout?)")
    if args.only:
        scenes = [s for s in scenes if any(o in s for o in args.only)]

    rows = []
    header = f"{'scene':<52} {'result':<6} {'accepted':>9} {'mean diff':>10} " \
             f"{'tessera s':>10} {'mitsuba s':>10}  note"
    print(header)
    counts = {"PASS": 0, "FAIL": 0, "ERROR": 0, "SKIP": 0}
    for xml in scenes:
        name = os.path.relpath(xml, os.path.join(args.data_dir, "tests", "scenes"))
        folder = name.split(os.sep)[0]
        integrator = scene_integrator(xml)
        ref_path, var_path = reference_paths(xml)
        row = {"scene": name, "result": "SKIP", "accepted": None, "mean_diff": None,
               "tessera_s": None, "mitsuba_s": None, "note": ""}
        if folder in SKIP_FOLDERS:
            row["note"] = SKIP_FOLDERS[folder]
        elif not (os.path.exists(ref_path) and os.path.exists(var_path)):
            row["note"] = "no rgb reference"
        else:
            ref, var = read_rgb(ref_path), read_rgb(var_path)
            pixels = ref.shape[0] * ref.shape[1]
            spp = SAMPLE_BUDGET // pixels
            with tempfile.TemporaryDirectory() as tmp:
                try:
                    img, seconds, _ = run_tessera(args, xml, spp, integrator, tmp)
                    passed, fraction, rel = judge(img, ref, var, spp)
                    row.update(result="PASS" if passed else "FAIL", accepted=fraction,
                               mean_diff=rel, tessera_s=seconds, note=f"{spp} spp")
                    if args.keep:
                        os.makedirs(args.keep, exist_ok=True)
                        stem = os.path.splitext(name.replace(os.sep, "__"))[0]
                        os.replace(os.path.join(tmp, "tessera.exr"),
                                   os.path.join(args.keep, stem + ".exr"))
                except (RuntimeError, ValueError) as e:
                    row.update(result="ERROR", note=str(e).replace(args.data_dir.rstrip("/") + "/", ""))
            if args.mitsuba_python and row["result"] in ("PASS", "FAIL"):
                row["mitsuba_s"] = run_mitsuba(args, xml, spp, integrator)
        counts[row["result"]] += 1
        rows.append(row)
        fmt = lambda v, f: "-" if v is None else format(v, f)
        print(f"{name:<52} {row['result']:<6} {fmt(row['accepted'], '9.4%')} "
              f"{fmt(row['mean_diff'], '+10.3%')} {fmt(row['tessera_s'], '10.2f')} "
              f"{fmt(row['mitsuba_s'], '10.2f')}  {row['note']}", flush=True)
    total = len(rows) - counts["SKIP"]
    print(f"total: {counts['PASS']} of {total} passed, {counts['FAIL']} failed, "
          f"{counts['ERROR']} refused or failed to render, {counts['SKIP']} skipped")
    if args.markdown:
        with open(args.markdown, "w") as f:
            f.write("| scene | result | accepted | mean diff | tessera s | Mitsuba s | note |\n")
            f.write("|---|---|---|---|---|---|---|\n")
            for r in rows:
                fmt = lambda v, s: "-" if v is None else format(v, s)
                note = r["note"].replace("|", "\\|")
                f.write(f"| {r['scene']} | {r['result']} | {fmt(r['accepted'], '.2%')} | "
                        f"{fmt(r['mean_diff'], '+.2%')} | {fmt(r['tessera_s'], '.2f')} | "
                        f"{fmt(r['mitsuba_s'], '.2f')} | {note} |\n")
            f.write(f"\nTotal: {counts['PASS']} of {total} passed, {counts['FAIL']} failed, "
                    f"{counts['ERROR']} refused, {counts['SKIP']} skipped.\n")
    return 0 if counts["FAIL"] == 0 and counts["ERROR"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
