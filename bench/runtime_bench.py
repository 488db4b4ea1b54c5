# Runtime benchmarks of BENCHMARKS.md, section "Runtime (issue 3)": modes a (static balancing),
# b (jet: static / flow / balance), c (1 -> 2 worker threads), d (overhead vs the single-cell
# driver). Run from anywhere after `cargo build --release`:  python3 bench/runtime_bench.py a
# Section "Beyond one process (issue 4)" (build with `cargo build --release --features mpi`):
# e (emulated static test at 32..1024 ranks: compute share before/after balancing, predicted
# strong scaling; writes bench/emulation_scaling.csv and .png), f (emulator validation against
# real `mpirun -np 2` and 1-vs-2-thread runs). Options by environment: EMU_SPACING, EMU_TEND,
# EMU_RANKS (comma list), EMU_NET.
import subprocess, json, csv, statistics, sys, os
ROOT=os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
os.makedirs(os.path.join(ROOT,'out','bench_runtime'), exist_ok=True)
B=os.environ.get('CSPH',os.path.join(ROOT,'target','release','csph'))
def run(args, out):
    subprocess.run([B,'run']+args+['--out',out,'--quiet'], check=True, capture_output=True, cwd=ROOT)
    s=json.load(open(os.path.join(ROOT,out)+'/summary.json'))
    st=list(csv.DictReader(open(os.path.join(ROOT,out)+'/steps.csv'))) if os.path.exists(os.path.join(ROOT,out)+'/steps.csv') else []
    ld=list(csv.DictReader(open(os.path.join(ROOT,out)+'/load.csv'))) if os.path.exists(os.path.join(ROOT,out)+'/load.csv') else []
    return s, st, ld
mode=sys.argv[1]
if mode=='a':
    for cells in [16,64]:
        s,st,ld=run(['inputs/balance_static.toml','--cells',str(cells),'--threads','2','--decomposition','balance','--sigma','0.5','--balance-every','5','--balance-gain','0.25','--placement','crowded:0.25','--set','t_end=6e-7'], f'out/bench_runtime/a{cells}')
        first,last=ld[0],ld[-1]
        best=max(float(r['balance_bound']) for r in ld)
        tail=statistics.median(float(r['balance_bound']) for r in ld[-5:])
        print(f"(a) cells={cells} steps={s['steps']} wall={s['wall_s']:.1f}s windows={len(ld)} share first={float(first['balance_bound']):.3f} (imbalance {float(first['imbalance']):.2f}) last5-median={tail:.3f} last={float(last['balance_bound']):.3f} (imbalance {float(last['imbalance']):.2f}) best={best:.3f}")
