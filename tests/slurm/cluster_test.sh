#!/bin/bash
# The workflow on a real Slurm (make test-cluster): a one-node Slurm on localhost (munged, slurmctld and
# slurmd from Debian's munge and slurm-wlm, configured by tests/slurm/slurm.conf in a scratch folder), the
# tiny ensemble of two beds (seeds 1 and 2) through Snakemake's --slurm with workflows/profiles/slurm in
# records mode, one stage job SIGKILLed mid-stage once its rolling checkpoint exists (Snakemake runs it
# again and the stage resumes from the checkpoint), the records merged into one index; then the same two
# beds run locally with pipeline.mk into one index written directly. The two indexes must hold the same
# capacities to the bit, the same table2 and ratios, and the same ok runs (none lost, none twice). Every
# daemon started here is stopped on the way out, whatever happens.
#
#   tests/slurm/cluster_test.sh BUILD_DIR        (from the repository root; as root or with the daemons'
#                                                 binaries runnable by this user)
set -euo pipefail
BUILD=${1:-build}
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
cd "$ROOT"
[[ "$BUILD" = /* ]] || BUILD="$ROOT/$BUILD"
for tool in munged mungekey slurmctld slurmd sbatch scontrol squeue snakemake sqlite3; do
  command -v "$tool" >/dev/null || { echo "cluster_test: $tool missing (make deps installs it)" >&2; exit 2; }
done
[ -x "$BUILD/pilebed-merge" ] || { echo "cluster_test: $BUILD/pilebed-merge missing (build first)" >&2; exit 2; }

T=$(mktemp -d "${TMPDIR:-/tmp}/pilebed-cluster.XXXXXX")
KEEP=${PILEBED_KEEP_CLUSTER_TEST:-0}
PIDS=()
stop_all() {
  local rc=$?
  # Daemons in the reverse order of their start, each by the pid it was started with.
  for ((i = ${#PIDS[@]} - 1; i >= 0; i--)); do kill "${PIDS[i]}" 2>/dev/null || true; done
  for p in "${PIDS[@]}"; do
    for _ in $(seq 50); do kill -0 "$p" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$p" 2>/dev/null || true
  done
  if [ "$rc" -ne 0 ]; then
    echo "cluster_test: FAILED (exit $rc); logs under $T" >&2
    for f in "$T"/snakemake.log "$T"/slurmctld.log "$T"/slurmd.log; do
      [ -f "$f" ] && { echo "--- tail of $f" >&2; tail -n 25 "$f" >&2; }
    done
  elif [ "$KEEP" = 0 ]; then
    rm -rf "$T"
  fi
  exit "$rc"
}
trap stop_all EXIT
trap 'exit 130' INT TERM

elapsed() { local ns=$(($(date +%s%N) - $1)); printf '%d.%d' $((ns / 1000000000)) $((ns / 100000000 % 10)); }
free_port() { python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
wait_for() {  # wait_for SECONDS WHAT COMMAND...: until the command succeeds
  local t=$1 what=$2; shift 2
  for _ in $(seq $((t * 10))); do "$@" >/dev/null 2>&1 && return 0; sleep 0.1; done
  echo "cluster_test: $what did not come up within $t s" >&2
  return 1
}

# --- munge: a key of our own, a socket in the scratch folder
mkdir -p "$T/munge" "$T/state" "$T/spool"
chmod 755 "$T/munge"
mungekey --create --keyfile="$T/munge/munge.key" >/dev/null
chmod 600 "$T/munge/munge.key"
munged --foreground --force --key-file="$T/munge/munge.key" --socket="$T/munge/munge.socket" \
  --pid-file="$T/munge/munged.pid" --log-file="$T/munge/munged.log" --seed-file="$T/munge/munged.seed" &
PIDS+=($!)
wait_for 20 munged munge --socket="$T/munge/munge.socket" -n

# --- slurm.conf from the template
HOST=$(hostname -s)
MEM_MB=$(awk '/^MemTotal:/ { print int($2 / 1024 * 0.8) }' /proc/meminfo)
sed -e "s|@DIR@|$T|g" -e "s|@HOST@|$HOST|g" -e "s|@USER@|$(id -un)|g" -e "s|@CPUS@|$(nproc)|g" \
    -e "s|@MEM_MB@|$MEM_MB|g" -e "s|@CTLD_PORT@|$(free_port)|g" -e "s|@SLURMD_PORT@|$(free_port)|g" \
    tests/slurm/slurm.conf > "$T/slurm.conf"
export SLURM_CONF="$T/slurm.conf"
slurmctld -D -i -f "$SLURM_CONF" >"$T/slurmctld.out" 2>&1 &
PIDS+=($!)
wait_for 30 slurmctld scontrol ping
slurmd -D -f "$SLURM_CONF" -N "$HOST" >"$T/slurmd.out" 2>&1 &
PIDS+=($!)
wait_for 60 "the node" bash -c "sinfo -h -N -o '%T' | grep -Eq '^(idle|mixed|allocated)'"
echo "cluster_test: Slurm up: $(sinfo -h -o '%P %D %c cores %m MB %T')"

# --- the ensemble through Slurm: two beds, records, one merged index
C="$T/cluster"
K="$T/killer.log"
export USER=${USER:-$(id -un)}
start=$(date +%s%N)
# One status check a second (Snakemake 7.21 turns any rate above 1 into one per 33 s).
snakemake --snakefile workflows/Snakefile --profile workflows/profiles/slurm \
  --config scale=tiny seeds="1 2" build="$BUILD" runs="$C" ckpt_s=1 index="$C/tiny/ensemble/index.sqlite" \
  --max-status-checks-per-second 1 --latency-wait 2 --jobs 4 >"$T/snakemake.log" 2>&1 &
SNAKE=$!
# The kill: the deposition of bed 2, once its rolling checkpoint exists. Its Slurm job is found from the
# stage's pid (scontrol pidinfo) and sent SIGKILL (scancel --signal=KILL): the job fails as a pre-empted
# or crashed one would, and Snakemake submits it again.
killed=""
partial="$C/tiny/seed2/bed.partial.h5"
for _ in $(seq 3000); do
  if [ -f "$partial" ]; then
    pid=$(pgrep -f "^$BUILD/pilebed-deposit .*$C/tiny/seed2/bed.h5" | head -n 1 || true)
    if [ -n "$pid" ]; then
      job=$(scontrol pidinfo "$pid" 2>/dev/null | sed -n 's/^Slurm JobId=\([0-9]*\).*/\1/p')
      if [ -n "$job" ]; then
        scancel --signal=KILL "$job" && killed=$job
        echo "killed Slurm job $job (pid $pid) with $(stat -c %s "$partial") bytes of rolling checkpoint" >"$K"
        break
      fi
    fi
  fi
  kill -0 "$SNAKE" 2>/dev/null || break
  sleep 0.1
done
wait "$SNAKE" || { echo "cluster_test: snakemake --slurm failed (see $T/snakemake.log)" >&2; exit 1; }
cluster_s=$(elapsed "$start")
[ -n "$killed" ] || { echo "cluster_test: the deposition of bed 2 was not caught running" >&2; exit 1; }
cat "$K"
grep -Eq "resum(ed|ing) .*at step" "$C/tiny/seed2/bed.log" ||
  { echo "cluster_test: the rerun deposition did not resume from its checkpoint ($C/tiny/seed2/bed.log)" >&2; exit 1; }
jobs_submitted=$(grep -c "has been submitted with SLURM jobid" "$T/snakemake.log" || true)
restarts=$(grep -c "^Trying to restart job" "$T/snakemake.log" || true)
[ "$restarts" -ge 1 ] || { echo "cluster_test: Snakemake did not submit the killed job again" >&2; exit 1; }
echo "cluster_test: Slurm run in ${cluster_s} s: $jobs_submitted Slurm jobs, job $killed killed, $restarts resubmitted;" \
  "the deposition of bed 2 $(grep -E 'resum(ed|ing) .*at step' "$C/tiny/seed2/bed.log" | sed 's/.*\] //' | head -n 1)"
cat "$C/tiny/ensemble/index.sqlite.merged"

# --- the same two beds locally, pipeline.mk, one index written directly
L="$T/local"
mkdir -p "$L/tiny/ensemble"
start=$(date +%s%N)
for seed in 1 2; do
  make --no-print-directory -f workflows/pipeline.mk SCALE=tiny SEED=$seed BUILD="$BUILD" RUNS="$L" CKPT_S=1 \
    INDEX="$L/tiny/ensemble/index.sqlite" -j2 >"$T/local-$seed.log" 2>&1 ||
    { echo "cluster_test: local run of seed $seed failed (see $T/local-$seed.log)" >&2; exit 1; }
done
local_s=$(elapsed "$start")
echo "cluster_test: local run (pipeline.mk -j2) in ${local_s} s"

# --- compare: every number by bed seed and case, never by run id (a merge gives ids anew)
q() { "$BUILD/pilebed-query" --index "$1" --format csv sql "$2"; }
compare() {  # compare WHAT SQL
  if ! diff <(q "$L/tiny/ensemble/index.sqlite" "$2") <(q "$C/tiny/ensemble/index.sqlite" "$2") >"$T/diff.txt"; then
    echo "cluster_test: $1 differ (local <, cluster >):" >&2
    cat "$T/diff.txt" >&2
    exit 1
  fi
  echo "cluster_test: $1 equal ($(q "$L/tiny/ensemble/index.sqlite" "$2" | tail -n +2 | wc -l) rows)"
}
BED="(SELECT b.seed FROM run_beds rb JOIN runs b ON b.run_id = rb.bed_run_id WHERE rb.run_id = r.run_id)"
compare "capacities" "SELECT $BED AS bed, c.name, k.kind, k.pile_index, k.role, k.settlement_m, k.R_p, k.R_fi, k.W,
  k.R_s, k.R_s_direct, k.R_fe, k.R_t, k.R_p_plus_R_s FROM capacities k JOIN runs r USING (run_id)
  JOIN cases c USING (case_id) ORDER BY 1, 2, 3, 4"
compare "table2" "SELECT (SELECT seed FROM runs WHERE run_id = t.bed_run_id) AS bed, t.scale, t.case_name, t.R_t,
  t.R_p, t.R_s, t.R_t_ratio, t.R_p_ratio, t.R_s_ratio FROM table2 t ORDER BY 1, 3"
compare "group ratios" "SELECT (SELECT seed FROM runs WHERE run_id = g.bed_run_id) AS bed, g.scale,
  g.three_open_R_t_ratio, g.three_closed_R_t_ratio, g.three_open_R_p_plus_R_s_ratio,
  g.three_closed_R_p_plus_R_s_ratio FROM group_ratios g ORDER BY 1"
compare "ok runs by stage, case and bed" "SELECT r.stage, c.name, r.seed, count(*) FROM runs r
  LEFT JOIN cases c USING (case_id) WHERE r.status = 'ok' GROUP BY 1, 2, 3 ORDER BY 1, 2, 3"
compare "lineage (stage chain of every load run)" "WITH RECURSIVE up (leaf, run_id, depth) AS (
  SELECT run_id, run_id, 0 FROM runs WHERE stage = 'load' AND status = 'ok'
  UNION ALL SELECT up.leaf, r.parent_run_id, up.depth + 1 FROM up JOIN runs r ON r.run_id = up.run_id
  WHERE r.parent_run_id IS NOT NULL)
  SELECT l.seed, c.name, group_concat(a.stage, '<') FROM (SELECT * FROM up ORDER BY leaf, depth) u
  JOIN runs a ON a.run_id = u.run_id JOIN runs l ON l.run_id = u.leaf JOIN cases c ON c.case_id = l.case_id
  GROUP BY u.leaf ORDER BY 1, 2"
ok_runs=$(q "$C/tiny/ensemble/index.sqlite" "SELECT count(*) FROM runs WHERE status = 'ok'" | tail -n 1)
[ "$ok_runs" = 26 ] || { echo "cluster_test: expected 26 ok runs (2 beds x 13 stages: 10 of the piles, 3 biaxial tests), got $ok_runs" >&2; exit 1; }
# Merging the records again adds nothing.
again=$("$BUILD/pilebed-merge" --index "$C/tiny/ensemble/index.sqlite" $(find "$C" -name '*.record.sqlite' | sort))
echo "$again"
case "$again" in *" 0 run(s) added, 26 already there"*) ;; *) echo "cluster_test: a second merge changed the index" >&2; exit 1 ;; esac
echo "cluster_test: PASSED (Slurm ${cluster_s} s, local ${local_s} s)"
