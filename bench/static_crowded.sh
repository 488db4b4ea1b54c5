#!/usr/bin/env bash
# Issue 3's static test on the current runtime: the periodic tin slab at rest
# (inputs/balance_static.toml at 160 000 particles), cells crowded into half the box
# (--placement crowded:0.5), one cell per emulated rank on ib-hdr, pipelined time step.
# For each cell count the static run (the crowded decomposition kept) and the balanced run
# (K = 10, sigma 0.5, busy load) run side by side, one per core. Then
#   python3 bench/share_profile.py out/static_crowded/static_C C
#   python3 bench/share_profile.py out/static_crowded/balance_C C
# give the share over the run, per twentieth and over the last tenth.
# Usage (after cargo build --release): bash bench/static_crowded.sh [CELLS...]  (default 16 64)
set -euo pipefail
cd "$(dirname "$0")/.."
B=${CSPH:-target/release/csph}
common=(run inputs/balance_static.toml --network ib-hdr --threads 1 --placement crowded:0.5
  --set lattice.spacing=2.5e-6 --set t_end=2e-7 --set method.skin=1.0 --set method.pipelined_dt=true
  --trace-steps 0 --quiet)
for c in "${@:-16 64}"; do
  for C in $c; do
    taskset -c 0 "$B" "${common[@]}" --cells "$C" --emulate-ranks "$C" --decomposition static \
      --out "out/static_crowded/static_$C" &
    taskset -c 1 "$B" "${common[@]}" --cells "$C" --emulate-ranks "$C" --decomposition balance \
      --sigma 0.5 --balance-every 10 --balance-load busy --out "out/static_crowded/balance_$C"
    wait
    for m in static balance; do python3 bench/share_profile.py "out/static_crowded/${m}_$C" "$C"; done
  done
done
