#!/usr/bin/env python3
"""The three exchange strategies on real runs beside the emulator's prediction for them.

Runs SCENE (default: the static tin slab, shortened) with 2 cells on 2 worker threads, with
`mpirun -np 2` (2 ranks, one cell each; needs a `--features mpi` build) and on 2 emulated
ranks (network `shm`), once per strategy and repetition, and prints a Markdown table of
the median time per step (steps.csv for real runs, emulation.json for the emulator) with
the hidden fraction from summary.json.

    python3 bench/overlap_real.py [--bin target/release/csph] [--reps 3] [--mpi]
"""
import argparse, csv, json, os, shutil, statistics, subprocess, tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
STRATEGIES = ["inner_first", "blocking", "bulk_synchronous"]


def run(binary, args, out, mpi=False):
    shutil.rmtree(out, ignore_errors=True)
    cmd = [binary, "run", "--quiet", "--out", out] + args
    env = dict(os.environ, RUST_LOG="warn")
    if mpi:
        cmd = ["mpirun", "--oversubscribe", "--mca", "btl", "self,vader", "-np", "2"] + cmd
        env.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    subprocess.run(cmd, cwd=ROOT, env=env, check=True, stdout=subprocess.DEVNULL)
    summary = json.load(open(os.path.join(out, "summary.json")))
    if os.path.exists(os.path.join(out, "emulation.json")):
        t = json.load(open(os.path.join(out, "emulation.json")))["time_per_step_s"]
    else:
        rows = [r for r in csv.DictReader(open(os.path.join(out, "steps.csv"))) if int(r["step"]) > 0]
        t = statistics.median(float(r["wall_s"]) for r in rows)
    return t, summary["overlap"]["hidden_fraction"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default=os.path.join(ROOT, "target/release/csph"))
    ap.add_argument("--scene", default="inputs/balance_static.toml")
    ap.add_argument("--set", action="append", default=["t_end=3.0e-8"])
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--mpi", action="store_true", help="also mpirun -np 2 (a --features mpi build)")
    a = ap.parse_args()
    sets = sum((["--set", s] for s in a.set), [])
    kinds = [("2 threads, 2 cells", ["--cells", "2", "--threads", "2"], False),
             ("emulated: 2 ranks, shm", ["--cells", "2", "--threads", "2", "--emulate-ranks", "2", "--network", "shm"], False)]
    if a.mpi:
        kinds.insert(1, ("mpirun -np 2, 2 cells", ["--cells", "2", "--threads", "1"], True))
    tmp = tempfile.mkdtemp(prefix="csph-overlap-real-")
    print("| run | " + " | ".join(f"{s}: ms/step (hidden)" for s in STRATEGIES) + " |")
    print("|---|" + "---|" * len(STRATEGIES))
    for name, args, mpi in kinds:
        cells = []
        for s in STRATEGIES:
            ts, hs = [], []
            for r in range(a.reps):
                t, h = run(a.bin, [a.scene] + sets + args + ["--exchange", s], os.path.join(tmp, f"{s}{r}"), mpi)
                ts.append(t)
                hs.append(h)
            cells.append(f"{1e3 * statistics.median(ts):.3f} ({statistics.median(hs):.2f})")
        print(f"| {name} | " + " | ".join(cells) + " |")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
