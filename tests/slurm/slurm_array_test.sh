#!/usr/bin/env bash
# A real single-node Slurm (Debian's slurm-wlm + munge) runs scripts/slurm/submit.sh: a 4-task
# job array of `atc sweep --shard I/4` and the dependent `atc merge`, into a folder whose name
# holds sbatch's %-patterns ("out %j 50%x%%": the logs must land in it). The merged file must
# equal the single-process sweep of the same configuration bit for bit (tests/slurm/same_sweep.py);
# submitting again changes nothing; a changed configuration is refused before anything is
# submitted, and an array task submitted by hand on the old shard refuses (exit 2) so that its
# dependent merge is cancelled.
#   bash tests/slurm/slurm_array_test.sh ATC PYTHON SOURCE_DIR
# Needs root (slurmd). The daemons are private to this test: munged on its own socket with its
# own key, slurmctld and slurmd on free ports with a slurm.conf written to a temporary folder
# (SLURM_CONF); /etc/slurm, /etc/munge and /run/munge are not touched. Every daemon is stopped
# by its PID on exit, whatever happens (trap). Exits 77 (ctest: skipped) with a line saying why
# when slurm-wlm or munge is missing, not root, or the daemons cannot be brought up; any failure
# after the node is up is a test failure (exit 1). Facts behind the settings:
# no systemd and no cgroups on these machines (docs/slurm.md: proctrack/linuxproc, task/none).
set -euo pipefail
atc=$1 python=$2 src=$3
submit="$src/scripts/slurm/submit.sh"
skip() { echo "SKIPPED: Slurm test: $*"; exit 77; }
fail() { echo "FAILED: Slurm test: $*"; exit 1; }
started=$(date +%s.%N)

for tool in slurmctld slurmd sbatch squeue sinfo scontrol munged munge unmunge; do
  command -v "$tool" >/dev/null || skip "'$tool' is not installed (scripts/setup.sh installs slurm-wlm and munge)"
done
[ "$(id -u)" -eq 0 ] || skip "slurmd needs root (running as $(id -un))"

