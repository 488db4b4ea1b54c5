# Fits a cost model of the pair passes to a parallel run's work.csv: per cell and balancing
# window, compute seconds ~ a own_pairs + b halo_pairs + c particles (least squares, no
# intercept, second half of the run, where the balancer has settled), and prints the weights
# of the `pairs` load (w_h = b/a, w_n = c/a), the model's RMS error per cell-window against
# the measured compute (which includes the timing noise), and the same for the own pairs
# alone. Usage: python3 bench/fit_work.py RUN_DIR [RUN_DIR...]
import csv, sys, math, statistics


def solve3(A, b):
    # Gaussian elimination with partial pivoting on a 3x3 system
    M = [row[:] + [v] for row, v in zip(A, b)]
    for k in range(3):
        p = max(range(k, 3), key=lambda i: abs(M[i][k]))
        M[k], M[p] = M[p], M[k]
        for i in range(k + 1, 3):
            f = M[i][k] / M[k][k]
            for j in range(k, 4):
                M[i][j] -= f * M[k][j]
    x = [0.0] * 3
    for k in (2, 1, 0):
        x[k] = (M[k][3] - sum(M[k][j] * x[j] for j in range(k + 1, 3))) / M[k][k]
    return x


rows = []
for d in sys.argv[1:]:
    r = list(csv.DictReader(open(d + '/work.csv')))
    steps = sorted({int(x['step']) for x in r})
    half = steps[len(steps) // 2]
    rows += [x for x in r if int(x['step']) >= half and float(x['particle_steps']) > 0]
y = [float(x['compute_s']) for x in rows]
X = [[float(x['own_pairs']), float(x['halo_pairs']), float(x['particle_steps'])] for x in rows]
A = [[sum(r[i] * r[j] for r in X) for j in range(3)] for i in range(3)]
b = [sum(r[i] * v for r, v in zip(X, y)) for i in range(3)]
a, bh, c = solve3(A, b)
model = [a * r[0] + bh * r[1] + c * r[2] for r in X]
res = [v - m for v, m in zip(y, model)]
mean = statistics.mean(y)
print(f"{len(rows)} cell-windows; a = {a*1e9:.2f} ns per own pair, b = {bh*1e9:.2f} ns per halo pair, "
      f"c = {c*1e9:.2f} ns per particle (per step)")
print(f"weights of the pairs load: w_h = {bh/a:.3f}, w_n = {c/a:.3f}")
print(f"RMS error of the model: {math.sqrt(statistics.mean(e*e for e in res))/mean:.4f} of the mean compute")
a1 = sum(r[0] * v for r, v in zip(X, y)) / sum(r[0] ** 2 for r in X)
print(f"own pairs alone: RMS error {math.sqrt(statistics.mean((v - a1*r[0])**2 for r, v in zip(X, y)))/mean:.4f}")
by = {}
for x, e, m in zip(rows, res, model):
    by.setdefault(x['step'], []).append(e / m)
spread = [statistics.pstdev(v) for v in by.values() if len(v) > 1]
print(f"per window, std over the cells of (measured - model)/model: median {statistics.median(spread):.4f}")
