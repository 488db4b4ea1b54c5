# Booked µs per cell and step of each phase in a parallel run's trace.json, split by step
# kind (from steps.csv): plain steps, rebuild steps (after the drift, or redone), late steps
# (rebuilding at their end) and the steps after a late one (full halos after the drift).
# Second half of the run only (the balancer has settled). Run with --trace-steps covering
# the run. Usage: python3 bench/trace_phases.py RUN_DIR [CELLS=16]
import json, csv, sys, collections

d, cells = sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 16
st = list(csv.DictReader(open(d + '/steps.csv')))
kind = {}
prev_late = False
for r in st:
    s = int(r['step'])
    late = r.get('late', '0') == '1'
    if late:
        kind[s] = 'late'
    elif r['rebuild'] == '1':
        kind[s] = 'rebuild'
    elif prev_late:
        kind[s] = 'after late'
    else:
        kind[s] = 'plain'
    prev_late = late
n = len(st)
first = n // 2
tr = json.load(open(d + '/trace.json'))['traceEvents']
book = collections.defaultdict(lambda: collections.defaultdict(float))
for e in tr:
    if e.get('ph') != 'X':
        continue
    s = e.get('args', {}).get('step')
    if s is None or s < first or s not in kind:
        continue
    book[kind[s]][e['name']] += e['dur']
count = collections.Counter(kind[s] for s in range(first, n))
kinds = [k for k in ['plain', 'rebuild', 'late', 'after late'] if count[k]]
names = sorted({nm for k in kinds for nm in book[k]}, key=lambda nm: -sum(book[k][nm] / count[k] for k in kinds))
print('phase'.ljust(36) + ''.join(f'{k} ({count[k]})'.rjust(18) for k in kinds))
for nm in names:
    print(nm.ljust(36) + ''.join(f'{book[k][nm] / count[k] / cells:18.0f}' for k in kinds))
print('booked in all'.ljust(36) + ''.join(f'{sum(book[k].values()) / count[k] / cells:18.0f}' for k in kinds))
