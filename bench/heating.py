#!/usr/bin/env python3
"""Heating where shocks form, against the pair conduction's coefficient (issue 26, item 3).

    python3 bench/heating.py [--bin target/release/csph] [--alphas 0,0.5,1,2] [--3d]

For each `method.conduction = alpha` it runs, with the default method otherwise:
* the wall shock (inputs/wall_shock.toml, cold gas at Mach ~775 onto the wall's barrier):
  the first two particles' internal energy over the exact post-shock 0.5;
* Noh 2D at spacing 0.02 (100 across): the centre particles' energy over the exact 0.5 and
  their density (exact 16), and the per-particle L1(rho) of `csph`'s validation;
* LeBlanc (inputs/leblanc.toml): the first light particle at the contact, energy over the
  exact shell energy 0.193 (the scene as shipped);
* Sedov 2D at spacing 0.01 and 0.02: per-particle L1(rho);
* with --3d, Sedov 3D at 40^3 and 50^3 and Noh 3D at 50 across: per-particle L1(rho)
  (about 10 min per alpha here).
Prints one markdown table. Plain Python (no numpy)."""
import argparse, csv, json, math, os, subprocess, sys, tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run(binary, scene, out, sets):
    cmd = [binary, "run", os.path.join(ROOT, "inputs", scene), "--out", out, "--quiet", "--overwrite"]
    for s in sets:
        cmd += ["--set", s]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"{scene} {sets}: {r.stderr.strip()[-400:]}")
    with open(os.path.join(out, "summary.json")) as fh:
        summary = json.load(fh)
    with open(os.path.join(out, "final.csv")) as fh:
        return summary, list(csv.DictReader(fh))


def radius(r):
    return math.sqrt(sum(float(r[k]) ** 2 for k in ("x", "y", "z") if k in r))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default=os.path.join(ROOT, "target", "release", "csph"))
    ap.add_argument("--alphas", default="0,0.5,1,2")
    ap.add_argument("--3d", dest="three", action="store_true")
    a = ap.parse_args()
    cols = ["alpha", "wall: e/e_exact (1st, 2nd)", "Noh 2D centre e/e_exact, rho", "Noh 2D L1",
            "LeBlanc contact e/e_exact", "Sedov 2D L1 (0.02, 0.01)"]
    if a.three:
        cols += ["Sedov 3D L1 (40^3, 50^3)", "Noh 3D L1 (50)"]
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "run")
        for alpha in a.alphas.split(","):
            c = [f"method.conduction={alpha}"]
            _, rows = run(a.bin, "wall_shock.toml", out, c)
            rows.sort(key=lambda r: float(r["x"]))
            wall = " / ".join(f"{float(r['e']) / 0.5:.2f}" for r in rows[:2])
            s, rows = run(a.bin, "noh2d.toml", out, c + ["lattice.spacing=0.02"])
            centre = min(rows, key=radius)
            noh = f"{float(centre['e']) / 0.5:.2f}, {float(centre['rho']):.1f}"
            noh_l1 = f"{s['validation']['l1_rho_particle']:.3f}"
            _, rows = run(a.bin, "leblanc.toml", out, c)
            rows.sort(key=lambda r: float(r["x"]))
            m0 = float(rows[0]["m"])
            k = next(i for i, r in enumerate(rows) if float(r["m"]) < 0.5 * m0)
            leblanc = f"{float(rows[k]['e']) / 0.193:.1f}"
            sedov = []
            for sp in ("0.02", "0.01"):
                s, _ = run(a.bin, "sedov2d.toml", out, c + [f"lattice.spacing={sp}"])
                sedov.append(f"{s['validation']['l1_rho_particle']:.3f}")
            cells = [alpha, wall, noh, noh_l1, leblanc, " / ".join(sedov)]
            if a.three:
                s3 = []
                for sp in ("0.025", "0.02"):
                    s, _ = run(a.bin, "sedov3d.toml", out, c + [f"lattice.spacing={sp}"])
                    s3.append(f"{s['validation']['l1_rho_particle']:.3f}")
                s, _ = run(a.bin, "noh3d.toml", out, c + ["lattice.spacing=0.024"])
                cells += [" / ".join(s3), f"{s['validation']['l1_rho_particle']:.2f}"]
            print("| " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
