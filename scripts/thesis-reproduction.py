#!/usr/bin/env python3
"""Regenerates docs/thesis-reproduction.md: the thesis's section 9 tables beside tessera's.

Usage (from anywhere; needs the Rust toolchain and Python 3, nothing else):

    scripts/thesis-reproduction.py            # build, run what is missing, write the document
    scripts/thesis-reproduction.py --force    # run every experiment again
    scripts/thesis-reproduction.py --only 922-bunny-shadow,91-dragon-white

Every figure in the document comes from a `tessera ab` run that this script starts; the runs
go to target/thesis-reproduction/<name>/ (report.md, CSVs, PNGs, and command.txt with the exact
command line), and the document and its images (docs/thesis/) are written from their CSVs. A
run whose report exists is reused unless --force is given, so an interrupted regeneration
resumes. Timings need an otherwise idle machine: the runs are sequential and each one's
threads are all the work there is.
"""

import argparse
import csv
import datetime
import math
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "target" / "thesis-reproduction"
DOC = ROOT / "docs" / "thesis-reproduction.md"
IMG = ROOT / "docs" / "thesis"
TESSERA = ROOT / "target" / "release" / "tessera"

# The thesis's own figures (section 9.2.1, tables beside Abb. 18 and Abb. 29; seconds at
# 512x512 on an Intel i5 460M, 2 cores / 4 threads). "mit Environment Map" is the gold Buddha,
# "ohne" the Phong Buddha on white; the thesis has no 100-frame figure for the latter.
THESIS_921 = {
    "armadillo-gold-env": {
        1: {100: (230.077, 227.8), 300: (682.364, 676.683), 1000: (2262.2, 2030.39)},
        4: {100: (90.4136, 90.8656), 300: (271.31, 263.696), 1000: (918.274, 723.119)},
    },
    "armadillo-phong-white": {
        1: {300: (65.3138, 44.5915), 1000: (215.68, 85.7829)},
        4: {300: (24.549, 16.297), 1000: (86.945, 32.049)},
    },
}
# Section 9.2.2 (Abb. 30-33): about 20 million rays, 1 thread: (frames, seconds) per chain.
THESIS_922 = {
    "bunny-diffuse-env": {"stock": (77, 11.139), "adaptive": (98, 15.167)},
    "bunny-shadow": {"stock": (77, 1.52), "adaptive": (116, 3.611)},
}
# Section 9.1: the three settings (epsilon, n, n_eps) of Abb. 9-17.
SWEEP = "0.1:3:1,0.001:5:5,0.0001:5:50"
SWEEP_FIGURES = {
    "dragon-white": "Abb. 9, 10, 11",
    "dragon-env": "Abb. 12, 13, 14",
    "dragon-phong-env": "Abb. 15, 16, 17",
}

FRAMES_921 = [100, 300, 1000]


def scene(name):
    return str(ROOT / "assets" / "scenes" / f"{name}.toml")


# name -> tessera ab arguments (after the scene). Thesis parameters 1e-4/5/50 throughout (the
# adaptive chain's defaults), never tuned per scene.
EXPERIMENTS = {}
for s in ["armadillo-phong-white", "armadillo-gold-env"]:
    EXPERIMENTS[f"921-{s}"] = [scene(s), "--frames", "100,300,1000", "--threads", "1,2",
                               "--sections", "times,aovs"]
for s in ["bunny-diffuse-env", "bunny-shadow"]:
    EXPERIMENTS[f"922-{s}"] = [scene(s), "--sections", "equal-rays", "--threads", "1",
                               "--equal-rays", "20000000", "--reference-spp", "1024"]
for s in SWEEP_FIGURES:
    EXPERIMENTS[f"91-{s}"] = [scene(s), "--sections", "sweep", "--threads", "2",
                              "--frames", "500", "--sweep", SWEEP, "--reference-spp", "512"]
