#!/bin/bash
# DML meta-training (Algorithm 2) on several GPU nodes: one srun task per node, each running torchrun with one
# process per GPU; the ranks split every global batch and reproduce the single-process update
# (docs/distributed.md). Resubmitting the same job resumes the run from its last checkpoint.
#
#   DATA=vkitti2:/data/vkitti2 OUT=runs/dml INIT_FROM=runs/lf sbatch --nodes 2 --gpus-per-node 4 \
#       scripts/slurm/train_dml.sbatch
#
# Environment: DATA (KIND:ROOT, required), OUT (run folder on a file system every node sees), INIT_FROM (a
# finished run to start from, optional), PROFILE (default paper), GPUS (processes per node, default: the GPUs
# SLURM gives each node), PORT (rendezvous port, default 29500), EXTRA (more `metacomp train` flags).
#
#SBATCH --job-name=metacomp-dml
#SBATCH --nodes=2
#SBATCH --ntasks-per-node=1
#SBATCH --gpus-per-node=4
#SBATCH --cpus-per-task=32
#SBATCH --time=24:00:00
#SBATCH --output=%x-%j.out

set -euo pipefail

: "${DATA:?set DATA=KIND:ROOT, e.g. vkitti2:/data/vkitti2}"
OUT=${OUT:-runs/dml_${SLURM_JOB_ID}}
PROFILE=${PROFILE:-paper}
GPUS=${GPUS:-${SLURM_GPUS_ON_NODE:-${SLURM_GPUS_PER_NODE:-4}}}
GPUS=${GPUS##*:}  # "--gpus-per-node a100:4" gives "a100:4"
PORT=${PORT:-29500}
HEAD=$(scontrol show hostnames "$SLURM_JOB_NODELIST" | sed -n 1p)  # sed reads all: no SIGPIPE under pipefail
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-$(( ${SLURM_CPUS_PER_TASK:-$GPUS} / GPUS > 0 ? ${SLURM_CPUS_PER_TASK:-$GPUS} / GPUS : 1 ))}

INIT_ARGS=()
if [[ -n "${INIT_FROM:-}" ]]; then
    INIT_ARGS=(--init-from "$INIT_FROM")
fi

echo "metacomp DML: ${SLURM_NNODES} node(s) x ${GPUS} GPU(s), rendezvous ${HEAD}:${PORT}, run folder ${OUT}"

# shellcheck disable=SC2086  # EXTRA is a list of flags
srun torchrun \
    --nnodes "$SLURM_NNODES" \
    --nproc_per_node "$GPUS" \
    --rdzv_id "$SLURM_JOB_ID" \
    --rdzv_backend c10d \
    --rdzv_endpoint "${HEAD}:${PORT}" \
    -m metacomp_lite.cli train --method dml --profile "$PROFILE" --data "$DATA" --out "$OUT" \
    ${INIT_ARGS[@]+"${INIT_ARGS[@]}"} --device auto --quiet ${EXTRA:-}
