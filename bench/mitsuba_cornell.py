#!/usr/bin/env python3
"""Cornell box, tessera against Mitsuba 3: time to equal MRSE.

Both renderers render the same scene (geometry, RGB reflectances, emission, camera, depth) read
from one tessera scene file. Each renders a long reference with its own, independent seed, then
a test image; the test image's MRSE (pbrt-v4's, as `tessera ab`) against its own reference and
its render time give the time to reach a common MRSE (MRSE falls as 1/spp, so time * MRSE is
constant). A benchmark, not a test: see bench/README.md for the set-up.

Structure, for extensions (glass and mirror scenes, samplers): `load_scene` reads the tessera
scene into a plain description, `mitsuba_scene` builds Mitsuba's dict from it, `render_tessera`
and `render_mitsuba` each return (image, seconds), `mrse` is the metric, `time_to_equal_mrse`
the comparison.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


# ----------------------------------------------------------------------------- scene description
@dataclass
class Material:
    name: str
    reflectance: tuple
    emission: tuple = (0.0, 0.0, 0.0)


@dataclass
class Scene:
    """What both renderers need: triangles per material, camera, depth."""

    path: Path
    triangles: dict = field(default_factory=dict)  # material name -> list of 3x3 vertex arrays
    materials: dict = field(default_factory=dict)  # material name -> Material
    camera_position: tuple = (0.0, 0.0, 0.0)
    camera_look_at: tuple = (0.0, 0.0, 1.0)
    camera_up: tuple = (0.0, 1.0, 0.0)
    fov_deg: float = 40.0
    max_depth: int = 5


def load_obj(path: Path, material_map: dict):
    """Triangles of an OBJ per mapped material (polygons as fans from their first vertex, as
    tobj triangulates them for tessera)."""
    verts, out, current = [], {}, None
    for line in path.read_text().splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            verts.append([float(x) for x in parts[1:4]])
        elif parts[0] == "usemtl":
            current = material_map.get(parts[1], parts[1])
        elif parts[0] == "f":
            idx = [int(p.split("/")[0]) for p in parts[1:]]
            idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
            for k in range(1, len(idx) - 1):
                tri = np.array([verts[idx[0]], verts[idx[k]], verts[idx[k + 1]]])
                out.setdefault(current, []).append(tri)
    return out


def load_scene(path: Path, max_depth=None) -> Scene:
    """The tessera scene file `path` (Lambert and emissive materials, OBJ meshes)."""
    desc = tomllib.loads(path.read_text())
    s = Scene(path=path)
    for m in desc.get("material", []):
        if m["type"] not in ("lambert", "emissive"):
            sys.exit(f"{path}: material {m['name']}: type {m['type']} is not supported here")
        s.materials[m["name"]] = Material(
            m["name"], tuple(m["color"]), tuple(m.get("emission", (0.0, 0.0, 0.0)))
        )
    for mesh in desc.get("mesh", []):
        tris = load_obj((path.parent / mesh["file"]).resolve(), mesh.get("material_map", {}))
        for k, v in tris.items():
            s.triangles.setdefault(k, []).extend(v)
    cam = desc["camera"]
    s.camera_position = tuple(cam["position"])
    s.camera_look_at = tuple(cam["look_at"])
    s.camera_up = tuple(cam.get("up", (0.0, 1.0, 0.0)))
    s.fov_deg = float(cam.get("fov", 40.0))
    s.max_depth = int(max_depth if max_depth is not None else desc["render"]["max_depth"])
    return s


# ----------------------------------------------------------------------------- metric
def mrse(image: np.ndarray, reference: np.ndarray) -> float:
    """pbrt-v4's MRSE: (v - r)^2 / (r + 0.01)^2, mean over pixels and channels."""
    d = image.astype(np.float64) - reference.astype(np.float64)
    return float(np.mean(d * d / (reference.astype(np.float64) + 0.01) ** 2))


