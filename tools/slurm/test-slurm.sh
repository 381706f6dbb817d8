#!/usr/bin/env bash
# A real Slurm test: start a one-node cluster on this machine (munge, slurmctld and slurmd
# on localhost, as root; Debian's slurm-wlm and munge packages), submit
# tools/slurm/epbr-array.sbatch over a manifest of 12 frames in 3 shards, check that every
# frame exists exactly once and is byte-identical to a sequential run, then delete two
# outputs and resubmit: --skip-existing redoes exactly those two.
#
#   tools/slurm/test-slurm.sh [EPBR_BINARY]      (default: target/debug/epbr)
set -euo pipefail
cd "$(dirname "$0")/../.."
repo=$PWD
epbr=$(realpath "${1:-target/debug/epbr}")
[ -x "$epbr" ] || { echo "no epbr binary at $epbr (cargo build first)" >&2; exit 1; }
[ "$(id -u)" = 0 ] || { echo "run as root: the test starts slurmctld and slurmd" >&2; exit 1; }
for tool in munged slurmctld slurmd sbatch; do
  command -v "$tool" >/dev/null || { echo "$tool missing: apt-get install slurm-wlm munge" >&2; exit 1; }
done
work=$(mktemp -d /tmp/epbr-slurm.XXXXXX)
passed=false
cleanup() {
  local pids=()
  for d in slurmd slurmctld; do
    if [ -f "$work/$d.pid" ]; then
      pids+=("$(cat "$work/$d.pid")")
      kill "${pids[-1]}" 2>/dev/null || true
    fi
  done
  # slurmctld saves its state on the way out: wait for both daemons to be gone before the
  # folder goes, or the removal races the last writes.
  for _ in $(seq 100); do
    local alive=false
    for pid in "${pids[@]}"; do kill -0 "$pid" 2>/dev/null && alive=true; done
    $alive || break
    sleep 0.1
  done
  if $passed; then
    rm -rf "$work" 2>/dev/null || { sleep 1; rm -rf "$work"; } || echo "warning: could not remove $work" >&2
  else
    echo "slurm test failed; its files are in $work" >&2
  fi
}
trap cleanup EXIT

# munge: the shared-key authentication Slurm uses.
if ! pgrep -x munged >/dev/null; then
  if [ ! -f /etc/munge/munge.key ]; then
    mungekey --create 2>/dev/null || create-munge-key -f
    chown munge:munge /etc/munge/munge.key && chmod 400 /etc/munge/munge.key
  fi
  mkdir -p /run/munge && chown munge:munge /run/munge
  runuser -u munge -- /usr/sbin/munged
fi

# A private cluster configuration: this host is the controller and the only node.
host=$(hostname -s)
node=$(slurmd -C | head -1)
mkdir -p "$work/ctld" "$work/d"
cat > "$work/slurm.conf" <<CONF
ClusterName=epbrtest
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$work/ctld
SlurmdSpoolDir=$work/d
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/slurmctld.log
SlurmdLogFile=$work/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MpiDefault=none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
ReturnToService=2
$node NodeAddr=127.0.0.1 State=UNKNOWN
PartitionName=test Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF=$work/slurm.conf
slurmctld
slurmd
for _ in $(seq 60); do
  sinfo -h -o %T 2>/dev/null | grep -qE '^idle' && break
  sleep 1
done
sinfo -h -o %T | grep -qE '^idle' || { echo "the node did not come up:"; tail -20 "$work/slurmctld.log" "$work/slurmd.log"; exit 1; }

# 12 frames: the bundled scene under 12 names, four with an output name of their own.
mkdir -p "$work/frames"
: > "$work/frames.txt"
for k in $(seq -w 0 11); do
  ln -s "$repo/assets/shopfront" "$work/frames/shop$k"
  if [ $((10#$k % 4)) = 0 ]; then
    printf 'frames/shop%s\tnamed/frame%s.exr\n' "$k" "$k" >> "$work/frames.txt"
  else
    printf 'frames/shop%s\n' "$k" >> "$work/frames.txt"
  fi
done
"$epbr" composite --manifest "$work/frames.txt" -o "$work/sequential" --prefetch 0 --quality draft 2> "$work/sequential.err"

submit() {
  EPBR="$epbr" sbatch --wait --array=0-2 --output="$work/task-%A_%a.out" \
    "$repo/tools/slurm/epbr-array.sbatch" "$work/frames.txt" "$work/out" --quality draft >/dev/null
}
submit
count=$(find "$work/out" -type f | wc -l)
[ "$count" = 12 ] || { echo "expected 12 frames, found $count:"; find "$work/out"; cat "$work"/task-*.out; exit 1; }
(cd "$work/sequential" && find . -type f) | while read -r f; do
  cmp -s "$work/sequential/$f" "$work/out/$f" || { echo "$f differs from the sequential run"; exit 1; }
done
for i in 0 1 2; do
  grep -q "shard $i/3 from SLURM_ARRAY_TASK_ID=$i" "$work"/task-*_$i.out || { echo "task $i did not say its shard"; cat "$work"/task-*_$i.out; exit 1; }
done
done_lines=$(cat "$work"/out-logs/*.jsonl | grep -c '"status":"done"')
[ "$done_lines" = 12 ] || { echo "expected 12 done log lines, found $done_lines"; exit 1; }

# Two frames lost; the resubmitted array redoes exactly those two.
rm "$work/out/shop03.exr" "$work/out/named/frame08.exr"
rm -r "$work/out-logs"
submit
redone=$(cat "$work"/out-logs/*.jsonl | grep '"status":"done"' | sed 's/.*"output":"\([^"]*\)".*/\1/' | sort | xargs -n1 basename | tr '\n' ' ')
skipped=$(cat "$work"/out-logs/*.jsonl | grep -c '"status":"skipped"')
[ "$redone" = "frame08.exr shop03.exr " ] || { echo "redone: '$redone', expected frame08.exr shop03.exr"; exit 1; }
[ "$skipped" = 10 ] || { echo "skipped $skipped, expected 10"; exit 1; }
cmp -s "$work/sequential/shop03.exr" "$work/out/shop03.exr"
cmp -s "$work/sequential/named/frame08.exr" "$work/out/named/frame08.exr"
echo "slurm: 12 frames in 3 array tasks, identical to the sequential run; a resubmission redid exactly the 2 deleted frames"
passed=true