if mode=='b':
    for dm in [['static'],['flow'],['balance','--sigma','0.5']]:
        s,st,ld=run(['inputs/jet_groove.toml','--cells','16','--threads','2','--decomposition']+dm+['--balance-every','5'], f'out/bench_runtime/b{dm[0]}')
        n=len(st)-1
        wall=sum(float(r['wall_s']) for r in st[1:])/n
        emu=sum(float(r['compute_max_s']) for r in st[1:])/n
        share=sum(float(r['compute_sum_s']) for r in st[1:])/(16*sum(float(r['compute_max_s']) for r in st[1:]))
        late=st[n//2:]
        share_late=sum(float(r['compute_sum_s']) for r in late)/(16*sum(float(r['compute_max_s']) for r in late))
        emu_late=sum(float(r['compute_max_s']) for r in late)/len(late)
        print(f"(b) {dm[0]}: steps={s['steps']} wall/step={wall*1e3:.2f} ms emulated step (max compute)={emu*1e3:.2f} ms, second half {emu_late*1e3:.2f} ms; emulated share {share:.3f}, second half {share_late:.3f}; rebuilds {s['rebuilds']}")
if mode=='c':
    res={}
    for rep in range(3):
        for t in [1,2]:
            s,_,_=run(['inputs/balance_static.toml','--cells','16','--threads',str(t),'--set','lattice.spacing=2.2e-6','--set','t_end=5e-9'], f'out/bench_runtime/c{t}')
            res.setdefault(t,[]).append(s['wall_s']/s['steps'])
        print(f"(c) rep {rep}: 1 thread {res[1][-1]*1e3:.1f} ms/step, 2 threads {res[2][-1]*1e3:.1f} ms/step, ratio {res[1][-1]/res[2][-1]:.2f}", flush=True)
    print(f"(c) median 1 thread {statistics.median(res[1])*1e3:.1f} ms/step, 2 threads {statistics.median(res[2])*1e3:.1f} ms/step, speedup of medians {statistics.median(res[1])/statistics.median(res[2]):.2f}; particles {s['n_particles']}")
if mode=='d':
    res={}
    for rep in range(3):
        for name,args in [('single',[]),('1cell',['--cells','1','--threads','1']),('16cells',['--cells','16','--threads','1'])]:
            s,_,_=run(['inputs/balance_static.toml','--set','lattice.spacing=2.2e-6','--set','t_end=5e-9']+args, f'out/bench_runtime/d{name}')
            res.setdefault(name,[]).append(s['wall_s']/s['steps'])
        print(f"(d) rep {rep}: " + ", ".join(f"{k} {v[-1]*1e3:.1f} ms/step" for k,v in res.items()), flush=True)
    m={k:statistics.median(v) for k,v in res.items()}
    print("(d) medians: " + ", ".join(f"{k} {v*1e3:.1f} ms/step ({v/m['single']-1:+.1%})" for k,v in m.items()))

def emu(args, out):
    s,st,ld=run(args, out)
    em=json.load(open(os.path.join(ROOT,out,'emulation.json')))
    return s,st,ld,em
if mode=='e':
    spacing=os.environ.get('EMU_SPACING','3.3e-6')
    tend=os.environ.get('EMU_TEND','4.5e-8')
    net=os.environ.get('EMU_NET','ib-hdr')
    ranks=[int(r) for r in os.environ.get('EMU_RANKS','32,64,128,256,512,1024').split(',')]
    print(f"(e) balance_static, spacing {spacing}, t_end {tend}, network {net}", flush=True)
    grid=os.environ.get('EMU_MODE','')=='static_grid'
    tag=('_static_grid' if grid else '')+os.environ.get('EMU_TAG','')
    scene=['inputs/balance_static.toml','--set',f'lattice.spacing={spacing}','--set',f't_end={tend}']
    # the serial reference: one rank, one cell, same steps (EMU_SERIAL_S reuses a measured
    # one, seconds per step: the scene is at rest, so its step cost does not depend on t_end)
    if os.environ.get('EMU_SERIAL_S'):
        t1=float(os.environ['EMU_SERIAL_S']); s1={'n_particles':'(reused)','steps':'(reused)'}
    else:
        s1,_,_,em1=emu(scene+['--emulate-ranks','1','--network',net,'--threads','2'], 'out/bench_runtime/e1')
        t1=em1['time_per_step_s']
    if grid: print("(e) static grid decomposition (no imbalance, no balancing)", flush=True)
    print(f"(e) serial reference: {s1['n_particles']} particles, {s1['steps']} steps, {t1*1e3:.2f} ms/step (virtual)", flush=True)
    rows=[]
    for P in ranks:
        if grid:
            # no imbalance, no balancing, no rebuild after the first: what halo exchange alone costs
            s,st,ld,em=emu(scene+['--emulate-ranks',str(P),'--network',net,'--threads','2','--decomposition','static','--placement','grid','--trace-steps','0'], f'out/bench_runtime/eg{P}')
        else:
            s,st,ld,em=emu(scene+['--emulate-ranks',str(P),'--network',net,'--threads','2','--decomposition','balance','--sigma','0.5','--balance-every',os.environ.get('EMU_K','2'),'--balance-gain','0.5','--placement',os.environ.get('EMU_PLACEMENT','crowded:0.5'),'--trace-steps','0'], f'out/bench_runtime/e{P}')
        stp=[x for x in st[1:]]
        nonreb=[float(x['wall_s']) for x in stp if x['rebuild']=='0'] or [0.0]
        reb=[float(x['wall_s']) for x in stp if x['rebuild']=='1'] or [0.0]
        r=dict(ranks=P, particles=s['n_particles'], steps=s['steps'], wall_s=s['wall_s'],
               compute_first=em['compute_share_first'], wait_first=em['wait_share_first'], exchange_first=em['exchange_share_first'],
               compute_last=em['compute_share_last'], wait_last=em['wait_share_last'], exchange_last=em['exchange_share_last'],
               t_first=em['time_per_step_first_s'], t_last=em['time_per_step_last_s'],
               halo_start=em['halo_fraction_start'], halo_end=em['halo_fraction_end'],
               speedup_first=t1/em['time_per_step_first_s'], speedup_last=t1/em['time_per_step_last_s'],
               imbalance_first=float(ld[0]['imbalance']) if ld else 0, imbalance_last=float(ld[-1]['imbalance']) if ld else 0,
               rebuild_step_ms=statistics.median(reb)*1e3, plain_step_ms=statistics.median(nonreb)*1e3,
               mean_compute_ms=statistics.median(float(x['compute_sum_s'])/P for x in stp)*1e3,
               max_compute_ms=statistics.median(float(x['compute_max_s']) for x in stp)*1e3)
        rows.append(r)
        print(f"(e) P={P}: wall {s['wall_s']:.0f} s; compute share {r['compute_first']:.3f} -> {r['compute_last']:.3f} (wait {r['wait_first']:.3f} -> {r['wait_last']:.3f}, exchange {r['exchange_first']:.3f} -> {r['exchange_last']:.3f}); {r['t_first']*1e3:.3f} -> {r['t_last']*1e3:.3f} ms/step; speed-up {r['speedup_first']:.1f} -> {r['speedup_last']:.1f}; halo/own {r['halo_start']:.3f} -> {r['halo_end']:.3f}; step medians: rebuild {r['rebuild_step_ms']:.2f} ms, plain {r['plain_step_ms']:.2f} ms; compute mean {r['mean_compute_ms']:.3f} / max {r['max_compute_ms']:.3f} ms", flush=True)
    out=os.path.join(ROOT,'bench',f'emulation_scaling{tag}.csv')
    with open(out,'w') as f:
        w=csv.DictWriter(f, fieldnames=list(rows[0].keys())); w.writeheader(); w.writerows(rows)
    try:
        import matplotlib; matplotlib.use('Agg'); import matplotlib.pyplot as plt
        orig={128:(52.6,87.3),256:(49.1,91.2),512:(46.8,88.9),1024:(45.0,81.6)}
        fig,ax=plt.subplots(1,2,figsize=(11,4.2))
        P=[r['ranks'] for r in rows]
        ax[0].plot(P,[100*r['compute_first'] for r in rows],'o--',label='csph, start (crowded)')
        ax[0].plot(P,[100*r['compute_last'] for r in rows],'o-',label='csph, after balancing')
        ax[0].plot(list(orig),[v[0] for v in orig.values()],'s--',color='grey',label='original, start')
        ax[0].plot(list(orig),[v[1] for v in orig.values()],'s-',color='black',label='original, end')
        ax[0].set_xscale('log',base=2); ax[0].set_xlabel('ranks'); ax[0].set_ylabel('compute share of step time, %'); ax[0].set_ylim(0,100); ax[0].legend(fontsize=8); ax[0].set_title(f'static test, {rows[0]["particles"]} particles, {net}')
        ax[1].plot(P,[r['speedup_last'] for r in rows],'o-',label='predicted, after balancing')
        ax[1].plot(P,[r['speedup_first'] for r in rows],'o--',label='predicted, start')
        ax[1].plot(P,P,':',color='grey',label='linear')
        ax[1].set_xscale('log',base=2); ax[1].set_yscale('log',base=2); ax[1].set_xlabel('ranks'); ax[1].set_ylabel('speed-up over 1 rank'); ax[1].legend(fontsize=8); ax[1].set_title('predicted strong scaling')
        fig.tight_layout(); fig.savefig(os.path.join(ROOT,'bench',f'emulation_scaling{tag}.png'),dpi=110)
        print(f'(e) wrote bench/emulation_scaling{tag}.csv and .png')
    except ImportError:
        print('(e) matplotlib missing: no plot')
if mode=='f':
    # 2 ranks for real and emulated; 1 vs 2 threads for real and emulated (ideal network)
    spacing=os.environ.get('EMU_SPACING','4e-6'); tend=os.environ.get('EMU_TEND','2e-8')
    scene=['inputs/balance_static.toml','--set',f'lattice.spacing={spacing}','--set',f't_end={tend}','--cells','8','--placement','crowded:0.5']
    env=dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT='1', OMPI_ALLOW_RUN_AS_ROOT_CONFIRM='1', RUST_LOG='warn')
    def real_mpi(out):
        subprocess.run(['mpirun','--oversubscribe','--mca','btl','self,vader','-np','2',B,'run']+scene+['--threads','1','--out',out,'--quiet'], check=True, capture_output=True, cwd=ROOT, env=env)
        st=list(csv.DictReader(open(os.path.join(ROOT,out,'steps.csv'))))
        return statistics.median(float(r['wall_s']) for r in st[1:])
    def real_threads(t, out):
        s,st,_=run(scene+['--threads',str(t)], out)
        return statistics.median(float(r['wall_s']) for r in st[1:])
    def emulated(P, net, out):
        s,st,_,em=emu(scene+['--threads','1','--emulate-ranks',str(P),'--network',net], out)
        return statistics.median(float(r['wall_s']) for r in st[1:])
    res={}
    for rep in range(3):
        print(f"(f) rep {rep} starts, load: {open('/proc/loadavg').read().strip()}", flush=True)
        for k,f in [('mpi2',lambda: real_mpi('out/bench_runtime/f_mpi2')),
                    ('emu2_shm',lambda: emulated(2,'custom,L=0.15,o=0.3,g=0.1,bw=2,eager=4096','out/bench_runtime/f_emu2')),
                    # session 6: the model before serialisation was charged, and with the
                    # progress thread's share of each rank's core (EMU_PROGRESS, 0.17)
                    ('emu2_shm_noenc',lambda: emulated(2,'custom,L=0.15,o=0.3,g=0.1,bw=2,eager=4096,encode=0','out/bench_runtime/f_emu2n')),
                    ('emu2_shm_prog',lambda: emulated(2,'custom,L=0.15,o=0.3,g=0.1,bw=2,eager=4096,progress='+os.environ.get('EMU_PROGRESS','0.17'),'out/bench_runtime/f_emu2p')),
                    ('thr1',lambda: real_threads(1,'out/bench_runtime/f_thr1')),
                    ('thr2',lambda: real_threads(2,'out/bench_runtime/f_thr2')),
                    ('emu1_ideal',lambda: emulated(1,'ideal','out/bench_runtime/f_emu1')),
                    ('emu2_ideal',lambda: emulated(2,'ideal','out/bench_runtime/f_emu2i'))]:
            res.setdefault(k,[]).append(f())
        print(f"(f) rep {rep}: " + ", ".join(f"{k} {v[-1]*1e3:.2f} ms/step" for k,v in res.items()) + f"; load after: {open('/proc/loadavg').read().strip()}", flush=True)
    m={k:statistics.median(v) for k,v in res.items()}
    print("(f) medians (ms/step, median step of each run, median of 3 runs): " + ", ".join(f"{k} {v*1e3:.2f}" for k,v in m.items()))
    print(f"(f) 2 ranks: predicted {m['emu2_shm']*1e3:.2f} vs measured {m['mpi2']*1e3:.2f} ms/step: error {m['emu2_shm']/m['mpi2']-1:+.1%}")
    print(f"(f) 2 ranks, serialisation not charged (encode=0, sessions 1-5): predicted {m['emu2_shm_noenc']*1e3:.2f}: error {m['emu2_shm_noenc']/m['mpi2']-1:+.1%}; with progress={os.environ.get('EMU_PROGRESS','0.17')}: predicted {m['emu2_shm_prog']*1e3:.2f}: error {m['emu2_shm_prog']/m['mpi2']-1:+.1%}")
    print(f"(f) 1 thread: predicted {m['emu1_ideal']*1e3:.2f} vs measured {m['thr1']*1e3:.2f}: error {m['emu1_ideal']/m['thr1']-1:+.1%}; 2 threads: predicted {m['emu2_ideal']*1e3:.2f} vs measured {m['thr2']*1e3:.2f}: error {m['emu2_ideal']/m['thr2']-1:+.1%}")
    print(f"(f) speed-up 1 -> 2: predicted {m['emu1_ideal']/m['emu2_ideal']:.2f}, measured threads {m['thr1']/m['thr2']:.2f}, measured ranks {m['thr1']/m['mpi2']:.2f}")
