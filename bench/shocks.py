#!/usr/bin/env python3
"""Shocked states against exact solutions, per particle (issue 26): Sod, Toro 3, the wall
shock (planar Noh), tin on a wall and LeBlanc at three or four resolutions, for each density
update (method.density = kernel_sum | continuity); Shu-Osher and Woodward-Colella against a
run of the default method at half the finest spacing. For those two the plateau column is
a feature's density against the reference's: the peak of Shu-Osher's short-wave train
(0.9 < x < 2.3, clear of the contact at x ~ 0.74) and the mean of Woodward-Colella's shell
(0.768 < x < 0.795); the L1*n column is the L1 in that feature.

    python3 bench/shocks.py [--bin target/release/csph] [--only sod,toro3] [--modes kernel_sum]
                            [--set method.limiter=van_leer ...]

Per case it prints: the per-particle mean error of the shocked plateau (signed, %), the
per-particle L1(rho) in the window and L1*n (n: particles per unit length of the left state),
the energy drift and the wall time. Plain Python (no numpy)."""
import argparse, csv, json, math, os, subprocess, sys, tempfile
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from riemann_exact import solve, sample  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run(binary, scene, out, sets):
    cmd = [binary, "run", os.path.join(ROOT, "inputs", scene), "--out", out, "--quiet"]
    for s in sets:
        cmd += ["--set", s]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        return None, r.stderr.strip().splitlines()[-1:] or ["failed"]
    with open(os.path.join(out, "summary.json")) as fh:
        return json.load(fh), None


def rows_of(out):
    with open(os.path.join(out, "final.csv")) as fh:
        return list(csv.DictReader(fh))


def riemann_case(rows, g, L, R, t, x0, win, nleft, centre=None):
    # the L1 window: |x - centre| <= win, centre the diaphragm unless given
    centre = x0 if centre is None else centre
    ps, us, cl, cr = solve(g, L, R)
    pts = [(float(r["x"]), float(r["rho"])) for r in rows]
    errs = [abs(rho - sample(g, L, R, ps, us, cl, cr, (x - x0) / t)[0]) for x, rho in pts if abs(x - centre) <= win]
    q = (g - 1) / (g + 1)
    rr, ur, pr = R
    rs = rr * (ps / pr + q) / (q * ps / pr + 1)
    sr = ur + cr * math.sqrt((g + 1) / (2 * g) * ps / pr + (g - 1) / (2 * g))
    a, b = x0 + us * t, x0 + sr * t
    a, b = a + 0.25 * (b - a), b - 0.25 * (b - a)
    shell = [rho for x, rho in pts if a < x < b]
    l1 = sum(errs) / len(errs)
    return sum(shell) / len(shell) / rs - 1, l1, l1 * nleft


CASES = {
    # name: (scene, spacings, analysis)
    "sod": ("sod.toml", [0.0025, 0.00125, 0.000625, 0.0003125],
            lambda rows, s: riemann_case(rows, 1.4, (1, 0, 1), (0.125, 0, 0.1), 0.2, 0.0, 0.4, 1 / s)),
    "toro3": ("toro3.toml", [0.0025, 0.00125, 0.000625],
              lambda rows, s: riemann_case(rows, 1.4, (1, 0, 1000), (1, 0, 0.01), 0.012, 0.0, 0.4, 1 / s)),
    "leblanc": ("leblanc.toml", [0.01, 0.005, 0.0025],
                lambda rows, s: riemann_case(rows, 5 / 3, (1, 0, 2 / 30), (1e-3, 0, 2 / 3 * 1e-7), 6.0, 3.0, 4.0, 1 / s,
                                             centre=5.0)),
    "wall_shock": ("wall_shock.toml", [0.0025, 0.00125, 0.000625], None),
    "tin_wall": ("tin_wall.toml", [2e-6, 1e-6, 5e-7], None),
    # no exact solution: against a run at 1/2 the finest spacing (REFERENCE)
    "shu_osher": ("shu_osher.toml", [0.02, 0.01, 0.005], None),
    "woodward_colella": ("woodward_colella.toml", [0.0025, 0.00125, 0.000625], None),
}

# case: (reference spacing, L1 window, feature window, how the feature is compared: its
# peak density, or its mean density where a one-particle spike at a contact would decide
# the peak: Woodward-Colella's shell between the contact at x ~ 0.765 and the shock)
REFERENCE = {
    "shu_osher": (0.0025, (-4.5, 4.5), (0.9, 2.3), max),
    "woodward_colella": (0.0003125, (0.0, 1.0), (0.768, 0.795), lambda v: sum(v) / len(v)),
}