# ----------------------------------------------------------------------------- tessera
def tessera_binary() -> Path:
    exe = ROOT / "target" / "release" / "tessera"
    if not exe.exists():
        sys.exit(f"{exe}: not built (cargo build --release)")
    return exe


def render_tessera(scene: Scene, res, spp, seed, threads, workdir: Path, sets=(), tag=None):
    """`tessera render` with the stock chain, one sample per pixel per frame, and the extra
    `--set` values `sets`; returns the RGB image and the render seconds the stats report (scene
    loading and BVH build excluded). The files are named by `tag` (default: seed and spp)."""
    tag = tag or f"{seed}-{spp}"
    out, stats = workdir / f"tessera-{tag}.exr", workdir / f"tessera-{tag}.json"
    cmd = [
        str(tessera_binary()), "render", str(scene.path),
        "--frames", str(spp), "--threads", str(threads),
        "--resolution", f"{res[0]}x{res[1]}", "--seed", str(seed),
        "--set", f"engine.max_depth={scene.max_depth}",
        "--out", str(out), "--stats", str(stats), "--quiet",
    ]
    for s in sets:
        cmd += ["--set", s]
    subprocess.run(cmd, check=True)
    seconds = json.loads(stats.read_text())["seconds"]
    return read_exr_rgb(out), seconds


def read_exr_rgb(path: Path) -> np.ndarray:
    import drjit as dr
    import mitsuba as mi

    # Loading a Bitmap with Dr.Jit's pool at one thread (--threads 1) never returns (futex
    # wait), so load with two and restore the count.
    threads = dr.thread_count()
    dr.set_thread_count(max(threads, 2))
    try:
        bmp = mi.Bitmap(str(path))
    finally:
        dr.set_thread_count(threads)
    names = list(bmp.channel_names()) if hasattr(bmp, "channel_names") else None
    arr = np.array(bmp)
    if names and all(c in names for c in "RGB"):
        return arr[..., [names.index(c) for c in "RGB"]]
    return arr[..., :3]


# ----------------------------------------------------------------------------- Mitsuba
def mitsuba_scene(scene: Scene, res, workdir: Path) -> dict:
    """Mitsuba's dict for `scene`. Depth: tessera's max_depth counts bounces after the primary
    hit (0 = direct light), Mitsuba's counts path segments (2 = direct light), so Mitsuba gets
    max_depth + 2; Russian roulette starts at the same vertex (tessera rr_depth 4 -> Mitsuba 5:
    Mitsuba counts the camera vertex)."""
    d = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": scene.max_depth + 2, "rr_depth": 5},
        "sensor": {
            "type": "perspective",
            "fov": scene.fov_deg,
            "fov_axis": "y",
            "to_world": __import__("mitsuba").ScalarTransform4f().look_at(
                origin=scene.camera_position, target=scene.camera_look_at, up=scene.camera_up
            ),
            "film": {"type": "hdrfilm", "width": res[0], "height": res[1],
                     "rfilter": {"type": "box"}},
            "sampler": {"type": "independent"},
        },
    }
    for name, tris in scene.triangles.items():
        m = scene.materials[name]
        obj = workdir / f"{name}.obj"
        with obj.open("w") as f:
            for t in tris:
                for v in t:
                    f.write(f"v {v[0]:.9g} {v[1]:.9g} {v[2]:.9g}\n")
            for i in range(len(tris)):
                f.write(f"f {3 * i + 1} {3 * i + 2} {3 * i + 3}\n")
        shape = {
            "type": "obj",
            "filename": str(obj),
            "face_normals": True,
            "bsdf": {"type": "diffuse",
                     "reflectance": {"type": "rgb", "value": list(m.reflectance)}},
        }
        if any(e > 0 for e in m.emission):
            shape["emitter"] = {"type": "area",
                                "radiance": {"type": "rgb", "value": list(m.emission)}}
        d[name] = shape
    return d


