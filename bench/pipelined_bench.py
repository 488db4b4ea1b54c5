# The pipelined time step against the end-of-step rule on the jet (issue 3's dynamic test),
# 16 emulated ranks (one cell per rank), domain placement, skin 1.0 h, one measuring thread:
# static and balance with each rule, interleaved over REPS repetitions (the shared machine's
# speed drifts between runs, so a ratio is taken within one repetition and medians are
# quoted). Run after `cargo build --release`:  python3 bench/pipelined_bench.py
# Environment: REPS (default 3), EMU_SET (extra scene overrides, space-separated key=value,
# e.g. "lattice.spacing=1.25e-6 t_end=1.25e-7" for 42 240 particles), EMU_TAG (output suffix).
import subprocess, json, csv, statistics, os
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
B = os.environ.get('CSPH', os.path.join(ROOT, 'target', 'release', 'csph'))
C = 16
extra = ['method.skin=1.0'] + os.environ.get('EMU_SET', '').split()
tag = os.environ.get('EMU_TAG', '')
reps = int(os.environ.get('REPS', '3'))


def run(mode, piped, rep):
    out = f"out/bench_pipelined/{mode}_{'piped' if piped else 'exact'}{tag}_{rep}"
    args = [B, 'run', 'inputs/jet_groove.toml', '--cells', str(C), '--emulate-ranks', str(C), '--network', 'ib-hdr',
            '--threads', '1', '--decomposition', mode, '--balance-every', '5', '--trace-steps', '0',
            '--placement', 'domain', '--out', out, '--quiet']
    if mode == 'balance':
        args += ['--sigma', '0.5']
    for e in extra + ([f'method.pipelined_dt=true'] if piped else []):
        args += ['--set', e]
    subprocess.run(args, check=True, capture_output=True, cwd=ROOT)
    d = os.path.join(ROOT, out)
    s = json.load(open(d + '/summary.json'))
    em = json.load(open(d + '/emulation.json'))
    st = list(csv.DictReader(open(d + '/steps.csv')))[1:]
    share = sum(float(r['compute_sum_s']) for r in st) / sum(C * float(r['wall_s']) for r in st)
    x = s.get('extra', s)
    return dict(mode=mode, rule='pipelined' if piped else 'end-of-step', rep=rep, particles=s['n_particles'],
                steps=s['steps'], rebuilds=x.get('rebuilds'), redos=x.get('redos', 0),
                ms_per_step=em['time_per_step_s'] * 1e3, compute_share=share,
                wait_last=em['wait_share_last'], exchange_last=em['exchange_share_last'], wall_s=s['wall_s'])


rows = []
print(f"overrides {extra}, load {open('/proc/loadavg').read().strip()}", flush=True)
for rep in range(reps):
    for mode in ['static', 'balance']:
        for piped in [False, True]:
            r = run(mode, piped, rep)
            rows.append(r)
            print(f"rep {rep} {mode:8s} {r['rule']:12s}: {r['particles']} particles, {r['steps']} steps, "
                  f"{r['rebuilds']} rebuilds, {r['redos']} redone; {r['ms_per_step']:.3f} ms/step, compute share "
                  f"{r['compute_share']:.3f}, wait (last tenth) {r['wait_last']:.2f}, exchange {r['exchange_last']:.2f}; "
                  f"wall {r['wall_s']:.0f} s", flush=True)
    by = {(r['mode'], r['rule']): r for r in rows if r['rep'] == rep}
    for rule in ['end-of-step', 'pipelined']:
        print(f"rep {rep} {rule}: balance {by[('static', rule)]['ms_per_step'] / by[('balance', rule)]['ms_per_step']:.2f}x static",
              flush=True)
print("medians over repetitions:")
for mode in ['static', 'balance']:
    for rule in ['end-of-step', 'pipelined']:
        sel = [r for r in rows if r['mode'] == mode and r['rule'] == rule]
        print(f"  {mode:8s} {rule:12s}: {statistics.median(r['ms_per_step'] for r in sel):.3f} ms/step, compute share "
              f"{statistics.median(r['compute_share'] for r in sel):.3f}, redone {statistics.median(r['redos'] for r in sel)}")
for rule in ['end-of-step', 'pipelined']:
    ratios = []
    for rep in range(reps):
        by = {(r['mode'], r['rule']): r for r in rows if r['rep'] == rep}
        ratios.append(by[('static', rule)]['ms_per_step'] / by[('balance', rule)]['ms_per_step'])
    print(f"  balance vs static, {rule}: median {statistics.median(ratios):.2f}x (per repetition {', '.join(f'{x:.2f}' for x in ratios)})")
with open(os.path.join(ROOT, 'bench', f'pipelined{tag}.csv'), 'w') as f:
    w = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
    w.writeheader()
    w.writerows(rows)
