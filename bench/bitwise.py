#!/usr/bin/env python3
"""Bitwise regression guard for refactors (issue 34): runs every bundled scene for a
fraction of its end time on the single-cell driver and on 4 cells, and records the
SHA-256 of each `final.csv`.  `--record FILE` writes the hashes, `--check FILE` compares.

    python3 bench/bitwise.py --record /tmp/bw_before.txt
    # ... refactor ...
    python3 bench/bitwise.py --check /tmp/bw_before.txt
"""
import argparse, hashlib, os, subprocess, sys, tomllib, shutil, time

ap = argparse.ArgumentParser()
ap.add_argument("--bin", default="target/release/csph")
ap.add_argument("--fraction", type=float, default=0.05)
ap.add_argument("--work", default="/tmp/csph_bitwise")
g = ap.add_mutually_exclusive_group(required=True)
g.add_argument("--record")
g.add_argument("--check")
a = ap.parse_args()

BALANCED = {"jet_groove", "balance_static", "sedov2d", "noh2d"}
FULL = {"sod", "toro1", "toro2", "toro3", "toro4", "toro5", "wall_shock", "tin_wall", "leblanc",
        "noh1d", "woodward_colella", "gresho", "al_plate_impact", "sedov2d"}
scenes = sorted(f for f in os.listdir("inputs") if f.endswith(".toml") and f != "reference.toml")
rows = {}
for s in scenes:
    with open(os.path.join("inputs", s), "rb") as fh:
        doc = tomllib.load(fh)
    t_end = doc.get("t_end") or doc.get("time", {}).get("t_end")
    if t_end is None:
        print(f"{s}: no t_end, skipped"); continue
    runs = [("single", [], a.fraction), ("cells4", ["--cells", "4", "--threads", "2"], a.fraction)]
    if s[:-5] in BALANCED:
        runs.append(("bal8", ["--cells", "8", "--threads", "2", "--decomposition", "balance",
                              "--balance-load", "pairs", "--sigma", "0.5", "--balance-every", "5"],
                     a.fraction))
        runs.append(("emu4", ["--cells", "8", "--emulate-ranks", "4", "--decomposition", "balance",
                              "--balance-load", "pairs", "--sigma", "0.5", "--replace-by", "particles"], a.fraction))
    if s[:-5] in FULL:
        runs.append(("full", [], 1.0))
        runs.append(("full_cells3", ["--cells", "3"], 1.0))
    for label, extra, fraction in runs:
        out = os.path.join(a.work, s[:-5] + "_" + label)
        shutil.rmtree(out, ignore_errors=True)
        cmd = [a.bin, "run", os.path.join("inputs", s), "--out", out, "--quiet",
               "--set", f"t_end={t_end * fraction!r}", "--set", "output.snapshot_every=0"] + extra
        t0 = time.time()
        p = subprocess.run(cmd, capture_output=True, text=True)
        dt = time.time() - t0
        path = os.path.join(out, "final.csv")
        if os.path.exists(path):
            h = hashlib.sha256(open(path, "rb").read()).hexdigest()[:16]
        else:
            h = "none"
        key = f"{s[:-5]}:{label}"
        rows[key] = f"rc={p.returncode} {h}"
        print(f"{key:32s} {rows[key]}  ({dt:.1f} s)", flush=True)
        if p.returncode != 0:
            print("   ", p.stderr.strip().splitlines()[-1:] if p.stderr else "")

if a.record:
    with open(a.record, "w") as fh:
        for k, v in rows.items():
            fh.write(f"{k} {v}\n")
else:
    want = dict(line.split(" ", 1) for line in open(a.check).read().splitlines())
    bad = [k for k in want if rows.get(k) != want[k].strip()]
    for k in bad:
        print(f"DIFFERS {k}: was {want[k].strip()}, now {rows.get(k)}")
    print("bitwise: all equal" if not bad else f"bitwise: {len(bad)} differ")
    sys.exit(1 if bad else 0)
