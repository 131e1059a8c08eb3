#!/bin/bash
# dpnet on Slurm: one heterogeneous job, the learner on a GPU node and the actors on CPU nodes.
#
#   sbatch deploy/slurm/dpnet.sbatch CONFIG.yaml           # a new run
#   DPNET_RESUME=runs/NAME-JOBID sbatch deploy/slurm/dpnet.sbatch   # continue a run from its checkpoint
#
# Component 0 (the learner): one task with a GPU. Component 1 (the actors): one task per actor, so
# `--ntasks` below is the actor count. Edit the partitions, sizes and time for your site. `dpnet` must
# be on PATH on every node (activate the environment before sbatch: the job inherits it), or set
# DPNET_VENV to a virtual environment on the shared file system.
#
# The run directory is made on the shared file system (DPNET_RUNS_ROOT, default $SLURM_SUBMIT_DIR/runs)
# as `dpnet run` makes it; the job's throw-away CURVE keys are generated into RUN_DIR/keys before the
# learner starts, and both components read them from there.
#SBATCH --job-name=dpnet
#SBATCH --time=24:00:00
#SBATCH --output=dpnet-%j.out
#SBATCH --signal=B:TERM@120
#SBATCH --partition=gpu
#SBATCH --nodes=1
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=4
#SBATCH --gres=gpu:1
#SBATCH --mem=32G
#SBATCH hetjob
#SBATCH --partition=cpu
#SBATCH --ntasks=8
#SBATCH --cpus-per-task=1
#SBATCH --mem-per-cpu=4G
set -euo pipefail

if [ -n "${DPNET_VENV:-}" ]; then
    # shellcheck disable=SC1091
    source "$DPNET_VENV/bin/activate"
fi
PORT="${DPNET_PORT:-5555}"
RUNS_ROOT="${DPNET_RUNS_ROOT:-${SLURM_SUBMIT_DIR:-$PWD}/runs}"

if [ -n "${DPNET_RESUME:-}" ]; then
    RUN_DIR="$(realpath "$DPNET_RESUME")"
    CONFIG="$RUN_DIR/config.yaml"
    RESUME=(--resume)
else
    CONFIG="$(realpath "${1:?usage: sbatch dpnet.sbatch CONFIG.yaml (or DPNET_RESUME=RUN_DIR sbatch dpnet.sbatch)}")"
    RUN_DIR="$RUNS_ROOT/$(basename "$CONFIG" .yaml)-$SLURM_JOB_ID"
    RESUME=()
fi
KEYS="$RUN_DIR/keys"
mkdir -p "$RUN_DIR/logs"
rm -f "$RUN_DIR/endpoints.json"  # the learner writes it once its sockets are bound
if [ ! -e "$KEYS/learner.key_secret" ]; then
    dpnet keys generate "$KEYS" >/dev/null  # before the learner starts; a resumed run keeps its keys
fi

LEARNER_HOST="$(scontrol show hostnames "$SLURM_JOB_NODELIST_HET_GROUP_0" | head -n 1)"
ADDRESS="tcp://$LEARNER_HOST:$PORT"
echo "dpnet: run directory $RUN_DIR; learner at $ADDRESS; ${SLURM_NTASKS_HET_GROUP_1:-?} actors"

OMP_NUM_THREADS="${SLURM_CPUS_PER_TASK_HET_GROUP_0:-4}" srun --het-group=0 --ntasks=1 \
    dpnet learner --bind "tcp://0.0.0.0:$PORT" --keys "$KEYS" --config "$CONFIG" --run-dir "$RUN_DIR" \
    ${RESUME[@]+"${RESUME[@]}"} --exit-when-done --threads "${SLURM_CPUS_PER_TASK_HET_GROUP_0:-4}" --log-file "$RUN_DIR/logs/learner.log" &
LEARNER=$!
trap 'echo "dpnet: stopping (the learner checkpoints first)"; kill -TERM "$LEARNER" 2>/dev/null || true' TERM INT

for _ in $(seq 600); do  # up to 10 minutes to import torch and bind
    [ -e "$RUN_DIR/endpoints.json" ] && break
    kill -0 "$LEARNER" 2>/dev/null || { echo "dpnet: the learner exited; see $RUN_DIR/logs/learner.log" >&2; exit 1; }
    sleep 1
done
[ -e "$RUN_DIR/endpoints.json" ] || { echo "dpnet: the learner did not bind in time" >&2; kill -TERM "$LEARNER"; exit 1; }

OMP_NUM_THREADS=1 srun --het-group=1 --kill-on-bad-exit=0 --output="$RUN_DIR/logs/actor-%t.log" \
    dpnet actor --connect "$ADDRESS" --keys "$KEYS" --threads 1 &
ACTORS=$!

while :; do  # a trapped signal interrupts wait: wait again until the learner has exited
    wait "$LEARNER" && code=0 || code=$?
    kill -0 "$LEARNER" 2>/dev/null || break
done
# the learner told the actors to exit; give them a minute, then end the step
for _ in $(seq 60); do
    kill -0 "$ACTORS" 2>/dev/null || break
    sleep 1
done
kill -TERM "$ACTORS" 2>/dev/null || true
wait "$ACTORS" 2>/dev/null || true
echo "dpnet: learner exited with $code; run directory $RUN_DIR"
exit "$code"