# Issue 5's path-traced A/B, kept beside the thesis's ray-traced one: where the thesis's
# criterion cannot pay.
EXPERIMENTS["path-armadillo-phong-white"] = [
    scene("armadillo-phong-white"), "--set", "integrator=path", "--frames", "100,300,1000",
    "--threads", "2", "--resolution", "256x256", "--sections", "times,errors",
    "--reference-spp", "1024"]


def sh(cmd, **kw):
    return subprocess.run(cmd, check=True, text=True, **kw)


def run_experiments(names, force):
    sh(["cargo", "build", "--release", "--workspace", "--quiet"], cwd=ROOT)
    for name in names:
        out = OUT / name
        if (out / "report.md").exists() and not force:
            print(f"{name}: reusing {out}", file=sys.stderr)
            continue
        if out.exists():
            shutil.rmtree(out)
        out.mkdir(parents=True)
        cmd = [str(TESSERA), "ab", *EXPERIMENTS[name], "--report", str(out)]
        print(f"{name}: {' '.join(cmd)}", file=sys.stderr)
        t0 = time.time()
        sh(cmd, cwd=ROOT)
        shown = " ".join(Path(c).relative_to(ROOT).as_posix() if c.startswith(str(ROOT)) else c
                         for c in cmd)
        (out / "command.txt").write_text(f"{shown}\n{time.time() - t0:.0f} s wall\n")


def rows(name, file):
    with open(OUT / name / file, newline="") as f:
        return list(csv.DictReader(f))


def command(name):
    return (OUT / name / "command.txt").read_text().splitlines()[0]


def image(name, file, as_name):
    IMG.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(OUT / name / file, IMG / as_name)
    return f"thesis/{as_name}"


def machine():
    model = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cores = len([l for l in Path("/proc/cpuinfo").read_text().splitlines()
                 if l.startswith("processor")]) if Path("/proc/cpuinfo").exists() else "?"
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, text=True,
                            capture_output=True).stdout.strip() or "unknown"
    return model, cores, commit


def section_of(md, heading):
    """The lines of report.md from `heading` to the next `## ` heading."""
    lines = md.splitlines()
    out, on = [], False
    for l in lines:
        if l.startswith("## "):
            on = l.startswith(heading)
            continue
        if on and not l.startswith("!["):
            out.append(l)
    return "\n".join(out).strip()


