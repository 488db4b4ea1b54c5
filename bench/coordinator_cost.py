#!/usr/bin/env python3
"""The coordinator's own work against the number of ranks P (issue 30, point 2).

Runs the static balancing test (tin at rest, 2D, balance mode with a generator move every 5
steps) on P emulated ranks, one cell each, and reads from emulation.json the coordinator's
CPU seconds per plain step and per rebuild step (medians; its messages' encoding is charged
apart) against the predicted time per step.

    python3 bench/coordinator_cost.py [--ranks 64,256,1024,4096,16384] [--spacing 1.25e-6]
writes bench/results/coordinator_cost.{csv,md}.
"""
import argparse, json, os, subprocess, tempfile, time

ap = argparse.ArgumentParser()
ap.add_argument("--bin", default="target/release/csph")
ap.add_argument("--ranks", default="64,256,1024,4096,16384")
ap.add_argument("--spacing", default="1.25e-6")
ap.add_argument("--t-end", default="1e-8")
a = ap.parse_args()
rows = []
with tempfile.TemporaryDirectory() as tmp:
    for p in [int(x) for x in a.ranks.split(",")]:
        out = os.path.join(tmp, f"p{p}")
        cmd = [a.bin, "run", "inputs/balance_static.toml", "--out", out, "--quiet", "--set",
               f"lattice.spacing={a.spacing}", "--set", f"t_end={a.t_end}", "--emulate-ranks", str(p),
               "--threads", "2", "--decomposition", "balance", "--sigma", "0.5", "--balance-every", "5"]
        t0 = time.time()
        r = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "RUST_LOG": "warn"})
        if r.returncode != 0:
            print(f"P = {p}: exit {r.returncode}: {r.stderr[-2000:]}", flush=True)
            continue
        wall = time.time() - t0
        em = json.load(open(os.path.join(out, "emulation.json")))
        s = json.load(open(os.path.join(out, "summary.json")))
        row = dict(ranks=p, particles=s["n_particles"], steps=em["steps"], wall_s=wall,
                   step_ms=1e3 * em["time_per_step_s"],
                   plain_ms=1e3 * em["coordinator_s_plain_median"],
                   rebuild_ms=1e3 * em["coordinator_s_rebuild_median"],
                   rebuild_max_ms=1e3 * em["coordinator_s_rebuild_max"])
        print(row, flush=True)
        rows.append(row)
os.makedirs("bench/results", exist_ok=True)
keys = list(rows[0])
with open("bench/results/coordinator_cost.csv", "w") as f:
    f.write(",".join(keys) + "\n")
    for r in rows:
        f.write(",".join(f"{r[k]:.6g}" if isinstance(r[k], float) else str(r[k]) for k in keys) + "\n")
with open("bench/results/coordinator_cost.md", "w") as f:
    f.write("| ranks (= cells) | particles | steps | predicted ms/step | coordinator ms, plain step | "
            "coordinator ms, rebuild step (max) | rebuild share of a step |\n|---|---|---|---|---|---|---|\n")
    for r in rows:
        f.write(f"| {r['ranks']} | {r['particles']} | {r['steps']} | {r['step_ms']:.3f} | {r['plain_ms']:.3f} | "
                f"{r['rebuild_ms']:.3f} ({r['rebuild_max_ms']:.3f}) | {r['rebuild_ms'] / r['step_ms']:.2f} |\n")
print(open("bench/results/coordinator_cost.md").read())
