#!/usr/bin/env python3
"""Noise per sample: tessera's samplers against Mitsuba 3's independent sampler.

For each scene (default: the Cornell box with its blocks, and `cornell-spheres`: no blocks, a
glass sphere of IOR 1.5 and a mirror sphere) it renders one long Mitsuba reference, then
tessera with `engine.sampler=independent` and with `engine.sampler=sobol` (plus
`jitter_sampler=sobol`), and Mitsuba (independent sampler), each at 256, 1024 and 4096 spp,
and prints the MRSE of each against the Mitsuba reference, the time, the MRSE ratio to
Mitsuba, and the time each needs to reach each MRSE level of Mitsuba's.

tessera's 1024 and 4096 spp images are the 256 spp render continued with `--resume`, which is
bit-identical to an uninterrupted render (docs/checkpoints.md), so each sampler costs 4096
spp once. A benchmark, not a test: see bench/README.md for the set-up. It extends
`bench/mitsuba_cornell.py` (the "every ray cheap" comparison), whose metric, EXR reader and
Mitsuba renderer it reuses.

Depth: `--depth 65` bounces in tessera is Mitsuba's `max_depth` 67 (Mitsuba counts path
segments from the camera). Russian roulette: both from the fifth path vertex with the
throughput (Mitsuba: times eta², tessera: divided by the refractions' radiance scaling)
capped at 0.95, so the rule is the same.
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

sys.path.insert(0, str(Path(__file__).resolve().parent))
import mitsuba_cornell as mc  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SPP_LEVELS = (256, 1024, 4096)


# ----------------------------------------------------------------------------- scene description
@dataclass
class Mesh:
    """Triangles (n x 3 x 3), optional per-corner normals (n x 3 x 3), one material."""

    material: str
    triangles: np.ndarray
    normals: np.ndarray | None = None


@dataclass
class Scene:
    path: Path
    meshes: list = field(default_factory=list)
    materials: dict = field(default_factory=dict)  # name -> the [[material]] table
    camera: dict = field(default_factory=dict)
    max_depth: int = 5


def load_obj(path: Path, material_map: dict, default: str | None):
    """Triangles (and `vn` normals where every corner has one) per material of an OBJ;
    polygons as fans from their first vertex, as tobj triangulates them for tessera."""
    verts, norms, out, current = [], [], {}, default
    for line in path.read_text().splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            verts.append([float(x) for x in parts[1:4]])
        elif parts[0] == "vn":
            norms.append([float(x) for x in parts[1:4]])
        elif parts[0] == "usemtl" and default is None:
            current = material_map.get(parts[1], parts[1])
        elif parts[0] == "f":
            corners = []
            for p in parts[1:]:
                f = p.split("/")
                vi = int(f[0])
                ni = int(f[2]) if len(f) > 2 and f[2] else None
                vi = vi - 1 if vi > 0 else len(verts) + vi
                if ni is not None:
                    ni = ni - 1 if ni > 0 else len(norms) + ni
                corners.append((vi, ni))
            for k in range(1, len(corners) - 1):
                tri = [corners[0], corners[k], corners[k + 1]]
                v = [verts[i] for i, _ in tri]
                n = [norms[j] for _, j in tri] if all(j is not None for _, j in tri) else None
                out.setdefault(current, []).append((v, n))
    return out


def load_scene(path: Path, max_depth=None) -> Scene:
    """A tessera scene file with Lambert, emissive, fresnel and mirror materials and OBJ
    meshes (with `scale` and `translate`)."""
    desc = tomllib.loads(path.read_text())
    s = Scene(path=path)
    for m in desc.get("material", []):
        if m["type"] not in ("lambert", "emissive", "fresnel", "mirror"):
            sys.exit(f"{path}: material {m['name']}: type {m['type']} is not supported here")
        s.materials[m["name"]] = m
    for mesh in desc.get("mesh", []):
        tris = load_obj((path.parent / mesh["file"]).resolve(), mesh.get("material_map", {}),
                        mesh.get("material"))
        scale = np.asarray(mesh.get("scale", 1.0), dtype=np.float64)
        shift = np.asarray(mesh.get("translate", (0.0, 0.0, 0.0)), dtype=np.float64)
        for name, faces in tris.items():
            v = np.array([f[0] for f in faces], dtype=np.float64) * scale + shift
            has_n = all(f[1] is not None for f in faces)
            n = np.array([f[1] for f in faces], dtype=np.float64) / scale if has_n else None
            if n is not None:
                n /= np.linalg.norm(n, axis=-1, keepdims=True)
            s.meshes.append(Mesh(name, v, n))
    s.camera = desc["camera"]
    s.max_depth = int(max_depth if max_depth is not None else desc["render"]["max_depth"])
    return s


def mitsuba_bsdf(m: dict) -> dict:
    if m["type"] == "fresnel":
        return {"type": "dielectric", "int_ior": float(m.get("ior", 1.4)), "ext_ior": 1.0}
    if m["type"] == "mirror":
        r = m.get("reflectance", [1.0, 1.0, 1.0])
        return {"type": "conductor", "material": "none",
                "specular_reflectance": {"type": "rgb", "value": list(r)}}
    c = m.get("color", 0.8)
    c = [c, c, c] if isinstance(c, (int, float)) else list(c)
    return {"type": "diffuse", "reflectance": {"type": "rgb", "value": c}}


def mitsuba_scene(scene: Scene, res, workdir: Path) -> dict:
    """Mitsuba's dict: the same triangles (and normals), materials, camera and depth."""
    import mitsuba as mi

    cam = scene.camera
    d = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": scene.max_depth + 2, "rr_depth": 5},
        "sensor": {
            "type": "perspective",
            "fov": float(cam.get("fov", 40.0)),
            "fov_axis": "y",
            "to_world": mi.ScalarTransform4f().look_at(
                origin=cam["position"], target=cam["look_at"], up=cam.get("up", [0, 1, 0])),
            "film": {"type": "hdrfilm", "width": res[0], "height": res[1],
                     "rfilter": {"type": "box"}},
            "sampler": {"type": "independent"},
        },
    }
    for k, mesh in enumerate(scene.meshes):
        m = scene.materials[mesh.material]
        obj = workdir / f"mesh{k}-{mesh.material}.obj"
        with obj.open("w") as f:
            for t in mesh.triangles:
                for v in t:
                    f.write(f"v {v[0]:.9g} {v[1]:.9g} {v[2]:.9g}\n")
            if mesh.normals is not None:
                for t in mesh.normals:
                    for n in t:
                        f.write(f"vn {n[0]:.9g} {n[1]:.9g} {n[2]:.9g}\n")
            for i in range(len(mesh.triangles)):
                a, b, c = 3 * i + 1, 3 * i + 2, 3 * i + 3
                if mesh.normals is not None:
                    f.write(f"f {a}//{a} {b}//{b} {c}//{c}\n")
                else:
                    f.write(f"f {a} {b} {c}\n")
        shape = {"type": "obj", "filename": str(obj), "face_normals": mesh.normals is None,
                 "bsdf": mitsuba_bsdf(m)}
        e = m.get("emission")
        if e is not None and any(x > 0 for x in e):
            shape["emitter"] = {"type": "area", "radiance": {"type": "rgb", "value": list(e)}}
        d[f"mesh{k}"] = shape
    return d