def fmt(x, digits=2):
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def write_doc():
    model, cores, commit = machine()
    today = datetime.date.today().isoformat()
    md = []
    w = md.append
    w("# The thesis reproduced: section 9 of \"Adaptives Sampling Plug-In für RenderGin\" "
      "beside tessera\n")
    w(f"Generated by `scripts/thesis-reproduction.py` on {today}, tessera commit {commit}, on "
      f"{model} ({cores} logical cores), {platform.system()} {platform.release()}. Every "
      "tessera figure below comes from the `tessera ab` command printed with it; the thesis's "
      "figures are its own (Intel i5 460M, 2 cores / 4 threads, 512x512). The thesis's "
      "4-thread runs used 2 cores with hyper-threading, so they stand beside tessera's "
      "2-thread runs on 2 cores. Adaptive parameters are the thesis's epsilon = 1e-4, n = 5, "
      "n_eps = 50 everywhere except the parameter study, never tuned per scene. The thesis's "
      "scenes are ray traced (`integrator = \"whitted\"`) as RenderGin was; section 11 of the "
      "thesis leaves path tracing out of its scope.\n")

    # 9.2.1
    w("## 9.2.1 Frames vs time\n")
    w("Stock (RenderGin's chain) and adaptive render the same frames; the speed-up is stock "
      "seconds over adaptive seconds. The thesis's Buddha is tessera's armadillo.\n")
    summary = {}
    for s, label in [("armadillo-phong-white", "Phong on white (thesis: Phong Buddha, white "
                      "background, Abb. 24-28)"),
                     ("armadillo-gold-env", "gold in an environment map (thesis: "
                      "Torrance-Sparrow gold Buddha with environment map, Abb. 19-23)")]:
        name = f"921-{s}"
        w(f"### `{s}`: {label}\n")
        w(f"`{command(name)}`\n")
        w("| threads (thesis) | frames | thesis RenderGin (s) | thesis adaptive (s) | thesis "
          "speed-up | tessera stock (s) | tessera adaptive (s) | tessera speed-up |")
        w("|---|---|---|---|---|---|---|---|")
        data = rows(name, "frames_time.csv")
        for ours, theirs in [(1, 1), (2, 4)]:
            for f in FRAMES_921:
                r = next((r for r in data if int(r["threads"]) == ours and int(r["frames"]) == f),
                         None)
                a = float(r["stock_s"]) if r else None
                b = float(r["adaptive_s"]) if r else None
                t = THESIS_921[s][theirs].get(f)
                ta, tb = (t if t else (None, None))
                sp_t = ta / tb if t else None
                sp_o = a / b if a and b else None
                summary[(s, ours, f)] = sp_o
                w(f"| {ours} ({theirs}) | {f} | {fmt(ta)} | {fmt(tb)} | "
                  f"{fmt(sp_t) + 'x' if sp_t else '–'} | {fmt(a)} | {fmt(b)} | "
                  f"**{fmt(sp_o)}x** |")
        w("")
        imgs = [image(name, "frames_stock_1t.png", f"921-{s}-stock.png"),
                image(name, "frames_adaptive_1t.png", f"921-{s}-adaptive.png"),
                image(name, "heatmap.png", f"921-{s}-heatmap.png"),
                image(name, "diff.png", f"921-{s}-diff.png")]
        w(f"![stock, 1000 frames]({imgs[0]}) ![adaptive, 1000 frames]({imgs[1]}) "
          f"![samples per pixel (blue few, red most)]({imgs[2]}) "
          f"![difference to the old image x100 (Abb. 34)]({imgs[3]})\n")
        w("Left to right: stock after 1000 frames, adaptive after 1000 frames, the adaptive "
          "samples per pixel (blue few, red most), |image - old image| x 100 (thesis Abb. 34).\n")

    # Targets.
    w("### Targets\n")
    pw1 = summary.get(("armadillo-phong-white", 1, 1000))
    pw2 = summary.get(("armadillo-phong-white", 2, 1000))
    env = [summary.get(("armadillo-gold-env", t, f)) for t in (1, 2) for f in FRAMES_921]
    env = [x for x in env if x]
    env1000 = [summary.get(("armadillo-gold-env", t, 1000)) for t in (1, 2)]
    verdict = lambda ok: "reached" if ok else "**missed**"
    w("| target | tessera | |")
    w("|---|---|---|")
    w(f"| `armadillo-phong-white`, 1000 frames, 1 thread: at least 2.51x | {fmt(pw1)}x | "
      f"{verdict(pw1 and pw1 >= 2.51)} |")
    w(f"| `armadillo-phong-white`, 1000 frames, 2 threads: at least 2.72x | {fmt(pw2)}x | "
      f"{verdict(pw2 and pw2 >= 2.72)} |")
    w(f"| env-map scene, 1000 frames: at least 1.11x | {' / '.join(fmt(x) + 'x' for x in env1000 if x)} "
      f"(1 / 2 threads) | {verdict(all(x and x >= 1.11 for x in env1000))} |")
    w(f"| env-map scene never slower than stock (all frame counts and threads) | lowest "
      f"{fmt(min(env)) if env else '–'}x | {verdict(env and min(env) >= 1.0)} |")
    eq = {}
    for s in THESIS_922:
        d = {r["chain"]: r for r in rows(f"922-{s}", "equal_rays.csv")}
        eq[s] = d
    for s, d in eq.items():
        a, b = float(d["stock"]["mrse"]), float(d["adaptive"]["mrse"])
        w(f"| equal rays, `{s}`: adaptive MRSE below stock's | {b:.3e} vs {a:.3e} "
          f"({b / a:.2f}x) | {verdict(b < a)} |")
    w("")

    # 9.2.2
    w("## 9.2.2 Equal primary rays\n")
    w("Both chains until 20 million primary rays at 512x512 (about 76 per pixel), 1 thread, as "
      "in the thesis. MRSE = mean over pixels and channels of (v - r)^2 / (r + 0.01)^2 against "
      "a 1024-sample stock reference rendered with another seed. The thesis gives no error "
      "figure, only that the adaptive image is less noisy in homogeneous regions and in the "
      "diffuse shadow.\n")
    for s, label in [("bunny-diffuse-env", "a diffuse statue in an environment map (Abb. 30/31)"),
                     ("bunny-shadow", "a scene with a shadow (Abb. 32/33)")]:
        name = f"922-{s}"
        w(f"### `{s}`: {label}\n")
        w(f"`{command(name)}`\n")
        w("| chain | thesis frames | thesis time (s) | tessera primary rays | tessera frames | "
          "tessera time (s) | tessera MRSE |")
        w("|---|---|---|---|---|---|---|")
        for chain in ["stock", "adaptive"]:
            r = eq[s][chain]
            tf, tt = THESIS_922[s][chain]
            w(f"| {chain} | {tf} | {tt} | {r['primary_rays']} | {r['frames']} | "
              f"{float(r['seconds']):.2f} | {float(r['mrse']):.3e} |")
        w("")
        imgs = [image(name, "equal_rays_stock.png", f"922-{s}-stock.png"),
                image(name, "equal_rays_adaptive.png", f"922-{s}-adaptive.png"),
                image(name, "reference.png", f"922-{s}-reference.png")]
        w(f"![stock]({imgs[0]}) ![adaptive]({imgs[1]}) ![reference]({imgs[2]})\n")
        w("Left to right: stock, adaptive (both at 20 M primary rays), the reference.\n")

    # 9.1
    w("## 9.1 The parameter study\n")
    w("The thesis's three settings on the three dragon scenes, each run until no pixel is "
      "active or 500 frames (the thesis stopped at one hour), 2 threads. The thesis reports "
      "no frame counts or times here, only that the third setting had not converged after an "
      "hour on the environment-map dragons (Abb. 14, 17), and judges the images: setting 1 "
      "noisy with dark salt-and-pepper pixels stopped too early, setting 2 acceptable, "
      "setting 3 flawless.\n")
    for s, figs in SWEEP_FIGURES.items():
        name = f"91-{s}"
        w(f"### `{s}` ({figs})\n")
        w(f"`{command(name)}`\n")
        w("| epsilon | n | n_eps | frames | time (s) | primary rays | MRSE | converged |")
        w("|---|---|---|---|---|---|---|---|")
        for r in rows(name, "sweep.csv"):
            w(f"| {r['epsilon']} | {r['n']} | {r['n_eps']} | {r['frames']} | "
              f"{float(r['seconds']):.2f} | {r['primary_rays']} | {float(r['mrse']):.3e} | "
              f"{r['converged']} |")
        w("")
        imgs = [image(name, f"sweep_{i}.png", f"91-{s}-{i}.png") for i in range(3)]
        w(" ".join(f"![setting {i + 1}]({p})" for i, p in enumerate(imgs)) + "\n")

    # Path tracing.
    name = "path-armadillo-phong-white"
    w("## Beyond the thesis: the same criterion under path tracing\n")
    w("Issue 5's comparison, kept beside the ray-traced one: `armadillo-phong-white` path "
      "traced at 256x256. A path-traced pixel's mean keeps changing by about sigma / f per "
      "frame, so the thesis's criterion (stop when the mean changes by less than epsilon for "
      "n_eps frames) stops few object pixels. This is the case an error-driven criterion is "
      "for.\n")
    w(f"`{command(name)}`\n")
    w("| threads | frames | stock (s) | adaptive (s) | speed-up |")
    w("|---|---|---|---|---|")
    for r in rows(name, "frames_time.csv"):
        a, b = float(r["stock_s"]), float(r["adaptive_s"])
        w(f"| {r['threads']} | {r['frames']} | {a:.2f} | {b:.2f} | {a / b:.2f}x |")
    w("")
    acc = section_of((OUT / name / "report.md").read_text(), "## 2.")
    w("Accuracy against a 1024-sample stock reference (from the run's report):\n")
    w(acc + "\n")

    # Why the figures differ: the figures behind each reason come from the runs above.
    def late_cost(times, stock1000):
        """Seconds per adaptive frame between frames 300 and 1000, over a stock frame's."""
        return (times[1000] - times[300]) / 700 / (stock1000 / 1000)

    def active_at_end(name, threads):
        last = [r for r in rows(name, "active.csv") if int(r["threads"]) == threads][-1]
        return float(last["active_fraction"])

    ft = {int(r["frames"]): r for r in rows("921-armadillo-phong-white", "frames_time.csv")
          if int(r["threads"]) == 1}
    ours_late = late_cost({f: float(r["adaptive_s"]) for f, r in ft.items()},
                          float(ft[1000]["stock_s"]))
    th = THESIS_921["armadillo-phong-white"][1]
    thesis_late = late_cost({300: th[300][1], 1000: th[1000][1]}, th[1000][0])
    white_active = active_at_end("921-armadillo-phong-white", 1)
    gold_active = active_at_end("921-armadillo-gold-env", 1)
    w("## Where tessera differs from the thesis, and why\n")
    w(f"- **Per-pixel cost structure.** Once most pixels have stopped, an adaptive frame "
      f"still costs the evaluation of every pixel, the NULL rays of the stopped ones and the "
      f"work of the active ones. On the Phong scene, 1 thread, an adaptive frame between "
      f"frames 300 and 1000 costs {ours_late:.0%} of a stock frame in tessera and "
      f"{thesis_late:.0%} in the thesis (from the tables above), with "
      f"{white_active:.1%} of the pixels still active at frame 1000. tessera's converged "
      f"pixels are cheaper to carry, so its speed-up at 1000 frames is above the thesis's; the "
      f"same structure makes both grow with the frame count, since stock frames cost the same "
      f"throughout.\n"
      f"- **Background cost.** The white background is most of the image; its pixels converge "
      f"after the first n_eps = 50 frames, because only the anti-aliasing jitter at the "
      f"silhouette changes them. The speed-up at 100 frames is therefore already above 1 "
      f"(the thesis gives no 100-frame figure for this scene).\n"
      f"- **One light per frame.** As in RenderGin each frame samples one light (thesis 6.2), "
      f"and the env-map scene's one light is the environment, importance-sampled. Its object "
      f"pixels keep their Monte Carlo noise, which under epsilon = 1e-4 never settles within "
      f"1000 frames: {gold_active:.1%} of the pixels (the object and its noisy neighbours) "
      f"are still active at frame 1000, against {white_active:.1%} on the white scene with "
      f"the same mesh and camera. Only the background stops, so the speed-up stays small, as "
      f"in the thesis (1.11x at 1000 frames on 1 thread there).\n"
      f"- **Hardware.** The thesis's 4 threads ran on 2 hyper-threaded cores; tessera's 2 "
      f"threads run on 2 cores of a virtual machine. Absolute seconds are not comparable "
      f"(different CPU, and the armadillo stands in for the Buddha); the ratios are.\n")
    DOC.write_text("\n".join(md))
    print(f"wrote {DOC}", file=sys.stderr)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--force", action="store_true", help="run every experiment again")
    p.add_argument("--only", help="comma-separated experiment names to (re)run")
    p.add_argument("--no-doc", action="store_true", help="run, but do not write the document")
    a = p.parse_args()
    names = list(EXPERIMENTS)
    force = a.force
    if a.only:
        names = a.only.split(",")
        bad = [n for n in names if n not in EXPERIMENTS]
        if bad:
            sys.exit(f"--only: unknown experiment {bad[0]} (known: {', '.join(EXPERIMENTS)})")
        force = True
    run_experiments(names, force)
    if not a.no_doc:
        write_doc()


if __name__ == "__main__":
    main()
