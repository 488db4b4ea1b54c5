#!/usr/bin/env python3
"""Where Sod's per-particle L1(rho) sits (issue 26): the L1*n of bench/shocks.py split by
region of the exact solution, at three resolutions, and the mean density error inside the
rarefaction fan at several end times (a start-up lag decays like h/t).

    python3 bench/sod_budget.py [--bin target/release/csph]
"""
import argparse, csv, os, subprocess, sys
sys.path.insert(0, os.path.dirname(__file__))
from riemann_exact import solve, sample

G, L, R = 1.4, (1.0, 0.0, 1.0), (0.125, 0.0, 0.1)
REGIONS = [("fan", -0.5, -0.02), ("fan tail", -0.02, 0.12), ("contact", 0.12, 0.25),
           ("shocked", 0.25, 0.33), ("shock", 0.33, 0.5)]


def run(binary, out, sets):
    cmd = [binary, "run", "inputs/sod.toml", "--out", out, "--quiet", "--overwrite",
           "--set", "output.snapshot_every=0"]
    for s in sets:
        cmd += ["--set", s]
    subprocess.run(cmd, check=True, capture_output=True)
    return list(csv.DictReader(open(os.path.join(out, "final.csv"))))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default="target/release/csph")
    ap.add_argument("--work", default="/tmp/csph_sod_budget")
    a = ap.parse_args()
    ps, us, cl, cr = solve(G, L, R)
    print("| spacing | L1·n | " + " | ".join(r[0] for r in REGIONS) + " |")
    print("|---" * (2 + len(REGIONS)) + "|")
    for dx in (0.005, 0.0025, 0.00125):
        rows = run(a.bin, f"{a.work}/dx{dx}", [f"lattice.spacing={dx}"])
        n, tot, acc = 0, 0.0, [0.0] * len(REGIONS)
        for r in rows:
            x = float(r["x"])
            if not -0.4 <= x <= 0.4:
                continue
            err = abs(float(r["rho"]) - sample(G, L, R, ps, us, cl, cr, x / 0.2)[0])
            n += 1
            tot += err
            for k, (_, lo, hi) in enumerate(REGIONS):
                if lo <= x < hi:
                    acc[k] += err
        scale = 1.0 / (n * dx)
        print(f"| {dx} | {tot * scale:.3f} | " + " | ".join(f"{v * scale:.3f}" for v in acc) + " |")
    print()
    print("| t_end | mean ρ − ρ_exact in the fan (−1 < x/t < −0.15) | mean u − u_exact |")
    print("|---|---|---|")
    for t in (0.05, 0.1, 0.2, 0.4):
        rows = run(a.bin, f"{a.work}/t{t}", [f"t_end={t}", "domain.min=[-2.0]", "domain.max=[2.0]",
                                               "regions.0.shape.min=[-2.0]", "regions.1.shape.max=[2.0]"])
        d, du = [], []
        for r in rows:
            s = float(r["x"]) / t
            if -1.0 < s < -0.15:
                ex = sample(G, L, R, ps, us, cl, cr, s)
                d.append(float(r["rho"]) - ex[0])
                du.append(float(r["vx"]) - ex[1])
        print(f"| {t} | {sum(d) / len(d):+.5f} | {sum(du) / len(du):+.5f} |")


main()