if mode=='r':
    # re-placing cells on ranks (issue 4): the jet scene on P emulated ranks with C cells
    # (several per rank); static generators (the work drifts between ranks as the jets form)
    # and balance mode, each with re-placement off and on (default threshold 0.05)
    P=int(os.environ.get('EMU_P','8')); C=int(os.environ.get('EMU_C','64'))
    spacing=os.environ.get('EMU_SPACING','3.5e-6')
    rows=[]
    for dm in [['static'],['balance','--sigma','0.5']]:
        for rep in ['off','0.05']:
            s,st,ld,em=emu(['inputs/jet_groove.toml','--set',f'lattice.spacing={spacing}','--cells',str(C),'--emulate-ranks',str(P),'--threads','2','--decomposition']+dm+['--balance-every','5','--replace',rep,'--trace-steps','0'], f'out/bench_runtime/r{dm[0]}{rep}')
            ri=[float(r['rank_imbalance']) for r in ld]
            half=ri[len(ri)//2:]
            row=dict(mode=dm[0], replace=rep, particles=s['n_particles'], steps=s['steps'], ms_per_step=em['time_per_step_s']*1e3,
                     ms_first=em['time_per_step_first_s']*1e3, ms_last=em['time_per_step_last_s']*1e3,
                     compute_first=em['compute_share_first'], compute_last=em['compute_share_last'],
                     rank_imbalance_second_half=statistics.median(half) if half else 0.0, moves=em.get('moves',0), moved_mb=em.get('moved_bytes',0)/1e6)
            rows.append(row)
            print(f"(r) {dm[0]:8s} replace {rep:5s}: {s['n_particles']} particles, {s['steps']} steps; {row['ms_per_step']:.3f} ms/step (first tenth {row['ms_first']:.3f}, last tenth {row['ms_last']:.3f}); compute share {row['compute_first']:.3f} -> {row['compute_last']:.3f}; rank imbalance (median, second half) {row['rank_imbalance_second_half']:.3f}; {row['moves']} cell moves, {row['moved_mb']:.1f} MB", flush=True)
    with open(os.path.join(ROOT,'bench','replacement_jet.csv'),'w') as f:
        w=csv.DictWriter(f, fieldnames=list(rows[0].keys())); w.writeheader(); w.writerows(rows)
if mode=='j':
    # the jet (issue 3's dynamic test) on emulated ranks, one cell per rank (as in the
    # original: one Voronoi cell per MPI rank): static / flow / balance, predicted time per
    # step and compute share in virtual time (CPU time of each rank's compute, modelled network)
    # EMU_PLACEMENT (grid | domain | crowded:F; default grid) is passed to all three modes, so
    # they start from the same generators; EMU_SET: scene overrides (space-separated key=value)
    C=int(os.environ.get('EMU_C','16')); net=os.environ.get('EMU_NET','ib-hdr')
    extra=os.environ.get('EMU_SET','').split()
    placement=os.environ.get('EMU_PLACEMENT','grid')
    modes=os.environ.get('EMU_MODES','static,flow,balance').split(',')
    print(f"(j) placement {placement}, overrides {extra}, load {open('/proc/loadavg').read().strip()}", flush=True)
    rows=[]
    for dm in [['static'],['flow'],['balance','--sigma',os.environ.get('EMU_SIGMA','0.5')]]:
        if dm[0] not in modes: continue
        args=['inputs/jet_groove.toml','--cells',str(C),'--emulate-ranks',str(C),'--network',net,'--threads',os.environ.get('EMU_THREADS','2'),'--decomposition']+dm+['--balance-every',os.environ.get('EMU_K','5'),'--trace-steps','0','--placement',placement]
        for e in extra: args+=['--set',e]
        s,st,ld,em=emu(args, f"out/bench_runtime/j{dm[0]}{os.environ.get('EMU_TAG','')}")
        walls=[float(r['wall_s']) for r in st[1:]]
        half=walls[len(walls)//2:]
        share=sum(float(r['compute_sum_s']) for r in st[1:])/sum(C*float(r['wall_s']) for r in st[1:])
        share_late=sum(float(r['compute_sum_s']) for r in st[len(st)//2:])/sum(C*float(r['wall_s']) for r in st[len(st)//2:])
        row=dict(mode=dm[0], cells=C, particles=s['n_particles'], steps=s['steps'], rebuilds=s['rebuilds'],
                 ms_per_step=em['time_per_step_s']*1e3, ms_second_half=sum(half)/len(half)*1e3,
                 compute_share=share, compute_share_second_half=share_late,
                 exchange_first=em['exchange_share_first'], exchange_last=em['exchange_share_last'],
                 wait_first=em['wait_share_first'], wait_last=em['wait_share_last'], halo_end=em['halo_fraction_end'])
        row['placement']=placement; row['wall_s']=s['wall_s']; row['load_after']=open('/proc/loadavg').read().split()[0]
        rows.append(row)
        print(f"(j) {dm[0]:8s}: {row['particles']} particles, {row['steps']} steps, {row['rebuilds']} rebuilds; {row['ms_per_step']:.3f} ms/step (second half {row['ms_second_half']:.3f}); compute share {share:.3f} (second half {share_late:.3f}); wait {row['wait_first']:.2f}->{row['wait_last']:.2f}, exchange {row['exchange_first']:.2f}->{row['exchange_last']:.2f}; halo/own at end {row['halo_end']:.2f}; wall {s['wall_s']:.0f} s", flush=True)
    base=rows[0]['ms_per_step']
    for r in rows: print(f"(j) {r['mode']}: {base/r['ms_per_step']:.2f}x {rows[0]['mode']}'s speed (second half {rows[0]['ms_second_half']/r['ms_second_half']:.2f}x)")
    with open(os.path.join(ROOT,'bench',f"jet_emulated{os.environ.get('EMU_TAG','')}.csv"),'w') as f:
        w=csv.DictWriter(f, fieldnames=list(rows[0].keys())); w.writeheader(); w.writerows(rows)
if mode=='d2':
    # (d) by CPU time instead of wall time (the shared machine's load moves wall time by
    # tens of per cent): user+sys seconds of the whole process per step, 1 worker thread
    import resource
    def cpu_run(args, out):
        before=resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run([B,'run']+args+['--out',out,'--quiet'], check=True, capture_output=True, cwd=ROOT)
        after=resource.getrusage(resource.RUSAGE_CHILDREN)
        s=json.load(open(os.path.join(ROOT,out)+'/summary.json'))
        return (after.ru_utime-before.ru_utime+after.ru_stime-before.ru_stime)/s['steps']
    spacing=os.environ.get('EMU_SPACING','2.2e-6'); tend=os.environ.get('EMU_TEND','5e-9')
    res={}
    for rep in range(int(os.environ.get('REPS','3'))):
        for name,args in [('single',[]),('1cell',['--cells','1','--threads','1']),('16cells',['--cells','16','--threads','1'])]:
            res.setdefault(name,[]).append(cpu_run(['inputs/balance_static.toml','--set',f'lattice.spacing={spacing}','--set',f't_end={tend}']+args, f'out/bench_runtime/d2{name}'))
        print(f"(d2) rep {rep}: " + ", ".join(f"{k} {v[-1]*1e3:.1f} CPU ms/step" for k,v in res.items()), flush=True)
    m={k:statistics.median(v) for k,v in res.items()}
    print("(d2) medians: " + ", ".join(f"{k} {v*1e3:.1f} CPU ms/step ({v/m['single']-1:+.1%})" for k,v in m.items()))
if mode=='d3':
    # (d) on equal terms: the single-cell driver's wall_s starts after its initial force pass
    # (stepper.initialise), the runtime's wall_s includes its step 0 (initial pass, first
    # pair lists) and start-up; here the runtime's time is the sum of its steps >= 1 from
    # steps.csv, the single-cell driver's its wall_s (steps >= 1 only). Wall time, 1 thread.
    spacing=os.environ.get('EMU_SPACING','2.2e-6'); tend=os.environ.get('EMU_TEND','5e-9')
    res={}
    for rep in range(int(os.environ.get('REPS','5'))):
        for name,args in [('single',[]),('1cell',['--cells','1','--threads','1']),('16cells',['--cells','16','--threads','1'])]:
            s,st,_=run(['inputs/balance_static.toml','--set',f'lattice.spacing={spacing}','--set',f't_end={tend}']+args, f'out/bench_runtime/d3{name}')
            per = s['wall_s']/s['steps'] if not st else sum(float(r['wall_s']) for r in st[1:])/(len(st)-1)
            res.setdefault(name,[]).append(per)
        print(f"(d3) rep {rep}: " + ", ".join(f"{k} {v[-1]*1e3:.1f} ms/step" for k,v in res.items()), flush=True)
    m={k:statistics.median(v) for k,v in res.items()}
    print("(d3) medians: " + ", ".join(f"{k} {v*1e3:.1f} ms/step ({v/m['single']-1:+.1%})" for k,v in m.items()))
