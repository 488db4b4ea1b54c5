#!/usr/bin/env python3
"""Cluster runs that must not change a number (issue 30, point 4), for one or two binaries.

For each binary: the largest difference in final.csv between
  * a run and the same run checkpointing every K steps (flow mode, 4 cells, 2 threads);
  * a run on 2 emulated ranks that moves cells between them (--replace 0, by compute) and
    the same run with --replace off;
and the checkpoint's size and write time (the summary's `checkpoint_s` when it has one).

    python3 bench/cluster_checks.py --bin target/release/csph [--compare OLD_BIN]
writes bench/results/cluster_checks.md.
"""
import argparse, csv, json, os, subprocess, tempfile

def run(binary, out, args):
    cmd = [binary, "run", *args, "--out", out, "--quiet", "--overwrite"]
    r = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "RUST_LOG": "warn"})
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}\n{r.stderr}")

def table(path):
    with open(path) as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]

def max_diff(a, b):
    ha, ra = table(a)
    hb, rb = table(b)
    assert ha == hb and len(ra) == len(rb), (a, b)
    d = 0.0
    for x, y in zip(ra, rb):
        for u, v in zip(x, y):
            try:
                d = max(d, abs(float(u) - float(v)))
            except ValueError:
                pass
    return d

def checks(binary, tmp, tag):
    sedov = ["inputs/sedov2d.toml", "--set", "lattice.spacing=0.01", "--set", "t_end=0.03",
             "--cells", "4", "--threads", "2", "--decomposition", "flow", "--balance-every", "3"]
    a, b = (os.path.join(tmp, f"{tag}-{k}") for k in ("plain", "ck"))
    run(binary, a, sedov)
    run(binary, b, sedov + ["--checkpoint-every", "10"])
    ck = os.path.join(b, "checkpoint.bin")
    steps = sum(1 for _ in open(os.path.join(a, "steps.csv"))) - 1
    n = json.load(open(os.path.join(a, "summary.json")))["n_particles"]
    res = {"checkpoint_diff": max_diff(os.path.join(a, "final.csv"), os.path.join(b, "final.csv")),
           "checkpoint_bytes": os.path.getsize(ck), "particles": n, "steps": steps}
    noh = ["inputs/noh2d.toml", "--set", "lattice.spacing=0.02", "--set", "t_end=0.03", "--cells", "6",
           "--emulate-ranks", "2", "--decomposition", "flow", "--balance-every", "2", "--replace-by", "compute"]
    c, d = (os.path.join(tmp, f"{tag}-{k}") for k in ("moving", "fixed"))
    run(binary, c, noh + ["--replace", "0"])
    run(binary, d, noh + ["--replace", "off"])
    em = json.load(open(os.path.join(c, "emulation.json")))
    res["moves"] = em.get("moves", 0)
    res["replace_diff"] = max_diff(os.path.join(c, "final.csv"), os.path.join(d, "final.csv"))
    return res

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default="target/release/csph")
    ap.add_argument("--compare")
    a = ap.parse_args()
    bins = [("this", a.bin)] + ([("before", a.compare)] if a.compare else [])
    lines = ["| binary | checkpointing every 10 steps: max abs diff | checkpoint bytes (particles) | "
             "cells moved | moving cells: max abs diff |", "|---|---|---|---|---|"]
    with tempfile.TemporaryDirectory() as tmp:
        for tag, b in bins:
            r = checks(b, tmp, tag)
            print(tag, r)
            lines.append(f"| {tag} (`{b}`) | {r['checkpoint_diff']:.3e} | {r['checkpoint_bytes']} ({r['particles']}) "
                         f"| {r['moves']} | {r['replace_diff']:.3e} |")
    os.makedirs("bench/results", exist_ok=True)
    with open("bench/results/cluster_checks.md", "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))

if __name__ == "__main__":
    main()