# ----------------------------------------------------------------------------- tessera
def render_tessera_levels(scene: Scene, res, levels, seed, threads, sets, workdir: Path):
    """tessera at each spp of `levels` (ascending): the first level rendered, each next one
    resumed from the previous checkpoint. Returns [(spp, image, cumulative render seconds)]."""
    exe = mc.tessera_binary()
    tag = "-".join(v.replace("=", "_") for v in sets) or "default"
    ckpt = workdir / f"tessera-{tag}-{seed}.ckpt"
    out, total = [], 0.0
    for i, spp in enumerate(levels):
        exr = workdir / f"tessera-{tag}-{seed}-{spp}.exr"
        stats = workdir / f"tessera-{tag}-{seed}-{spp}.json"
        cmd = [str(exe), "render", str(scene.path), "--frames", str(spp),
               "--threads", str(threads), "--resolution", f"{res[0]}x{res[1]}",
               "--seed", str(seed), "--set", f"engine.max_depth={scene.max_depth}",
               "--out", str(exr), "--stats", str(stats), "--quiet",
               "--checkpoint", str(ckpt), "--checkpoint-every", "100000f"]
        for s in sets:
            cmd += ["--set", s]
        if i > 0:
            cmd += ["--resume", str(ckpt)]
        subprocess.run(cmd, check=True)
        total = segment_seconds(json.loads(stats.read_text()), total)
        out.append((spp, mc.read_exr_rgb(exr), total))
    return out


def segment_seconds(stats: dict, before: float) -> float:
    """Cumulative render seconds after a segment: the stats' `seconds` counts the whole render
    when it includes the resumed part (`resumed_seconds` or larger than before), else this
    segment only."""
    s = float(stats["seconds"])
    if "resumed_seconds" in stats:
        return float(stats["resumed_seconds"]) + s
    return before + s


def cached_reference(scene_dict, sdir: Path, name: str, spp, threads, pass_spp):
    """Mitsuba's `spp`-sample reference (seed 1) of a scene, from `sdir` if an earlier run left
    it there, else rendered and saved there."""
    ref_file = sdir / f"reference-{spp}.npy"
    if ref_file.exists():
        return np.load(ref_file)
    t0 = time.perf_counter()
    ref, _ = mc.render_mitsuba(scene_dict, spp, 1, threads, pass_spp)
    np.save(ref_file, ref)
    print(f"{name}: reference in {time.perf_counter() - t0:.0f} s")
    return ref


