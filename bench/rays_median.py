#!/usr/bin/env python3
"""`tessera bench rays` run several times in fresh processes, with the median of each ratio.

On a shared virtual machine one run's ratios move by up to 0.2 (tessera 0.76x one run, 0.99x
the next, on the same binary), and the spread is between processes rather than within one:
`bench rays` already interleaves tessera and Embree and takes the median of its repeats. The
median over processes is the figure to quote.

    cargo build --release -p tessera --features embree
    python3 bench/rays_median.py assets/meshes/dragon_vrip.ply.gz --runs 7 -- --threads 1,2 --repeats 7

Everything after `--` goes to `tessera bench rays`. Prints, per line of its output that
carries a ratio, the median, the lowest and the highest over the runs:

    primary closest 1T: median 0.93x (0.79x-1.00x, 7 runs)
"""

import argparse
import os
import re
import statistics
import subprocess
import sys


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.dirname(here)
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("scene")
    p.add_argument("--binary", default=os.path.join(root, "target/release/tessera"))
    p.add_argument("--runs", type=int, default=7)
    argv = sys.argv[1:]
    rest = argv[argv.index("--") + 1 :] if "--" in argv else []
    a = p.parse_args(argv[: argv.index("--")] if "--" in argv else argv)
    if a.runs < 1:
        sys.exit("error: --runs: must be at least 1")
    if not os.path.exists(a.binary):
        sys.exit(f"error: {a.binary}: no such file (cargo build --release -p tessera --features embree)")
    ratios = {}
    order = []
    for _ in range(a.runs):
        run = subprocess.run(
            [a.binary, "bench", "rays", a.scene, *rest], capture_output=True, text=True
        )
        if run.returncode != 0:
            sys.exit(f"error: {a.binary} bench rays failed:\n{run.stderr[-2000:]}")
        last = "?"
        for line in run.stdout.splitlines():
            # "primary closest 1T: tessera 6.9 Mrays/s, embree 7.4 Mrays/s, ratio 0.93x" and,
            # below such lines, "    tessera one ray at a time: 5.5 Mrays/s (0.80x tessera's
            # rate above); ...", which is keyed by the query and thread count above it.
            main = re.match(r"^(\S.*?): tessera .* ratio ([\d.]+)x$", line)
            sub = re.match(r"^\s+(tessera [^:]+): [\d.]+ Mrays/s \(([\d.]+)x", line)
            if main:
                key, value = main.group(1), main.group(2)
                last = key.replace(" (embree16)", "")
            elif sub:
                key, value = f"    {last}, {sub.group(1)} / tessera", sub.group(2)
            else:
                continue
            if key not in ratios:
                ratios[key] = []
                order.append(key)
            ratios[key].append(float(value))
    if not ratios:
        sys.exit("error: no ratio in the output (built without `--features embree`?)")
    for key in order:
        v = ratios[key]
        print(f"{key}: median {statistics.median(v):.2f}x ({min(v):.2f}x-{max(v):.2f}x, {len(v)} runs)")


if __name__ == "__main__":
    main()
