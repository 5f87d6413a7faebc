#!/usr/bin/env python3
"""Time to equal MRSE against Mitsuba 3, as medians over alternating rounds.

One scene (default: the Cornell box), one sample count. Each round renders, in turn, tessera
with its Sobol sampler (`engine.sampler=sobol`, `jitter_sampler=sobol`), tessera with
`engine.sampler=independent`, and Mitsuba with each sampler of `--mitsuba-samplers`; the order
reverses every other round, so that the machine's drift between runs (10-25% here) falls on
every renderer alike. Every render has a fixed seed, so its MRSE is the same in every round;
only the times vary. It prints each renderer's MRSE, its median time, the time it needs to
reach the MRSE of Mitsuba's first sampler (seconds * mrse / target: MRSE falls as 1/spp), and
the ratios of tessera's times to Mitsuba's, per round and of the medians.

The reference is Mitsuba's, as in `bench/sampling.py`, whose scene translation it reuses; a
reference already in `--workdir` (from either script) is reused. A benchmark, not a test:
see bench/README.md for the set-up.
"""

import argparse
import os
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import mitsuba_cornell as mc  # noqa: E402
import sampling as sp  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default="cornell")
    ap.add_argument("--resolution", default="128x128")
    ap.add_argument("--depth", type=int, default=65, help="bounces after the primary hit")
    ap.add_argument("--spp", type=int, default=1024)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--reference-spp", type=int, default=16384)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--variant", default="llvm_ad_rgb")
    ap.add_argument("--pass-spp", type=int, default=512)
    ap.add_argument("--workdir", default=None, help="keep images here (default: a temp dir)")
    ap.add_argument("--mitsuba-samplers", default="independent,multijitter",
                    help="comma-separated; times are to the first one's MRSE")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="extra tessera setting for both of its renderers (repeatable)")
    args = ap.parse_args()
    res = tuple(int(x) for x in args.resolution.split("x"))

    import mitsuba as mi

    if args.variant.startswith("llvm") and "DRJIT_LIBLLVM_PATH" not in os.environ:
        print("note: DRJIT_LIBLLVM_PATH is not set (see bench/README.md)", file=sys.stderr)
    mi.set_variant(args.variant)
    work = Path(args.workdir) if args.workdir else Path(tempfile.mkdtemp(prefix="tessera-rounds-"))
    sdir = work / args.scene
    sdir.mkdir(parents=True, exist_ok=True)
    scene = sp.load_scene(ROOT / "assets/scenes" / f"{args.scene}.toml", args.depth)
    d = sp.mitsuba_scene(scene, res, sdir)
    ref = sp.cached_reference(d, sdir, args.scene, args.reference_spp, args.threads,
                              args.pass_spp)

    def mitsuba(sampler):
        ds = {**d, "sensor": {**d["sensor"], "sampler": {"type": sampler}}}
        return lambda: mc.render_mitsuba(ds, args.spp, 2, args.threads, args.pass_spp)

    samplers = args.mitsuba_samplers.split(",")
    runs = {
        "tessera sobol": lambda: mc.render_tessera(
            scene, res, args.spp, 2, args.threads, sdir,
            ["engine.sampler=sobol", "jitter_sampler=sobol", *args.set], "rounds-sobol"),
        "tessera independent": lambda: mc.render_tessera(
            scene, res, args.spp, 2, args.threads, sdir,
            ["engine.sampler=independent", *args.set], "rounds-independent"),
        **{f"mitsuba {s}": mitsuba(s) for s in samplers},
    }
    print(f"{args.scene} {res[0]}x{res[1]}, depth {args.depth}, {args.spp} spp, "
          f"{args.threads} threads, {args.rounds} rounds, Mitsuba {args.variant}")
    times = {k: [] for k in runs}
    mrse = {}
    for r in range(args.rounds):
        order = list(runs) if r % 2 == 0 else list(reversed(runs))
        for k in order:
            img, seconds = runs[k]()
            times[k].append(seconds)
            mrse[k] = mc.mrse(img, ref)
        print(f"round {r}: " + ", ".join(f"{k} {times[k][-1]:.2f} s" for k in runs), flush=True)

    first = f"mitsuba {samplers[0]}"
    target = mrse[first]
    median = {k: statistics.median(v) for k, v in times.items()}
    to_target = {k: median[k] * mrse[k] / target for k in runs}
    for k in runs:
        print(f"{k:<24} MRSE {mrse[k]:.4e}  median {median[k]:6.2f} s "
              f"(min {min(times[k]):.2f}, max {max(times[k]):.2f})  "
              f"time to MRSE {target:.3e}: {to_target[k]:.2f} s")
    for ours in ("tessera sobol", "tessera independent"):
        for s in samplers:
            theirs = f"mitsuba {s}"
            per_round = [times[theirs][i] * mrse[theirs] / (times[ours][i] * mrse[ours])
                         for i in range(args.rounds)]
            print(f"{ours} against {theirs}: {to_target[theirs] / to_target[ours]:.2f}x "
                  f"(medians; rounds " + ", ".join(f"{x:.2f}" for x in per_round) + ")")


if __name__ == "__main__":
    main()
