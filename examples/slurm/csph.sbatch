#!/bin/bash
# Slurm batch script: csph on MPI ranks (one rank per core, several Voronoi cells per rank).
#
#   cargo build --release --features mpi        # on a login node, against the cluster's MPI
#   sbatch examples/slurm/csph.sbatch inputs/balance_static.toml out/static-128
#   sbatch --nodes=8 examples/slurm/csph.sbatch inputs/balance_static.toml out/static-256 \
#       --decomposition static                  # any run flag after OUT, mode flags included
#
# Every rank loads the same scene and builds every particle, keeps the cells placed on it
# (by generator position); rank 0 runs the coordinator and the writer and alone writes
# outputs into OUT. The header below asks for 4 nodes x 32 tasks = 128 ranks.
#
# Settings (environment variables, all optional):
#   CELLS               Voronoi cells; default from the scene's size: one cell per
#                       PARTICLES_PER_CELL particles (default 20000, where the balanced jet
#                       keeps a compute share above 0.93, BENCHMARKS.md), at least one and at
#                       most 8 per rank
#   SRUN_MPI            srun's MPI plugin (default pmix: Open MPI 4/5 and MPICH built with
#                       PMIx; pmi2 for older MPICH / Intel MPI; `srun --mpi=list` shows the
#                       site's); "none" uses the MPI's own mpirun instead of srun
#   DECOMPOSITION       the mode flags used when none are given after OUT (default
#                       "--decomposition balance --sigma 0.5 --balance-every 10"); set it
#                       empty to use the scene's own [decomposition] table
#   CSPH                the binary (default $SLURM_SUBMIT_DIR/target/release/csph)
#SBATCH --job-name=csph
#SBATCH --nodes=4
#SBATCH --ntasks-per-node=32
#SBATCH --cpus-per-task=1
#SBATCH --time=02:00:00
#SBATCH --output=csph-%j.out
#SBATCH --error=csph-%j.err
set -euo pipefail

SCENE=${1:?usage: sbatch csph.sbatch SCENE OUT [csph run flags]}
OUT=${2:?usage: sbatch csph.sbatch SCENE OUT [csph run flags]}
shift 2
CSPH=${CSPH:-${SLURM_SUBMIT_DIR:-.}/target/release/csph}
RANKS=${SLURM_NTASKS:?not inside a Slurm allocation}
PARTICLES_PER_CELL=${PARTICLES_PER_CELL:-20000}
SRUN_MPI=${SRUN_MPI:-pmix}

# the scene's --set overrides, for counting its particles
SETS=()
ARGS=("$@")
for ((i = 0; i < ${#ARGS[@]}; i++)); do
  if [ "${ARGS[$i]}" = "--set" ] && [ $((i + 1)) -lt ${#ARGS[@]} ]; then
    SETS+=(--set "${ARGS[$((i + 1))]}")
  fi
done
if [ -z "${CELLS:-}" ]; then
  N=$("$CSPH" check "$SCENE" "${SETS[@]}" | sed -n 's/.*: ok (\([0-9]*\) particles.*/\1/p')
  [ -n "$N" ] || { echo "csph check $SCENE did not report a particle count" >&2; exit 1; }
  CELLS=$(( N / PARTICLES_PER_CELL ))
  [ "$CELLS" -ge "$RANKS" ] || CELLS=$RANKS
  [ "$CELLS" -le $((8 * RANKS)) ] || CELLS=$((8 * RANKS))
  echo "$N particles: $CELLS cells on $RANKS ranks"
fi

# mode flags: the user's, else DECOMPOSITION's defaults
MODE=()
case " $* " in
  *" --decomposition "*|*" --sigma "*|*" --balance-every "*) ;;
  *) read -r -a MODE <<< "${DECOMPOSITION-"--decomposition balance --sigma 0.5 --balance-every 10"}" ;;
esac

# module load openmpi        # site-specific: the MPI csph was built against
export RUST_LOG=${RUST_LOG:-info}

RUN=("$CSPH" run "$SCENE" --out "$OUT" --quiet --cells "$CELLS" --threads 1 "${MODE[@]}" "$@")
if [ "$SRUN_MPI" = none ]; then
  mpirun -np "$RANKS" "${RUN[@]}"
else
  srun --mpi="$SRUN_MPI" --cpu-bind=cores "${RUN[@]}"
fi
