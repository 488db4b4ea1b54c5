#!/usr/bin/env python3
"""Solid benchmarks (issue 5): work-precision of the elastic-plastic plate impact (L1 of the
velocity against the exact two-wave solution, CPU seconds) per method and resolution, and
the spall pull-back at three resolutions, and the Taylor bars: the Wilkins-Guinan copper bar
(inputs/taylor_bilinear.toml, bilinear J2) against the published simulations (final radius
7.12 mm, Simo 1992; final length 21.42 mm, converged FE runs) and the OFHC Johnson-Cook rod
(inputs/taylor_bar.toml) against the Johnson & Cook (1983) shot (L_f 16.21 mm, D_f 13.56 mm,
as transcribed in bbanerjee/HighRateExptData). Writes bench/solids_precision.csv and, when
matplotlib is available, bench/work_precision_plate_impact.png (plate impact and Taylor
panels).

Run from the repository root after `cargo build --release`:
    python3 bench/solids_bench.py              # everything (the Taylor runs take ~1.5 CPU hours)
    python3 bench/solids_bench.py --only taylor    # rerun the Taylor rows, keep the others
    python3 bench/solids_bench.py --only taylor_bilinear [--reuse]   # that scene's rows only;
        # --reuse reads runs already in out/bench_<scene>_<spacing> (summary.json, cpu_s.txt)
    python3 bench/solids_bench.py --only plate     # rerun plate impact and spall, keep Taylor
    python3 bench/solids_bench.py --plot           # redraw the PNG from the CSV
The Taylor runs keep their output in out/bench_<scene>_<spacing> (bench/taylor_shape.py
reads it again).
"""
import csv, json, os, re, subprocess, sys, tempfile

sys.path.insert(0, os.path.dirname(__file__))
import taylor_shape  # noqa: E402

BIN = os.path.join("target", "release", "csph")
METHODS = {
    "csph-acoustic-o2": [],
    "csph-acoustic-o2-uncorrected": ["method.correction=false"],
    "csph-acoustic-o1": ["method.order=1"],
    "csph-hllc-o2": ['method.riemann="hllc"'],
}
SPACINGS = ["2.0e-5", "1.0e-5", "5.0e-6", "2.5e-6"]
# Taylor bars: (scene file, spacings, L0, D0, reference L_f, reference D_f, label), mm. Both
# scenes are mirror pairs (two bars colliding about x = 0): each is measured on its x > 0 bar.
TAYLOR = [
    ("taylor_bilinear", ["1.0667e-3", "8.0e-4", "5.3333e-4", "4.0e-4", "3.2e-4"], 32.4, 6.4, 21.42, 2 * 7.12,
     "Wilkins-Guinan Cu, vs simulations (Simo 1992 R_f; FE L_f)"),
    ("taylor_bar", ["7.62e-4", "5.08e-4"], 25.4, 7.62, 16.21, 13.56,
     "OFHC Cu JC, vs the J&C 1983 shot"),
]
CSV = "bench/solids_precision.csv"


