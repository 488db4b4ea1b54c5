#!/usr/bin/env python3
"""Pair-loop throughput of the 3D Sedov case, every method, in the units of SPH-EXA's figures.

Each run is a separate `csph run` process (so its peak resident set is its own), on one core,
repetitions outermost so that a slow spell of the shared machine hits every method alike.
From each run's summary.json (the single-cell driver's stepping loop):

  particle-steps / CPU-s   N * steps / on-CPU seconds of the stepping loop's thread
  neighbours               2 * interactions / (N * force passes): partners inside the
                           kernel support (the list also holds the pairs in the skin)
  pair interactions / s    particle-steps / CPU-s * neighbours (SPH-EXA's convention:
                           each particle's interactions, so a pair counts twice)
  bytes / particle         peak RSS up to the end of the loop / N; and the marginal bytes
                           per particle between two sizes (the process's fixed part out)
  phases                   the loop's wall time per phase (drift, state, neighbours,
                           prepass, forces, kick)

`--compare OLD_BIN` runs a second binary (e.g. the previous commit's) alternately with the
first, so that the two are measured side by side in one run; `--threads` adds the runtime
with 2 cells on 1 and on 2 worker threads (the 2-thread speed-up, wall clock).

  python3 bench/pair_throughput.py [--reps 5] [--compare /path/to/old/csph] [--threads]
"""

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile

METHODS = {
    "sph": ["method.scheme=sph"],
    "csph-acoustic-o1": ["method.scheme=csph", "method.riemann=acoustic", "method.order=1"],
    "csph-acoustic-o2": ["method.scheme=csph", "method.riemann=acoustic", "method.order=2"],
    "csph-hllc-o2": ["method.scheme=csph", "method.riemann=hllc", "method.order=2"],
}
PHASES = ["drift", "state", "neighbours", "prepass", "forces", "kick"]


def run_once(binary, scene, sets, extra_args, workdir):
    out = os.path.join(workdir, "run")
    if os.path.exists(out):
        shutil.rmtree(out)
    cmd = [binary, "run", scene, "--quiet", "--out", out]
    for s in sets:
        cmd += ["--set", s]
    cmd += extra_args
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    err = proc.stderr.read().decode(errors="replace")
    proc.stderr.close()
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{err[-2000:]}")
    with open(os.path.join(out, "summary.json")) as f:
        s = json.load(f)
    s["_maxrss_bytes"] = usage.ru_maxrss * 1024
    return s


def row_of(label, method, rep, s):
    n, steps = s["n_particles"], s["steps"]
    ex = s.get("extra", s)
    r = {"binary": label, "method": method, "rep": rep, "n": n, "steps": steps, "wall_s": s["wall_s"]}
    cpu = ex.get("loop_cpu_s")
    r["cpu_s"] = cpu if cpu is not None else s["wall_s"]
    r["wait_s"] = ex.get("loop_wait_s", 0.0)
    inter = ex.get("interactions")
    passes = steps + 1  # the first force pass is the set-up's
    r["neighbours"] = 2.0 * inter / (n * passes) if inter else float("nan")
    listed = ex.get("listed_pairs")
    r["list_neighbours"] = 2.0 * listed / (n * passes) if listed else float("nan")
    r["rebuilds"] = ex.get("rebuilds", 0)
    r["ps_per_cpu_s"] = n * steps / r["cpu_s"]
    r["ps_per_wall_s"] = n * steps / s["wall_s"]
    r["pairs_per_s"] = r["ps_per_cpu_s"] * r["neighbours"]
    rss = ex.get("peak_rss_bytes", s["_maxrss_bytes"])
    r["peak_rss"] = rss
    r["bytes_per_particle"] = rss / n
    ph = ex.get("phase_s", {})
    for p in PHASES:
        r["phase_" + p] = ph.get(p, float("nan"))
    return r