dir=$(mktemp -d /tmp/atc-slurm-test.XXXXXX)
chmod 755 "$dir"  # munged requires its socket's folder to be searchable by all
out_dir="$dir/out %j 50%x%%"  # sbatch would expand these: submit.sh writes them %%
pids=()
cleanup() {
  local code=$? pid
  for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done
  for pid in "${pids[@]}"; do  # they exit about 2 s after SIGTERM; 10 s at most, then SIGKILL
    for _ in $(seq 100); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    kill -9 "$pid" 2>/dev/null || true
  done
  if [ "$code" -ne 0 ] && [ "$code" -ne 77 ]; then
    for f in "$dir"/*.log "$out_dir"/mc.h5.shards/logs/*; do
      [ -f "$f" ] && { echo "---- $f (last 20 lines)"; tail -20 "$f"; }
    done
  fi
  rm -rf "$dir"
  exit "$code"
}
trap cleanup EXIT
trap 'exit 1' INT TERM

# ---- munge: a private daemon with its own key and socket
dd if=/dev/urandom of="$dir/munge.key" bs=1024 count=1 status=none
chmod 0400 "$dir/munge.key"
sock="$dir/munge.socket"
munged -F --socket="$sock" --key-file="$dir/munge.key" --pid-file="$dir/munged.pid" \
  --log-file="$dir/munged.log" --seed-file="$dir/munged.seed" >"$dir/munged.out.log" 2>&1 &
pids+=($!)
for _ in $(seq 50); do munge -n -S "$sock" 2>/dev/null | unmunge -S "$sock" >/dev/null 2>&1 && break; sleep 0.1; done
munge -n -S "$sock" | unmunge -S "$sock" >/dev/null 2>&1 || skip "munged did not start (see $dir/munged.log)"

# ---- slurm.conf: one node (this host), one partition, no accounting, no cgroups
host=$(hostname -s)
read -r ctld_port slurmd_port < <("$python" -c '
import socket
s = [socket.socket() for _ in range(2)]
for x in s: x.bind(("127.0.0.1", 0))
print(*[x.getsockname()[1] for x in s])')
mkdir -p "$dir/state" "$dir/spool" "$out_dir"
cat >"$dir/slurm.conf" <<CONF
ClusterName=atctest
SlurmctldHost=$host
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
SlurmUser=root
AuthType=auth/munge
AuthInfo=socket=$sock
CredType=cred/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
MailProg=/bin/true
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/slurmctld.log
SlurmdLogFile=$dir/slurmd.log
SchedulerType=sched/backfill
MinJobAge=600
NodeName=$host CPUs=2 Sockets=1 CoresPerSocket=2 ThreadsPerCore=1 RealMemory=1000 State=UNKNOWN
PartitionName=test Nodes=$host Default=YES MaxTime=10 State=UP
CONF
export SLURM_CONF="$dir/slurm.conf"
slurmctld -D -i >"$dir/slurmctld.out.log" 2>&1 &
pids+=($!)
slurmd -D -N "$host" >"$dir/slurmd.out.log" 2>&1 &
pids+=($!)
state=
for _ in $(seq 300); do  # 30 s at most
  state=$(sinfo -h -n "$host" -o %t 2>/dev/null || true)
  [ "$state" = idle ] && break
  sleep 0.1
done
[ "$state" = idle ] || skip "the single-node Slurm did not come up within 30 s (node state '$state'; logs: $dir)"
echo "slurm: node $host idle $("$python" -c "print(f'{$(date +%s.%N) - $started:.1f}')") s after the start"

# ---- the sweep: 24 runs of 2 s at 50 Hz over both initial estimates, two of which diverge (as in
# tests/cli/atc_sweep_test.cc): the array tasks must treat atc's exit 3 as a result.
cat >"$dir/mc.ini" <<'INI'
[solver]
t_final = 2
[output]
rate_hz = 50
[sweep]
runs = 24
seed = 2020
initial.theta_d_hat = factor uniform 0.2 1.8
initial.theta_k_hat = factor uniform 0.2 1.8
INI
ref_code=0
"$atc" sweep -q --threads 1 --config "$dir/mc.ini" -o "$dir/ref.h5" || ref_code=$?
[ "$ref_code" -eq 3 ] || fail "the single-process sweep exited $ref_code, not 3 (some runs failed)"

ATC="$atc" bash "$submit" "$dir/mc.ini" "$out_dir/mc.h5" 4 --time=5 >"$dir/submit.log" 2>&1 ||
  { cat "$dir/submit.log"; fail "submit.sh exited non-zero"; }
cat "$dir/submit.log"
array=$(awk '$1 == "array" {print $2}' "$dir/submit.log")
merge=$(awk '$1 == "merge" {print $2}' "$dir/submit.log")
[ -n "$array" ] && [ -n "$merge" ] || fail "submit.sh did not print the two job ids"
# The merge must wait for the array: it is held by its dependency while any task is pending.
scontrol show job "$merge" | grep -q "Dependency=afterok:${array}" || fail "the merge job does not depend on the array"

for _ in $(seq 1200); do  # 120 s at most
  [ -z "$(squeue -h -j "$array,$merge" -o %i 2>/dev/null)" ] && break
  sleep 0.1
done
[ -z "$(squeue -h -j "$array,$merge" -o %i 2>/dev/null)" ] && echo "slurm: both jobs left the queue" ||
  fail "the jobs did not finish within 120 s: $(squeue -h -j "$array,$merge" 2>&1 | tr '\n' ';')"

# Every task of the array (0..3) and the merge completed with exit 0.
for i in 0 1 2 3; do
  s=$(scontrol -o show job "${array}_$i")
  echo "$s" | grep -q "JobState=COMPLETED" || fail "array task $i: $(echo "$s" | grep -o 'JobState=[A-Z]*\|ExitCode=[0-9:]*' | tr '\n' ' ')"
  [ -f "$out_dir/mc.h5.shards/shard-$i-of-4.h5" ] || fail "no shard-$i-of-4.h5"
done
scontrol -o show job "$merge" | grep -q "JobState=COMPLETED" || fail "merge job: $(scontrol -o show job "$merge")"
[ -f "$out_dir/mc.h5" ] || fail "no merged file"
grep -h "atc-sweep: " "$out_dir"/mc.h5.shards/logs/sweep-*.out
grep -q "atc exited 3" "$out_dir"/mc.h5.shards/logs/merge-*.out || fail "the merge did not report the failed runs"

"$python" "$src/tests/slurm/same_sweep.py" "$dir/ref.h5" "$out_dir/mc.h5" || fail "the merged file differs from the single-process sweep"

# Submitting again finds every shard complete and the merged file in place, and changes nothing.
before=$(sha256sum "$out_dir/mc.h5")
ATC="$atc" bash "$submit" "$dir/mc.ini" "$out_dir/mc.h5" 4 >"$dir/resubmit.log" 2>&1 || fail "resubmission failed"
merge2=$(awk '$1 == "merge" {print $2}' "$dir/resubmit.log")
for _ in $(seq 1200); do
  [ -z "$(squeue -h -j "$merge2" -o %i 2>/dev/null)" ] && break
  sleep 0.1
done
scontrol -o show job "$merge2" | grep -q "JobState=COMPLETED" || fail "resubmitted merge: $(scontrol -o show job "$merge2")"
[ "$(grep -l "is this sweep's and complete; nothing to do" "$out_dir"/mc.h5.shards/logs/sweep-*.out | wc -l)" -eq 4 ] ||
  fail "the resubmitted tasks did not skip their complete shards"
[ "$before" = "$(sha256sum "$out_dir/mc.h5")" ] || fail "the resubmission changed the merged file"

# A changed configuration: submit.sh refuses before submitting (exit 2); an array task
# submitted by hand on the old shard refuses (exit 2), and its dependent merge is cancelled.
sed 's/t_final = 2/t_final = 1.5/' "$dir/mc.ini" >"$dir/changed.ini"
code=0
ATC="$atc" bash "$submit" "$dir/changed.ini" "$out_dir/mc.h5" 4 >"$dir/changed.log" 2>&1 || code=$?
[ $code -eq 2 ] && grep -q "belongs to another sweep" "$dir/changed.log" ||
  { cat "$dir/changed.log"; fail "a changed configuration: submit.sh exited $code, not 2 with the reason"; }
task=$(sbatch --parsable --array=2 --output="$dir/task-%A_%a.out" "$src/scripts/slurm/array.sh" "$atc" "$dir/changed.ini" \
  "$out_dir/mc.h5.shards" 4)
task=${task%%;*}
after=$(sbatch --parsable --dependency="afterok:$task" --kill-on-invalid-dep=yes --output="$dir/after-%j.out" \
  "$src/scripts/slurm/merge.sh" "$atc" "$out_dir/mc.h5" "$out_dir/mc.h5.shards" 4 "$dir/changed.ini")
after=${after%%;*}
for _ in $(seq 1200); do
  [ -z "$(squeue -h -j "$task,$after" -o %i 2>/dev/null)" ] && break
  sleep 0.1
done
scontrol -o show job "${task}_2" | grep -q "JobState=FAILED.*ExitCode=2:0" ||
  fail "the task on another sweep's shard: $(scontrol -o show job "${task}_2" | grep -o 'JobState=[A-Z]*\|ExitCode=[0-9:]*' | tr '\n' ' ')"
grep -q "belongs to another sweep" "$dir/task-${task}_2.out" || fail "the refused task's log does not say why"
scontrol -o show job "$after" | grep -q "JobState=CANCELLED" || fail "the merge after a refused task: $(scontrol -o show job "$after" | grep -o 'JobState=[A-Z]*')"
[ "$before" = "$(sha256sum "$out_dir/mc.h5")" ] || fail "a refused submission changed the merged file"

echo "PASSED: Slurm test: 4-task array + merge equals the single-process sweep bit for bit ($(
  "$python" -c "print(f'{$(date +%s.%N) - $started:.1f}')") s)"
