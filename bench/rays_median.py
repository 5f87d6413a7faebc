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

To compare builds (before and after a change), give `--binary` once per build. Each run then
starts one process of every binary, in an order that alternates from one run to the next (the
process started first in a round measured slower), and the medians are printed per binary:

    python3 bench/rays_median.py assets/meshes/dragon_vrip.ply.gz --runs 8 \
        --binary old/tessera --binary target/release/tessera -- --threads 1 --repeats 4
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
    p.add_argument("--binary", action="append", help="tessera binary (repeat to compare builds)")
    p.add_argument("--runs", type=int, default=7)
    argv = sys.argv[1:]
    rest = argv[argv.index("--") + 1 :] if "--" in argv else []
    a = p.parse_args(argv[: argv.index("--")] if "--" in argv else argv)
    if a.runs < 1:
        sys.exit("error: --runs: must be at least 1")
    binaries = a.binary or [os.path.join(root, "target/release/tessera")]
    for b in binaries:
        if not os.path.exists(b):
            sys.exit(f"error: {b}: no such file (cargo build --release -p tessera --features embree)")
    ratios = {b: {} for b in binaries}
    order = []
    for i in range(a.runs):
        for b in binaries if i % 2 == 0 else binaries[::-1]:
            collect(b, a.scene, rest, ratios[b], order)
    if not order:
        sys.exit("error: no ratio in the output (built without `--features embree`?)")
    for key in order:
        for b in binaries:
            v = ratios[b].get(key, [])
            if not v:
                continue
            label = f" [{b}]" if len(binaries) > 1 else ""
            print(f"{key}{label}: median {statistics.median(v):.2f}x ({min(v):.2f}x-{max(v):.2f}x, {len(v)} runs)")


def collect(binary, scene, rest, ratios, order):
    """Runs `binary bench rays` once and appends each ratio it prints to `ratios[key]`."""
    run = subprocess.run([binary, "bench", "rays", scene, *rest], capture_output=True, text=True)
    if run.returncode != 0:
        sys.exit(f"error: {binary} bench rays failed:\n{run.stderr[-2000:]}")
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
        if key not in order:
            order.append(key)
        ratios.setdefault(key, []).append(float(value))


if __name__ == "__main__":
    main()