def med(rows, key):
    vals = [r[key] for r in rows if r[key] == r[key]]
    return statistics.median(vals) if vals else float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.dirname(here)
    ap.add_argument("--bin", default=os.path.join(root, "target", "release", "csph"))
    ap.add_argument("--compare", default=None, help="a second binary, run alternately (label 'before')")
    ap.add_argument("--scene", default=os.path.join(root, "inputs", "sedov3d.toml"))
    ap.add_argument("--spacing", type=float, default=0.02, help="0.02: 50^3 = 125 000 particles")
    ap.add_argument("--small-spacing", type=float, default=0.025, help="second size for the marginal bytes")
    ap.add_argument("--t-end", type=float, default=0.0015)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--threads", action="store_true", help="also the runtime on 2 cells, 1 and 2 threads")
    ap.add_argument("--csv", default=os.path.join(here, "results", "pair_throughput.csv"))
    args = ap.parse_args()

    methods = [m for m in args.methods.split(",") if m]
    bins = [("after", args.bin)] + ([("before", args.compare)] if args.compare else [])
    base = lambda sp: [
        f"lattice.spacing={sp}",
        f"energy_injections[0].radius={2.5 * sp}",
        f"t_end={args.t_end}",
    ]
    rows, small, threads = [], [], []
    work = tempfile.mkdtemp(prefix="pair_throughput_")
    try:
        for rep in range(args.reps):
            for m in methods:
                for label, b in bins:
                    s = run_once(b, args.scene, METHODS[m] + base(args.spacing), [], work)
                    r = row_of(label, m, rep, s)
                    rows.append(r)
                    print(
                        f"{label} {m} rep {rep}: {r['ps_per_cpu_s']:.3e} particle-steps/CPU-s, "
                        f"{r['pairs_per_s']:.3e} pairs/s, {r['bytes_per_particle']:.0f} B/particle",
                        file=sys.stderr,
                    )
        for m in methods:
            for label, b in bins:
                s = run_once(b, args.scene, METHODS[m] + base(args.small_spacing), [], work)
                small.append(row_of(label, m, 0, s))
        if args.threads:
            o2 = METHODS["csph-acoustic-o2"] + base(args.spacing)
            for rep in range(args.reps):
                for label, b in bins:
                    for cells, th in [(1, 1), (2, 1), (2, 2)]:
                        extra = [] if cells == 1 else ["--cells", str(cells), "--threads", str(th)]
                        s = run_once(b, args.scene, o2, extra, work)
                        threads.append(
                            {
                                "binary": label,
                                "cells": cells,
                                "threads": th,
                                "rep": rep,
                                "wall_s": s["wall_s"],
                                "ps_per_wall_s": s["n_particles"] * s["steps"] / s["wall_s"],
                            }
                        )
                        print(f"{label} cells {cells} threads {th} rep {rep}: {s['wall_s']:.2f} s", file=sys.stderr)
    finally:
        shutil.rmtree(work, ignore_errors=True)

    os.makedirs(os.path.dirname(args.csv), exist_ok=True)
    keys = list(rows[0].keys())
    with open(args.csv, "w") as f:
        f.write(",".join(keys) + "\n")
        for r in rows + small:
            f.write(",".join(str(r[k]) for k in keys) + "\n")

    print(f"\n3D Sedov, N = {rows[0]['n']}, t_end = {args.t_end}, one core; medians of {args.reps}\n")
    print(
        "| binary | method | steps | neighbours (list) | rebuilds | particle-steps / CPU-s | pair interactions / s "
        "| bytes / particle (peak RSS / N) | marginal bytes / particle | "
        + " | ".join(f"{p} %" for p in PHASES)
        + " |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|" + "---:|" * len(PHASES))
    for m in methods:
        for label, _ in bins:
            rs = [r for r in rows if r["method"] == m and r["binary"] == label]
            sm = [r for r in small if r["method"] == m and r["binary"] == label]
            marg = (
                (med(rs, "peak_rss") - sm[0]["peak_rss"]) / (rs[0]["n"] - sm[0]["n"]) if sm else float("nan")
            )
            tot = sum(med(rs, "phase_" + p) for p in PHASES)
            fr = " | ".join(f"{100 * med(rs, 'phase_' + p) / tot:.1f}" for p in PHASES)
            print(
                f"| {label} | {m} | {rs[0]['steps']} | {med(rs, 'neighbours'):.1f} ({med(rs, 'list_neighbours'):.1f}) | "
                f"{rs[0]['rebuilds']} | {med(rs, 'ps_per_cpu_s'):.3e} | {med(rs, 'pairs_per_s'):.3e} | "
                f"{med(rs, 'bytes_per_particle'):.0f} | {marg:.0f} | {fr} |"
            )
    if args.compare:
        print("\nSide by side (ratio of medians, after / before, CPU time per step):\n")
        for m in methods:
            a = [r for r in rows if r["method"] == m and r["binary"] == "after"]
            b = [r for r in rows if r["method"] == m and r["binary"] == "before"]
            print(f"* {m}: {med(a, 'ps_per_cpu_s') / med(b, 'ps_per_cpu_s'):.3f}x")
    if threads:
        print("\nThreads (csph-acoustic-o2, wall clock, medians):\n")
        print("| binary | cells | threads | particle-steps / s | speed-up over 2 cells on 1 thread |")
        print("|---|---:|---:|---:|---:|")
        for label, _ in bins:
            t = {
                (c, th): statistics.median(
                    x["ps_per_wall_s"] for x in threads if x["binary"] == label and (x["cells"], x["threads"]) == (c, th)
                )
                for c, th in [(1, 1), (2, 1), (2, 2)]
            }
            for (c, th), v in t.items():
                print(f"| {label} | {c} | {th} | {v:.3e} | {v / t[(2, 1)]:.2f} |")


if __name__ == "__main__":
    main()
