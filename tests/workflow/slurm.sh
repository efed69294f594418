#!/bin/bash
# The Slurm profile (scripts/profiles/slurm): a one-node Slurm cluster on localhost runs a tiny
# campaign, and its RESULTS tables and failures.csv match a local --cores 2 run of the same scans.
#   tests/workflow/slurm.sh BIN_DIR SOURCE_DIR
# Needs root (installs slurm-wlm and munge with apt-get when missing, starts munged if no munge
# daemon answers, runs slurmctld and slurmd from a temp folder on ports 16817/16818). Where the
# machine cannot do that it prints "SKIP: ..." and exits 77 (CTest: skipped). Every daemon it
# started is stopped by its process id on exit.
set -u
BIN=$(cd "$1" && pwd); SRC=$(cd "$2" && pwd)
export PHENOPOD_BIN=$BIN
PHENOPOD="$SRC/scripts/phenopod"
PROFILE="$SRC/scripts/profiles/slurm"
skip() { echo "SKIP: $*"; exit 77; }

[ "$(id -u)" = 0 ] || skip "not root (a local Slurm cluster needs root)"
if ! command -v slurmctld > /dev/null || ! command -v slurmd > /dev/null || ! command -v munged > /dev/null; then
  echo "installing slurm-wlm and munge with apt-get"
  DEBIAN_FRONTEND=noninteractive timeout 150 apt-get install -y -qq slurm-wlm munge > /tmp/phenopod-slurm-apt.log 2>&1 \
    || skip "apt-get install slurm-wlm munge failed (see /tmp/phenopod-slurm-apt.log)"
  rm -f /tmp/phenopod-slurm-apt.log
fi