def interpolate(ref, x):
    """Linear interpolation in a sorted list of (x, value)."""
    lo, hi = 0, len(ref) - 1
    if x <= ref[0][0]:
        return ref[0][1]
    if x >= ref[-1][0]:
        return ref[-1][1]
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if ref[mid][0] <= x:
            lo = mid
        else:
            hi = mid
    (x0, y0), (x1, y1) = ref[lo], ref[hi]
    return y0 + (y1 - y0) * (x - x0) / (x1 - x0)


def reference_case(rows, ref, win, feature, measure):
    """Per-particle L1(rho) against the reference run over `win`, the feature's measure
    (peak or mean density in `feature`) relative to the reference's, and the L1 in
    `feature`."""
    pts = [(float(r["x"]), float(r["rho"])) for r in rows]
    inside = [(x, r) for x, r in pts if win[0] < x < win[1]]
    l1 = sum(abs(r - interpolate(ref, x)) for x, r in inside) / len(inside)
    part = [(x, r) for x, r in pts if feature[0] < x < feature[1]]
    peak = measure([r for _, r in part]) / measure([r for x, r in ref if feature[0] < x < feature[1]]) - 1
    l1_part = sum(abs(r - interpolate(ref, x)) for x, r in part) / len(part)
    return peak, l1, l1_part


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default=os.path.join(ROOT, "target", "release", "csph"))
    ap.add_argument("--only", default=",".join(CASES))
    ap.add_argument("--modes", default="kernel_sum,continuity")
    ap.add_argument("--set", action="append", default=[], help="extra scene overrides (key=value)")
    a = ap.parse_args()
    print("| case | density | spacing | plateau error | L1(rho) | L1*n | energy drift | wall s |")
    print("|---|---|---|---|---|---|---|---|")
    for name in a.only.split(","):
        scene, spacings, analyse = CASES[name]
        ref = None
        if name in REFERENCE:
            spacing = REFERENCE[name][0]
            with tempfile.TemporaryDirectory() as out:
                summ, err = run(a.bin, scene, out, [f"lattice.spacing={spacing}"])
                if summ is None:
                    print(f"| {name} | reference | {spacing:g} | failed: {err[0]} | | | | |")
                    continue
                ref = sorted((float(r["x"]), float(r["rho"])) for r in rows_of(out))
                lo, hi = REFERENCE[name][2]
                peak = REFERENCE[name][3]([r for x, r in ref if lo < x < hi])
                top = max(r for x, r in ref if lo - 0.01 < x < hi)
                print(f"| {name} | reference (default): feature {peak:.3f}, max {top:.3f} | {spacing:g} | | | | "
                      f"{summ['energy_drift']:.1e} | {summ['wall_s']:.2f} |", flush=True)
        for mode in a.modes.split(","):
            for s in spacings:
                with tempfile.TemporaryDirectory() as out:
                    summ, err = run(a.bin, scene, out, [f"lattice.spacing={s}", f"method.density={mode}"] + a.set)
                    if summ is None:
                        print(f"| {name} | {mode} | {s:g} | failed: {err[0]} | | | | |")
                        continue
                    rows = rows_of(out)
                    if name == "wall_shock":
                        sel = [float(r["rho"]) for r in rows if 0.05 < float(r["x"]) < 0.15]
                        plateau, l1, l1n = sum(sel) / len(sel) / 4.0 - 1, float("nan"), float("nan")
                    elif name in REFERENCE:
                        # plateau column: the feature's peak against the reference's; L1*n
                        # column: the L1 in the feature
                        plateau, l1, l1n = reference_case(rows, ref, *REFERENCE[name][1:])
                    elif name == "tin_wall":
                        v = summ["validation"]
                        plateau, l1, l1n = v["mean_p"] / v["exact_p"] - 1, v["l1_rho"], float("nan")
                    else:
                        plateau, l1, l1n = analyse(rows, s)
                    print(f"| {name} | {mode} | {s:g} | {plateau * 100:+.3f} % | {l1:.3e} | {l1n:.3g} "
                          f"| {summ['energy_drift']:.1e} | {summ['wall_s']:.2f} |", flush=True)


if __name__ == "__main__":
    main()