def render_mitsuba_levels(scene_dict, levels, seed, threads, pass_spp):
    """Mitsuba at each spp of `levels`, each image rendered on its own with its own seed."""
    return [(spp, *mc.render_mitsuba(scene_dict, spp, seed + spp, threads, pass_spp))
            for spp in levels]


# ----------------------------------------------------------------------------- report
def report(name, ref, runs):
    """`runs`: label -> [(spp, image, seconds)]. Prints MRSE, ratio to Mitsuba, time to each
    of Mitsuba's MRSE levels (seconds * mrse / level: MRSE falls as 1/spp)."""
    mi_label = next(k for k in runs if k.startswith("mitsuba"))
    table = {k: [(spp, mc.mrse(img, ref), sec) for spp, img, sec in v] for k, v in runs.items()}
    print(f"\n## {name}")
    print(f"{'renderer':<28}" + "".join(f"{f'MRSE {spp}':>14}" for spp, *_ in table[mi_label])
          + "".join(f"{f'/mitsuba {spp}':>14}" for spp, *_ in table[mi_label]))
    for k, rows in table.items():
        ratios = [m / table[mi_label][i][1] for i, (_, m, _) in enumerate(rows)]
        print(f"{k:<28}" + "".join(f"{m:>14.4e}" for _, m, _ in rows)
              + "".join(f"{r:>13.3f}x" for r in ratios))
    print("time to Mitsuba's MRSE at each spp (s):")
    for k, rows in table.items():
        times = []
        for _, level, _ in table[mi_label]:
            # The run's own efficiency at its largest spp (least reference noise relative).
            spp, m, sec = rows[-1]
            times.append(sec * m / level)
        print(f"  {k:<26}" + "".join(f"{t:>12.1f}" for t in times))
    for k, rows in table.items():
        print(f"  {k:<26} seconds at " + ", ".join(f"{spp} spp {sec:.1f}" for spp, _, sec in rows))
    means = {k: float(v[-1][1].mean()) for k, v in runs.items()}
    print("mean radiance at the largest spp vs the reference "
          + ", ".join(f"{k} {m / float(ref.mean()) - 1:+.4%}" for k, m in means.items()))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", default="cornell,cornell-spheres")
    ap.add_argument("--resolution", default="256x256")
    ap.add_argument("--depth", type=int, default=65, help="bounces after the primary hit")
    ap.add_argument("--levels", default=",".join(map(str, SPP_LEVELS)))
    ap.add_argument("--reference-spp", type=int, default=16384)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--variant", default="llvm_ad_rgb")
    ap.add_argument("--pass-spp", type=int, default=512,
                    help="Mitsuba samples per render call (memory: pixels x this)")
    ap.add_argument("--workdir", default=None, help="keep images here (default: a temp dir)")
    ap.add_argument("--mitsuba-samplers", default="independent",
                    help="Mitsuba samplers to run, comma-separated (e.g. independent,ldsampler,"
                         "multijitter); ratios are to the first")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="extra tessera setting for both of its runs (repeatable), e.g. "
                         "engine.area_spread_max=1")
    args = ap.parse_args()
    res = tuple(int(x) for x in args.resolution.split("x"))
    levels = [int(x) for x in args.levels.split(",")]

    import mitsuba as mi

    if args.variant.startswith("llvm") and "DRJIT_LIBLLVM_PATH" not in os.environ:
        print("note: DRJIT_LIBLLVM_PATH is not set (see bench/README.md)", file=sys.stderr)
    mi.set_variant(args.variant)
    work = Path(args.workdir) if args.workdir else Path(tempfile.mkdtemp(prefix="tessera-spp-"))
    work.mkdir(parents=True, exist_ok=True)
    print(f"{res[0]}x{res[1]}, depth {args.depth}, {args.threads} threads, levels {levels}, "
          f"Mitsuba {args.variant} reference {args.reference_spp} spp")
    for name in args.scenes.split(","):
        scene = load_scene(ROOT / "assets/scenes" / f"{name}.toml", args.depth)
        sdir = work / name
        sdir.mkdir(exist_ok=True)
        d = mitsuba_scene(scene, res, sdir)
        ref = cached_reference(d, sdir, name, args.reference_spp, args.threads, args.pass_spp)
        runs = {
            "tessera independent": render_tessera_levels(
                scene, res, levels, 2, args.threads,
                ["engine.sampler=independent", *args.set], sdir),
            "tessera sobol": render_tessera_levels(
                scene, res, levels, 2, args.threads,
                ["engine.sampler=sobol", "jitter_sampler=sobol", *args.set], sdir),
        }
        for sampler in args.mitsuba_samplers.split(","):
            # A shallow copy with its own sensor (Mitsuba's transforms do not deep-copy).
            ds = {**d, "sensor": {**d["sensor"], "sampler": {"type": sampler}}}
            label = f"mitsuba {args.variant}" + ("" if sampler == "independent" else f" {sampler}")
            runs[label] = render_mitsuba_levels(ds, levels, 2, args.threads, args.pass_spp)
        report(name, ref, runs)


if __name__ == "__main__":
    main()