def run(scene, sets, out=None):
    if out is None:
        out = tempfile.mkdtemp(prefix="csph_solid_")
    else:
        os.makedirs(out, exist_ok=True)
        for f in os.listdir(out):
            os.remove(os.path.join(out, f))
    args = ["/usr/bin/time", "-f", "%U", BIN, "run", scene, "--out", out]
    for s in sets:
        args += ["--set", s]
    p = subprocess.run(args, capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(p.stderr)
    cpu = float(p.stderr.strip().splitlines()[-1])
    with open(os.path.join(out, "cpu_s.txt"), "w") as f:
        f.write(f"{cpu}\n")
    summary = json.load(open(os.path.join(out, "summary.json")))
    return cpu, summary, out


def reused(out):
    """(cpu seconds, summary) of a run already in `out`, or None."""
    try:
        cpu = float(open(os.path.join(out, "cpu_s.txt")).read())
        return cpu, json.load(open(os.path.join(out, "summary.json")))
    except (OSError, ValueError):
        return None


def plate_rows():
    rows = []
    for name, extra in METHODS.items():
        for dx in SPACINGS:
            cpu, s, _ = run("inputs/al_plate_impact.toml", [f"lattice.spacing={dx}"] + extra)
            v = s["validation"]
            w = v["two_wave"]
            rows.append({
                "scene": "plate_impact", "method": name, "spacing": dx, "n": s["n_particles"],
                "cpu_s": cpu, "l1_v": v["l1_v"], "l1_p": v["l1_p"],
                "hel_velocity": w["hel_velocity"][0], "elastic_front": w["elastic_front"][0],
                "plastic_front": w["plastic_front"][0], "final_stress": w["final_stress"][0],
            })
            print(rows[-1], flush=True)
    for dx in SPACINGS[1:]:
        cpu, s, out = run("inputs/al_spall.toml", [f"lattice.spacing={dx}", "probes.0.every=0.0"])
        t, v = [], []
        with open(os.path.join(out, "probe_free_surface.csv")) as f:
            for r in csv.DictReader(f):
                t.append(float(r["t"])); v.append(float(r["vx"]))
        early = [k for k in range(len(t)) if t[k] < 0.85e-6]
        kmax = max(early, key=lambda k: v[k])
        umin = min(v[k] for k in range(kmax, len(t)) if t[k] < t[kmax] + 0.25e-6)
        du = v[kmax] - umin
        rows.append({"scene": "spall", "method": "csph-acoustic-o2", "spacing": dx, "n": s["n_particles"],
                     "cpu_s": cpu, "u_max": v[kmax], "du_pullback": du,
                     "sigma_sp_cL": 0.5 * 2703 * 6409 * du, "sigma_sp_c0": 0.5 * 2703 * 5240 * du})
        print(rows[-1], flush=True)
    return rows


def taylor_rows(only=None, reuse=False):
    rows = []
    for scene, spacings, l0, d0, lref, dref, _ in TAYLOR:
        if only is not None and scene != only:
            continue
        for dx in spacings:
            out = os.path.join("out", f"bench_{scene}_{dx}")
            got = reused(out) if reuse else None
            if got is None:
                cpu, s, _ = run(f"inputs/{scene}.toml",
                                [f"lattice.spacing={dx}", "output.snapshot_every=2.0e-5"], out)
            else:
                cpu, s = got
            hist = taylor_shape.history(out, l0 * 1e-3, d0 * 1e-3, half=True)
            lf, df = hist[-1][1] * 1e3, hist[-1][2] * 1e3
            rows.append({"scene": scene, "method": "csph-acoustic-o2", "spacing": dx,
                         "n": s["n_particles"], "cpu_s": cpu, "l_final_mm": lf, "d_final_mm": df,
                         "l_err": (lf - lref) / lref, "d_err": (df - dref) / dref,
                         "eps_p_max": hist[-1][5]})
            print(rows[-1], flush=True)
    return rows


def read_csv():
    if not os.path.exists(CSV):
        return []
    with open(CSV) as f:
        return [{k: v for k, v in r.items() if v != ""} for r in csv.DictReader(f)]


def num(r, k):
    return float(r[k])


def main():
    args = sys.argv[1:]
    old = read_csv()
    if "--plot" in args:
        rows = old
    elif "--only" in args:
        part = args[args.index("--only") + 1]
        if part == "taylor":
            rows = [r for r in old if not r["scene"].startswith("taylor")] + taylor_rows()
        elif part in [t[0] for t in TAYLOR]:
            rows = [r for r in old if r["scene"] != part] + taylor_rows(part, "--reuse" in args)
        elif part == "plate":
            rows = plate_rows() + [r for r in old if r["scene"].startswith("taylor")]
        else:
            sys.exit(f"--only taylor | plate | taylor_bilinear | taylor_bar, not {part}")
    else:
        rows = plate_rows() + taylor_rows()
    if "--plot" not in args:
        keys = sorted({k for r in rows for k in r})
        with open(CSV, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=keys)
            w.writeheader()
            w.writerows(rows)
    plot(rows)


def plot(rows):
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib not available: no PNG")
        return
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(13, 5))
    for name in METHODS:
        pts = [(num(r, "cpu_s"), num(r, "l1_v")) for r in rows
               if r["scene"] == "plate_impact" and r["method"] == name]
        ax.loglog([p[0] for p in pts], [p[1] for p in pts], "o-", label=name)
    ax.set_xlabel("CPU seconds (one core)")
    ax.set_ylabel("L1(v) in the target (m/s)")
    ax.set_title("Al 6061-T6 plate impact at 400 m/s: work-precision")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    for (scene, _, _, _, _, _, label), colour in zip(TAYLOR, ["C0", "C3"]):
        pts = [(num(r, "cpu_s"), 100 * num(r, "l_err"), 100 * num(r, "d_err")) for r in rows
               if r["scene"] == scene]
        if not pts:
            continue
        bx.semilogx([p[0] for p in pts], [p[1] for p in pts], "o-", color=colour,
                    label=f"{label}: L_f error")
        bx.semilogx([p[0] for p in pts], [p[2] for p in pts], "s--", color=colour,
                    label=f"{label}: D_f error")
    bx.axhline(0.0, color="k", lw=0.8)
    bx.set_xlabel("CPU seconds (user time; the Wilkins-Guinan runs on 2 threads)")
    bx.set_ylabel("signed error of the final shape (%)")
    bx.set_title("Taylor bars (3D): final length and foot diameter")
    bx.grid(True, which="both", alpha=0.3)
    bx.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig("bench/work_precision_plate_impact.png", dpi=90)


if __name__ == "__main__":
    main()
