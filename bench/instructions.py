#!/usr/bin/env python3
"""Instructions and branch mispredictions per ray of tessera's traversal and Embree's, counted
by valgrind (callgrind with its branch simulator) on the rays of `tessera bench rays`.

The counts do not move from run to run, where the timings of a shared machine move by 5-10%:
use them to compare two builds of the traversal. They are a model, not a timing: callgrind
counts instructions and simulates a branch predictor, but not cache misses or the latency of
dependent instructions, so a build with fewer instructions can gain less than the count says
(check with `tessera bench rays` before believing a gain). Under valgrind Embree runs its AVX2
code (valgrind has no AVX-512).

    sudo apt-get install valgrind libembree-dev
    cargo build --release -p tessera --features embree
    python3 bench/instructions.py                      # the 1/16-size dragon, 256x256 rays
    python3 bench/instructions.py --binary old/tessera --sets primary,incoherent

One line per query and set (on the primary set, closest hits one ray at a time and as the 2x2
packs renders trace):
    primary closest         tessera 600.3 instr/ray 5.49 mispredicted/ray | embree 490.7 4.59 | est 0.82x
    primary closest (packs) tessera 560.2 instr/ray 4.26 mispredicted/ray | embree 490.7 4.59 | est 0.91x
`est` is Embree's estimated cycles over tessera's, with instructions at two per cycle and 15
cycles per misprediction.
"""

import argparse
import os
import re
import subprocess
import sys
import tempfile

# Inclusive cost of each query: tessera's entry points (one per SIMD level the CPU runs
# here: AVX2 under valgrind) and Embree's API calls.
FUNCTIONS = {
    ("closest", "tessera"): "tessera::engine::bvh::x86::closest_avx2",
    ("occlusion", "tessera"): "tessera::engine::bvh::x86::occluded_avx2",
    # The primary set is also traced as 2x2 packs (`Accel::closest_pack`).
    ("closest (packs)", "tessera"): "tessera::engine::bvh::x86::closest_pack_avx2",
    ("closest", "embree"): "rtcIntersect1",
    ("closest (packs)", "embree"): "rtcIntersect1",
    ("occlusion", "embree"): "rtcOccluded1",
}


def inclusive_costs(profile):
    """Inclusive (instructions, mispredicted conditional branches) per function name."""
    out = subprocess.run(
        ["callgrind_annotate", "--inclusive=yes", "--threshold=100", profile],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    costs = {}
    for line in out.splitlines():
        if "=>" in line or "[" not in line:
            continue
        numbers = [int(x.replace(",", "")) for x in re.findall(r"(?<![(\d.])(\d[\d,]*)(?= \()", line)]
        if len(numbers) < 3:
            continue
        name = line.split("[")[0].split()[-1].split(":")[-1]
        # Several monomorphisations (prefetching or not) share a name: add them up.
        ir, mispredicted = costs.get(name, (0, 0))
        costs[name] = (ir + numbers[0], mispredicted + numbers[2])
    return costs


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.dirname(here)
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--binary", default=os.path.join(root, "target/release/tessera"))
    p.add_argument("--scene", default=os.path.join(root, "assets/meshes/dragon_vrip_res2.ply.gz"))
    p.add_argument("--resolution", default="256x256")
    # Not the bounce set: recording it traces the primary rays, which would count as well.
    p.add_argument("--sets", default="primary", help="comma-separated: primary, incoherent")
    a = p.parse_args()
    w, h = (int(x) for x in a.resolution.split("x"))
    rays = w * h
    for tool in ("valgrind", "callgrind_annotate"):
        if subprocess.run(["which", tool], capture_output=True).returncode != 0:
            sys.exit(f"error: {tool} not found (sudo apt-get install valgrind)")
    if not os.path.exists(a.binary):
        sys.exit(f"error: {a.binary}: no such file (cargo build --release -p tessera --features embree)")
    for ray_set in a.sets.split(","):
        if ray_set not in ("primary", "incoherent"):
            sys.exit(f"error: --sets: {ray_set!r} is not primary or incoherent")
        with tempfile.TemporaryDirectory() as tmp:
            profile = os.path.join(tmp, "callgrind.out")
            run = subprocess.run(
                ["valgrind", "--tool=callgrind", "--branch-sim=yes", f"--callgrind-out-file={profile}",
                 a.binary, "bench", "rays", a.scene, "--resolution", a.resolution,
                 "--threads", "1", "--repeats", "1", "--sets", ray_set],
                capture_output=True,
                text=True,
            )
            if run.returncode != 0:
                sys.exit(f"error: {a.binary} bench rays failed:\n{run.stderr[-2000:]}")
            if "embree" not in run.stdout:
                sys.exit(f"error: {a.binary} was built without `--features embree`")
            costs = inclusive_costs(profile)
        # Each query runs once (one repeat) on every ray of the set.
        n = rays
        queries = ("closest", "closest (packs)", "occlusion") if ray_set == "primary" else ("closest", "occlusion")
        for query in queries:
            t = costs.get(FUNCTIONS[(query, "tessera")].split("::")[-1])
            e = costs.get(FUNCTIONS[(query, "embree")])
            if t is None or e is None:
                sys.exit(f"error: no cost for the {query} query in the profile")
            est = lambda c: c[0] / n / 2 + 15 * c[1] / n
            print(
                f"{ray_set} {query:15s} tessera {t[0] / n:6.1f} instr/ray {t[1] / n:5.2f} mispredicted/ray"
                f" | embree {e[0] / n:6.1f} {e[1] / n:5.2f} | est {est(e) / est(t):.2f}x"
            )


if __name__ == "__main__":
    main()