T=$(mktemp -d /tmp/phenopod-slurm.XXXXXX)
chmod 755 "$T"   # slurmd reads its spool folder below it
PIDS=()          # daemons this script started, stopped in reverse order on exit
MUNGED_PID=
cleanup() {
  command -v scancel > /dev/null && [ -n "${SLURM_CONF:-}" ] && timeout 10 scancel --full -u root > /dev/null 2>&1
  for ((i = ${#PIDS[@]} - 1; i >= 0; i--)); do
    p=${PIDS[i]}; kill -TERM "$p" 2>/dev/null
    for _ in $(seq 50); do kill -0 "$p" 2>/dev/null || break; sleep 0.2; done
    kill -KILL "$p" 2>/dev/null; wait "$p" 2>/dev/null
  done
  if [ -n "$MUNGED_PID" ]; then
    kill -TERM "$MUNGED_PID" 2>/dev/null
    for _ in $(seq 50); do kill -0 "$MUNGED_PID" 2>/dev/null || break; sleep 0.2; done
    kill -KILL "$MUNGED_PID" 2>/dev/null
  fi
  [ -n "${KEEP:-}" ] && { echo "kept $T"; return; }
  rm -rf "$T"
}
trap cleanup EXIT

# --- munge: use a daemon that already answers, else start one as in /work/shared/slurm-local.md
if ! timeout 5 sh -c 'munge -n | unmunge' > /dev/null 2>&1; then
  mkdir -p /etc/munge /var/log/munge /var/lib/munge /run/munge
  [ -s /etc/munge/munge.key ] || head -c 1024 /dev/urandom > /etc/munge/munge.key
  chown -R munge:munge /etc/munge /var/log/munge /var/lib/munge /run/munge 2>/dev/null || skip "no munge user"
  chmod 400 /etc/munge/munge.key
  rm -f /run/munge/munged.pid
  timeout 10 su -s /bin/sh munge -c /usr/sbin/munged > "$T/munged.out" 2>&1 || skip "munged did not start: $(head -1 "$T/munged.out")"
  for _ in $(seq 50); do [ -s /run/munge/munged.pid ] && break; sleep 0.1; done
  MUNGED_PID=$(cat /run/munge/munged.pid 2>/dev/null)
  ok=
  for _ in $(seq 20); do timeout 5 sh -c 'munge -n | unmunge' > /dev/null 2>&1 && { ok=1; break; }; sleep 0.5; done
  [ -n "$ok" ] || skip "munge does not answer (munge -n | unmunge)"
fi

# --- a one-node cluster, all its state under $T
H=$(hostname -s); C=$(nproc)
M=$(( $(awk '/^MemTotal:/ { print int($2 / 1024) }' /proc/meminfo) - 1024 ))
[ "$M" -ge 2500 ] || skip "only $M MB of memory for Slurm (the profile's jobs ask up to 2000 MB)"
export SLURM_CONF=$T/slurm.conf
mkdir -p "$T/ctld" "$T/slurmd"
cat > "$SLURM_CONF" <<CONF
ClusterName=phenopodtest
SlurmctldHost=$H(127.0.0.1)
SlurmctldPort=16817
SlurmdPort=16818
SlurmUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
StateSaveLocation=$T/ctld
SlurmdSpoolDir=$T/slurmd
SlurmctldPidFile=$T/slurmctld.pid
SlurmdPidFile=$T/slurmd.pid
SlurmctldLogFile=$T/slurmctld.log
SlurmdLogFile=$T/slurmd.log
ReturnToService=2
MinJobAge=600
# Limits enforced as on a real cluster, and quickly: memory by polling the job's processes every
# second, the time limit checked without grace and followed by SIGKILL 5 s after SIGTERM.
JobAcctGatherType=jobacct_gather/linux
JobAcctGatherFrequency=1
JobAcctGatherParams=OverMemoryKill
OverTimeLimit=0
KillWait=5
NodeName=$H NodeAddr=127.0.0.1 CPUs=$C RealMemory=$M State=UNKNOWN
PartitionName=main Nodes=$H Default=YES MaxTime=INFINITE State=UP
CONF
slurmctld -D -c -f "$SLURM_CONF" > "$T/slurmctld.out" 2>&1 &
PIDS+=($!)
sleep 1
slurmd -D -f "$SLURM_CONF" > "$T/slurmd.out" 2>&1 &
PIDS+=($!)
up=
for _ in $(seq 60); do
  st=$(timeout 5 sinfo -h -N -o %t 2>/dev/null | head -1)
  [ "$st" = idle ] && { up=1; break; }
  for p in "${PIDS[@]}"; do kill -0 "$p" 2>/dev/null || break 2; done
  sleep 1
done
if [ -z "$up" ]; then
  echo "slurmctld log tail:"; tail -5 "$T/slurmctld.log" "$T/slurmctld.out" 2>/dev/null
  echo "slurmd log tail:"; tail -5 "$T/slurmd.log" "$T/slurmd.out" 2>/dev/null
  skip "the one-node Slurm cluster did not come up within 60 s (sinfo: '${st:-nothing}')"
fi
echo "slurm up: node $H idle ($C CPUs, $M MB)"

# --- the same two tiny scans, run locally and through Slurm
cd "$T"
fails=0
source "$SRC/tests/workflow/lib.sh" || exit 1  # check, tiny
mkdir camp
tiny 1 camp/a; tiny 2 camp/b

timeout 120 "$PHENOPOD" run camp --out L --cores 2 > local.out 2>&1; echo $? > local.rc
timeout 180 "$PHENOPOD" run camp --out S --cores 2 --profile "$PROFILE" > slurm.out 2>&1; echo $? > slurm.rc
njobs=$(grep -c "^\[job\] " local.out)
check "local run finished (exit 0 or 1)" '[ "$(cat local.rc)" -le 1 ]'
check "slurm run finished with the local run's exit code" '[ "$(cat slurm.rc)" = "$(cat local.rc)" ]'
check "snakemake submitted with sbatch" 'grep -q "Submitted job .* with external jobid" S/logs/snakemake.log'
check "one Slurm job log per job ($njobs)" '[ "$njobs" -gt 0 ] && [ "$(ls S/logs/slurm-*.out 2>/dev/null | wc -l)" = "$njobs" ]'
jobs_of() { grep "^\[job\] " "$1" | sed 's/ in [0-9.]* s//; s/ (log .*//' | sort; }   # without times and paths
check "same jobs and results reported" 'diff <(jobs_of local.out) <(jobs_of slurm.out)'
check "no job waited on for missing outputs" '! grep -q "output files are missing" S/logs/snakemake.log'
for f in failures.csv plants.csv phytomers.csv; do
  check "$f identical" 'cmp -s L/$f S/$f'
done
check "same stage markers" 'diff <(cd L && find scans -name "*.json" | sort) <(cd S && find scans -name "*.json" | sort)'
check "no job left in the queue" '[ -z "$(timeout 5 squeue -h -o %i 2>/dev/null)" ]'

# --- jobs that Slurm kills: segment of one scan runs past a 1-minute time limit, the other's
# grows past its memory request. Both must be in failures.csv with Slurm's reason, not hang.
mkdir bin3; for t in reconstruct phenotype simulate; do cp -p "$BIN/$t" bin3/; done
cat > bin3/segment <<'SH'
#!/bin/bash
case "$*" in
  *SIM-turntable-s1*) sleep 600;;
  *) exec /usr/bin/python3 -c "import time; b = b'x' * (2 << 30); time.sleep(120)";;
esac
SH
chmod +x bin3/segment
printf 'workflow:\n  resources:\n    segment: {runtime: 1, mem_mb: 500}\n' > limits.yaml
timeout 400 env PHENOPOD_BIN=$T/bin3 "$PHENOPOD" run camp --out S --cores 2 --profile "$PROFILE" \
  --config limits.yaml > limits.out 2>&1; echo $? > limits.rc
check "killed jobs: run exits 1" '[ "$(cat limits.rc)" = 1 ]'
check "time limit: failure with Slurm state TIMEOUT" 'grep -q "^SIM-turntable-s1,segment,.*Slurm job [0-9]*: TIMEOUT" S/failures.csv'
# With cgroups Slurm says OUT_OF_MEMORY; with proctrack/linuxproc (this test) the job is FAILED
# and slurmstepd's log line says why.
check "memory limit: failure with Slurm's reason" 'grep -Eq "^SIM-turntable-s2,segment,.*Slurm job [0-9]*: (OUT_OF_MEMORY|FAILED; .*exceeded memory limit)" S/failures.csv'
check "no segment marker after a kill" '[ -z "$(ls S/scans/*/segment/segment.json 2>/dev/null)" ]'
check "no job left in the queue after the kills" '[ -z "$(timeout 5 squeue -h -o %i 2>/dev/null)" ]'

if [ $fails -ne 0 ]; then
  echo "$fails check(s) failed; outputs:"
  for f in local.out slurm.out limits.out S/logs/snakemake.log; do echo "--- $f"; cat "$f"; done
  for f in S/logs/slurm-*.out; do [ -f "$f" ] && { echo "--- $f"; tail -20 "$f"; }; done
  for f in L/failures.csv S/failures.csv; do echo "--- $f"; cat "$f"; done
  exit 1
fi
echo "all slurm checks passed"