def render_mitsuba(scene_dict, spp, seed, threads, pass_spp=64):
    """Mitsuba's render of `spp` samples in passes of `pass_spp` (bounded memory), averaged;
    returns the RGB image and seconds (after a 1-spp warm-up that compiles the kernels)."""
    import drjit as dr
    import mitsuba as mi

    dr.set_thread_count(threads)
    scene = mi.load_dict(scene_dict)
    warm = mi.render(scene, spp=1, seed=10_000 + seed)
    dr.eval(warm)
    dr.sync_thread()
    start = time.perf_counter()
    acc, done, k = None, 0, 0
    while done < spp:
        n = min(pass_spp, spp - done)
        img = mi.render(scene, spp=n, seed=seed * 1_000_003 + k)
        dr.eval(img)
        arr = np.array(img)[..., :3].astype(np.float64) * n
        acc = arr if acc is None else acc + arr
        done += n
        k += 1
    dr.sync_thread()
    return (acc / spp).astype(np.float32), time.perf_counter() - start


# ----------------------------------------------------------------------------- comparison
def time_to_equal_mrse(runs: dict):
    """`runs`: name -> (seconds, mrse). Time each needs to reach the largest MRSE among them
    (seconds * mrse / target, since MRSE falls as 1/spp)."""
    target = max(m for _, m in runs.values())
    return target, {k: s * m / target for k, (s, m) in runs.items()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default=str(ROOT / "assets/scenes/cornell.toml"))
    ap.add_argument("--resolution", default="256x256")
    ap.add_argument("--depth", type=int, default=None, help="bounces (default: the scene's)")
    ap.add_argument("--spp", type=int, default=256, help="samples per pixel of the test image")
    ap.add_argument("--reference-spp", type=int, default=4096)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--variant", default="llvm_ad_rgb")
    ap.add_argument("--workdir", default=None, help="keep images here (default: a temp dir)")
    args = ap.parse_args()
    res = tuple(int(x) for x in args.resolution.split("x"))

    import mitsuba as mi

    if args.variant.startswith("llvm") and "DRJIT_LIBLLVM_PATH" not in os.environ:
        print("note: DRJIT_LIBLLVM_PATH is not set (see bench/README.md)", file=sys.stderr)
    mi.set_variant(args.variant)
    scene = load_scene(Path(args.scene), args.depth)
    work = Path(args.workdir) if args.workdir else Path(tempfile.mkdtemp(prefix="tessera-mi-"))
    work.mkdir(parents=True, exist_ok=True)
    scene_dict = mitsuba_scene(scene, res, work)

    print(f"scene {args.scene}, {res[0]}x{res[1]}, depth {scene.max_depth}, "
          f"{args.threads} threads, test {args.spp} spp, reference {args.reference_spp} spp")
    ref_t, _ = render_tessera(scene, res, args.reference_spp, 1, args.threads, work)
    ref_m, _ = render_mitsuba(scene_dict, args.reference_spp, 1, args.threads)
    img_t, sec_t = render_tessera(scene, res, args.spp, 2, args.threads, work)
    img_m, sec_m = render_mitsuba(scene_dict, args.spp, 2, args.threads)
    runs = {"tessera": (sec_t, mrse(img_t, ref_t)), f"mitsuba {args.variant}": (sec_m, mrse(img_m, ref_m))}
    print(f"mean radiance of the references: tessera {ref_t.mean():.5f}, "
          f"mitsuba {ref_m.mean():.5f} (ratio {ref_t.mean() / ref_m.mean():.4f})")
    for k, (s, m) in runs.items():
        print(f"{k}: {args.spp} spp in {s:.2f} s, MRSE {m:.4e} "
              f"(MRSE x spp {m * args.spp:.4f})")
    target, times = time_to_equal_mrse(runs)
    t_tessera = times["tessera"]
    t_mitsuba = times[f"mitsuba {args.variant}"]
    print(f"time to MRSE {target:.4e}: tessera {t_tessera:.2f} s, mitsuba {t_mitsuba:.2f} s, "
          f"ratio {t_mitsuba / t_tessera:.2f}x (>1: tessera faster)")


if __name__ == "__main__":
    main()
