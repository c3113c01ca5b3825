#!/usr/bin/env bash
# The README's Slurm job array, on a real single-node Slurm (issue #16):
# munged, slurmctld and slurmd on this machine (Debian's slurm-wlm and munge,
# installed here when missing; needs root), a job array of one
# `testbed montecarlo --shard K/N` per task, an `aggregate` job that depends
# on the array (afterok), and the aggregated summary.json compared with a
# single-machine sweep of the same runs (every field but the wall-time ones,
# `*frame_ms*`, which no two computations share). Everything it starts is
# stopped by process id at exit. Used by `tests/slurm_localhost.rs` (ignored:
# it installs system packages and starts daemons):
#   cargo test --release --test slurm_localhost -- --ignored --nocapture
# or by hand: TESTBED_BIN=target/release/testbed bash .ci/slurm_sweep.sh
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=$(realpath "${TESTBED_BIN:-target/release/testbed}")
RUNS=${RUNS:-8}
SHARDS=${SHARDS:-4}
export DEBIAN_FRONTEND=noninteractive

if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
  apt-get update -q && apt-get install -y -q --no-install-recommends slurm-wlm munge
fi

WORK=$(mktemp -d /tmp/slurm-sweep.XXXXXX)
HOST=$(hostname -s)
CPUS=$(nproc)
mkdir -p "$WORK"/{state,spool,log,sweep} /run/munge
chmod 0755 /run/munge
MUNGE_PID=""
cleanup() {
  set +e
  if [ -f "$WORK/slurmctld.pid" ] || [ -f "$WORK/slurmd.pid" ]; then
    SLURM_CONF="$WORK/slurm.conf" scontrol shutdown >/dev/null 2>&1
    sleep 2
  fi
  for f in "$WORK/slurmd.pid" "$WORK/slurmctld.pid"; do
    [ -f "$f" ] && kill "$(cat "$f")" 2>/dev/null
  done
  [ -n "$MUNGE_PID" ] && kill "$MUNGE_PID" 2>/dev/null
}
trap cleanup EXIT

cat > "$WORK/slurm.conf" <<EOF
ClusterName=testbed
SlurmctldHost=$HOST
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$WORK/state
SlurmdSpoolDir=$WORK/spool
SlurmctldPidFile=$WORK/slurmctld.pid
SlurmdPidFile=$WORK/slurmd.pid
SlurmctldLogFile=$WORK/log/slurmctld.log
SlurmdLogFile=$WORK/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
MpiDefault=none
ReturnToService=2
MinJobAge=600
NodeName=$HOST CPUs=$CPUS State=UNKNOWN
PartitionName=local Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF="$WORK/slurm.conf"

# munge: a key if the package left none, then the daemon (root needs --force).
[ -s /etc/munge/munge.key ] || (mungekey --create 2>/dev/null || dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 2>/dev/null)
chmod 0400 /etc/munge/munge.key
munged --force --pid-file="$WORK/munged.pid" --socket=/run/munge/munge.socket.2
sleep 1
MUNGE_PID=$(cat "$WORK/munged.pid")
slurmctld -f "$SLURM_CONF"
slurmd -f "$SLURM_CONF"
for _ in $(seq 60); do
  sinfo -h -o %T 2>/dev/null | grep -qE '^(idle|mixed|allocated)' && break
  sleep 1
done
sinfo

SC="$WORK/quick_loop_1lap.toml"
sed 's/^laps = 4$/laps = 1/' scenarios/quick_loop.toml > "$SC"
ARGS=(--estimators msckf,schmidt --runs "$RUNS")

# The README's job array (task K: runs k with k mod N == K), then the merge.
ARRAY=$(sbatch --parsable --array=0-$((SHARDS - 1)) --output="$WORK/log/shard_%a.out" \
  --wrap="$BIN montecarlo $SC ${ARGS[*]} --jobs 1 --shard \${SLURM_ARRAY_TASK_ID}/$SHARDS --out $WORK/sweep/s\${SLURM_ARRAY_TASK_ID}")
MERGE=$(sbatch --parsable --dependency=afterok:"$ARRAY" --output="$WORK/log/aggregate.out" \
  --wrap="$BIN aggregate $WORK/sweep/s* --out $WORK/sweep/all")
echo "array job $ARRAY, aggregate job $MERGE (afterok)"

# Meanwhile, the single-machine sweep.
"$BIN" montecarlo "$SC" "${ARGS[@]}" --jobs 1 --out "$WORK/single" >/dev/null

for _ in $(seq 1800); do
  state=$(scontrol show job "$MERGE" 2>/dev/null | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p')
  case "$state" in COMPLETED | FAILED | CANCELLED | TIMEOUT | NODE_FAIL | OUT_OF_MEMORY) break ;; esac
  sleep 1
done
echo "aggregate job: $state"
cat "$WORK/log/aggregate.out"
[ "$state" = COMPLETED ] || { tail -n 20 "$WORK"/log/*; exit 1; }

python3 - "$WORK/single/summary.json" "$WORK/sweep/all/summary.json" <<'PY'
import json, sys
def masked(x):
    if isinstance(x, dict):
        return {k: masked(v) for k, v in x.items() if "frame_ms" not in k}
    if isinstance(x, list):
        return [masked(v) for v in x]
    return x
a, b = (masked(json.load(open(p))) for p in sys.argv[1:3])
if a != b:
    for k in sorted(set(a) | set(b)):
        if a.get(k) != b.get(k):
            print(f"differs: {k}: {str(a.get(k))[:200]} | {str(b.get(k))[:200]}")
    sys.exit(1)
print(f"slurm: the aggregated summary of {a.get('runs')} runs equals the single-machine sweep's (wall-time fields masked)")
PY
