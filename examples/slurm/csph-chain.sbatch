#!/bin/bash
# Slurm batch script: a csph run longer than one job's time limit, as a chain of jobs.
#
#   cargo build --release --features mpi        # on a login node, against the cluster's MPI
#   sbatch examples/slurm/csph-chain.sbatch inputs/sedov3d.toml out/sedov3d
#
# The first job runs the scene; every job checkpoints before its time is up and exits with
# status 75 ("checkpointed, resume me"), and then submits the next job, which continues with
# `csph resume OUT`. A job that ends with 0 (finished) or with any other status (failed)
# submits nothing. Two safeguards stop a job in time, whichever comes first:
#   * --signal=USR1@180: Slurm sends SIGUSR1 to every task 180 s before the limit; csph
#     checkpoints at the next step boundary (a second signal exits at once);
#   * --time-limit: csph's own budget, from the job's remaining time, with a margin it
#     measures (3 × its slowest recent step + 2 × its last checkpoint write + 1 s).
# The resumed jobs may use another number of nodes (RANKS, CELLS): the particles are then
# decomposed afresh, and the result equals one uninterrupted run to round-off. The mode
# flags are the scene's [decomposition] table or whatever follows OUT.
#SBATCH --job-name=csph-chain
#SBATCH --nodes=2
#SBATCH --ntasks-per-node=32
#SBATCH --cpus-per-task=1
#SBATCH --time=04:00:00
#SBATCH --signal=USR1@180
#SBATCH --open-mode=append
#SBATCH --output=csph-chain-%x.out
set -uo pipefail

SCENE=${1:?usage: sbatch csph-chain.sbatch SCENE OUT [extra csph run flags]}
OUT=${2:?usage: sbatch csph-chain.sbatch SCENE OUT [extra csph run flags]}
shift 2
CSPH=${CSPH:-${SLURM_SUBMIT_DIR:-.}/target/release/csph}
RANKS=${SLURM_NTASKS:?not inside a Slurm allocation}
PARTICLES_PER_CELL=${PARTICLES_PER_CELL:-20000}
# srun's MPI plugin: pmix (Open MPI 4/5, MPICH with PMIx), pmi2 (older MPICH, Intel MPI);
# `srun --mpi=list` shows the site's
SRUN_MPI=${SRUN_MPI:-pmix}
# cells: one per PARTICLES_PER_CELL particles of the scene (with its --set overrides), at
# least one and at most 8 per rank (as in csph.sbatch)
if [ -z "${CELLS:-}" ]; then
  SETS=()
  ARGS=("$@")
  for ((i = 0; i < ${#ARGS[@]}; i++)); do
    if [ "${ARGS[$i]}" = "--set" ] && [ $((i + 1)) -lt ${#ARGS[@]} ]; then
      SETS+=(--set "${ARGS[$((i + 1))]}")
    fi
  done
  N=$("$CSPH" check "$SCENE" "${SETS[@]}" | sed -n 's/.*: ok (\([0-9]*\) particles.*/\1/p')
  [ -n "$N" ] || { echo "csph check $SCENE did not report a particle count" >&2; exit 1; }
  CELLS=$(( N / PARTICLES_PER_CELL ))
  [ "$CELLS" -ge "$RANKS" ] || CELLS=$RANKS
  [ "$CELLS" -le $((8 * RANKS)) ] || CELLS=$((8 * RANKS))
fi
MAX_JOBS=${MAX_JOBS:-20}          # a chain that makes no progress stops here
JOB_INDEX=${JOB_INDEX:-1}
# the script the next job runs: the file submitted (Slurm runs a spooled copy of it as $0)
if [ -z "${CHAIN_SCRIPT:-}" ]; then
  CHAIN_SCRIPT=$(scontrol show job "$SLURM_JOB_ID" 2>/dev/null | sed -n 's/.*Command=\([^ ]*\).*/\1/p')
  CHAIN_SCRIPT=${CHAIN_SCRIPT:-$0}
fi
export CHAIN_SCRIPT
export RUST_LOG=${RUST_LOG:-info}

# seconds in squeue's time format: [D-][HH:]MM:SS
seconds() {
  local t=$1 d=0 h=0 m=0 s=0
  if [[ $t == *-* ]]; then d=${t%%-*}; t=${t#*-}; fi
  IFS=: read -r -a f <<< "$t"
  case ${#f[@]} in
    3) h=${f[0]}; m=${f[1]}; s=${f[2]} ;;
    2) m=${f[0]}; s=${f[1]} ;;
    1) s=${f[0]} ;;
  esac
  echo $(( ((10#$d * 24 + 10#$h) * 60 + 10#$m) * 60 + 10#$s ))
}
# the job's remaining time, less a minute for the launch and the exit
LEFT=$(squeue -h -j "$SLURM_JOB_ID" -o %L)
LIMIT_S=$(( $(seconds "$LEFT") - 60 ))
if [ "$LIMIT_S" -lt 1 ]; then LIMIT_S=1; fi

if [ -f "$OUT/checkpoint.bin" ] && [ "$JOB_INDEX" -gt 1 ]; then
  echo "job $JOB_INDEX of the chain: resuming $OUT on $RANKS ranks, $CELLS cells"
  srun --mpi="$SRUN_MPI" --cpu-bind=cores "$CSPH" resume "$OUT" --cells "$CELLS" --time-limit "$LIMIT_S"
else
  echo "job $JOB_INDEX of the chain: running $SCENE into $OUT"
  srun --mpi="$SRUN_MPI" --cpu-bind=cores "$CSPH" run "$SCENE" --out "$OUT" --quiet --overwrite \
    --cells "$CELLS" --threads 1 --time-limit "$LIMIT_S" "$@"
fi
STATUS=$?

case $STATUS in
  0) echo "the run finished (job $JOB_INDEX)" ;;
  75)
    if [ "$JOB_INDEX" -ge "$MAX_JOBS" ]; then
      echo "checkpointed, but $MAX_JOBS jobs were run: not resubmitting" >&2
      exit 75
    fi
    echo "checkpointed: submitting job $((JOB_INDEX + 1))"
    sbatch --export=ALL,JOB_INDEX=$((JOB_INDEX + 1)),CELLS="$CELLS" "$CHAIN_SCRIPT" "$SCENE" "$OUT" "$@"
    ;;
  *) echo "the run failed with status $STATUS (job $JOB_INDEX): the chain stops" >&2 ;;
esac
exit $STATUS
