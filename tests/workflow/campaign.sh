#!/bin/bash
# Campaign runner (scripts/phenopod run, issue #7): make-style reruns that agree with the stages'
# own skip logic, failure isolation, SIGKILL safety and --dry-run, on tiny simulated scans.
#   tests/workflow/campaign.sh BIN_DIR SOURCE_DIR
set -u
BIN=$(cd "$1" && pwd); SRC=$(cd "$2" && pwd)
export PHENOPOD_BIN=$BIN
PHENOPOD="$SRC/scripts/phenopod"
T=$(mktemp -d /tmp/phenopod-workflow.XXXXXX)
trap "rm -rf \"$T\"" EXIT; [ -n "${KEEP:-}" ] && trap - EXIT
cd "$T"
fails=0
source "$SRC/tests/workflow/lib.sh" || exit 1  # check, tiny, with_failing_phenotype
with_failing_phenotype "$T/bin"
mtime() { stat -c %Y.%y "$1" 2>/dev/null || echo missing; }
run() { local log=$1; shift; "$PHENOPOD" run "$@" > "$log" 2>&1; echo $? > "$log.rc"; }
jobs_of() { grep -c "^\[job\] $1 " "$2"; }   # finished jobs of a stage in a run's output

mkdir camp
tiny 1 camp/a; tiny 2 camp/b
A=SIM-turntable-s1; B=SIM-turntable-s2   # the simulator names scans by seed
RA=R/scans/$A/reconstruct/reconstruct.json; RB=R/scans/$B/reconstruct/reconstruct.json

echo "== (a) first run"
run a.out camp --out R --cores 2
check "exit 1 (stage failures)" '[ "$(cat a.out.rc)" = 1 ]'
check "reconstruct ran for both" '[ "$(jobs_of reconstruct a.out)" = 2 ] && [ -f $RA ] && [ -f $RB ]'
check "segment ran, phenotype failed for both, in failures.csv with exit 1 and the error line" \
  '[ -f R/scans/$A/segment/segment.json ] && [ "$(grep -c "^SIM-turntable-s[12],phenotype,1,.\?phenotype: error: .*injected failure" R/failures.csv)" = 2 ]'
check "failures.csv header" '[ "$(head -1 R/failures.csv)" = "scan,stage,exit_code,first_error_line,log_path" ]'
check "stage logs in RESULTS/logs" '[ -s R/logs/$A.reconstruct.log ] && grep -q "injected failure" R/logs/$B.phenotype.log'
check "header-only plants.csv with FORMATS.md columns" \
  '[ "$(cat R/plants.csv)" = "scan_id,plot,plant,date,crop,environment,plant_height_cm,stem_diameter_mean_mm,stem_diameter_base_mm,node_count,leaf_count,leaf_area_total_cm2,internode_length_mean_cm,points,status,warnings" ]'
check "header-only phytomers.csv with FORMATS.md columns" \
  '[ "$(cat R/phytomers.csv)" = "scan_id,plot,plant,date,phytomer,node_height_cm,internode_length_cm,stem_diameter_mm,leaf_length_cm,leaf_max_width_cm,leaf_area_cm2,leaf_angle_deg,leaf_azimuth_deg,leaf_points" ]'
check "progress: overall count with ETA" 'grep -q "scans finished 2 of 2 (2 failed).*ETA" a.out'

echo "== (b) no change"
ma=$(mtime $RA); mb=$(mtime $RB)
sleep 1.1
run b.out camp --out R --cores 2
check "no reconstruct job" '[ "$(jobs_of reconstruct b.out)" = 0 ]'
check "reconstruct markers untouched" '[ "$(mtime $RA)" = "$ma" ] && [ "$(mtime $RB)" = "$mb" ]'
check "failed phenotype retried for both, complete segment not" '[ "$(jobs_of phenotype b.out)" = 2 ] && [ "$(jobs_of segment b.out)" = 0 ] && [ "$(grep -c ",phenotype,1," R/failures.csv)" = 2 ]'

echo "== (b2) rebuilt binary, same bytes: the stage says up to date, Snakemake does not loop"
mkdir bin2; for t in reconstruct segment phenotype simulate; do cp -p "$BIN/$t" bin2/; done
touch bin2/reconstruct
PHENOPOD_BIN=$T/bin2 run b2.out camp --out R --cores 2
PHENOPOD_BIN=$T/bin2 run b3.out camp --out R --cores 2
check "reconstruct reran after touch; the stage itself said up to date" '[ "$(jobs_of reconstruct b2.out)" = 2 ] && grep -q "up to date" R/logs/$A.reconstruct.log && [ "$(mtime $RA)" != "$ma" ]'
check "next run: no reconstruct job" '[ "$(jobs_of reconstruct b3.out)" = 0 ]'

echo "== (c) changed settings"
printf 'reconstruct:\n  turntable:\n    icp_iterations: 30\n' > c1.yaml
run c1.out camp --out R --config c1.yaml --cores 2
check "reconstruct setting reruns reconstruct of both" '[ "$(jobs_of reconstruct c1.out)" = 2 ]'
check "marker records the new setting" 'grep -q "\"icp_iterations\": *30" $RA'
printf 'reconstruct:\n  turntable:\n    icp_iterations: 30\nsegment:\n  crf:\n    iterations: 4\n' > c2.yaml
ma=$(mtime $RA); mb=$(mtime $RB)
run c2dry.out camp --out R --config c2.yaml --dry-run
check "dry run: segment, not reconstruct; new segment config written" \
  '[ "$(grep -c "would run segment" c2dry.out)" = 2 ] && ! grep -q "would run reconstruct" c2dry.out && grep -q "iterations: 4" R/.workflow/segment.yaml'
run c2.out camp --out R --config c2.yaml --cores 2
check "segment setting reruns segment only" '[ "$(jobs_of reconstruct c2.out)" = 0 ] && [ "$(jobs_of segment c2.out)" = 2 ]'
check "reconstruct markers untouched" '[ "$(mtime $RA)" = "$ma" ] && [ "$(mtime $RB)" = "$mb" ]'

echo "== (d) a new scan"
tiny 3 camp/c
run d.out camp --out R --config c2.yaml --cores 2
check "reconstruct runs only for the new scan" \
  '[ "$(jobs_of reconstruct d.out)" = 1 ] && grep -q "^\[job\] reconstruct SIM-turntable-s3: ok" d.out'
check "three failures" '[ "$(grep -c ",phenotype,1," R/failures.csv)" = 3 ]'

echo "== (e) SIGKILL in the middle of reconstruct"
"$BIN/simulate" turntable --seed 9 --out big/k > /dev/null 2>&1   # default 640x480, a few seconds
K=SIM-turntable-s9; RK=R2/scans/$K/reconstruct/reconstruct.json
run e0.out big --out R2 --cores 1
check "big scan reconstructed" '[ -f $RK ]'
printf 'reconstruct:\n  turntable:\n    icp_iterations: 30\n' > e.yaml
setsid "$PHENOPOD" run big --out R2 --config e.yaml --cores 1 > e1.out 2>&1 &
pg=$!
# Wait until the stage itself is at work: it has logged past the wrapper's command line and
# deleted its marker (before that, the wrapper may briefly restore the old, still valid one).
# Slow to start on a loaded machine.
started() { [ ! -f $RK ] && [ "$(wc -l < R2/logs/$K.reconstruct.log 2>/dev/null || echo 0)" -ge 2 ]; }
for _ in $(seq 1200); do started && break; sleep 0.1; done
sleep 1
kill -KILL -- -$pg; wait $pg 2>/dev/null
sleep 0.5
complete_ply() {  # binary PLY whose body holds exactly the declared vertices
  /usr/bin/python3 - "$1" <<'PY'
import sys
size = {"char":1,"uchar":1,"int8":1,"uint8":1,"short":2,"ushort":2,"int16":2,"uint16":2,
        "int":4,"uint":4,"int32":4,"uint32":4,"float":4,"float32":4,"double":8,"float64":8}
data = open(sys.argv[1], "rb").read()
end = data.index(b"end_header\n") + len(b"end_header\n")
n = stride = 0
for line in data[:end].decode().splitlines():
    w = line.split()
    if w[:2] == ["element", "vertex"]: n = int(w[2])
    elif w[:1] == ["property"]: stride += size[w[1]]
sys.exit(0 if len(data) - end == n * stride else 1)
PY
}
if [ -f $RK ]; then
  echo "note: the run finished before the kill landed"
  check "marker only with a complete cloud" 'complete_ply R2/scans/$K/reconstruct/cloud.ply && grep -q "\"icp_iterations\": *30" $RK'
else
  check "killed mid-stage: no reconstruct marker" '[ ! -f $RK ]'
fi
live_in_group() { ps -e -o pgid=,stat= | awk -v g=$pg '$1 == g && $2 !~ /^Z/ { n++ } END { exit n ? 0 : 1 }'; }
check "no snakemake or stage process left (zombies aside)" "! live_in_group"
run e2.out big --out R2 --config e.yaml --cores 1
check "next run redoes it" 'grep -q "^\[job\] reconstruct $K: ok" e2.out && [ -f $RK ] && grep -q "\"icp_iterations\": *30" $RK && complete_ply R2/scans/$K/reconstruct/cloud.ply'

echo "== (e2) a job that dies without a result (as under a Slurm memory or time limit)"
# segment of A kills its wrapper (run_stage.py) with SIGKILL, so no status is written; segment
# of B is SIGKILLed itself, which the wrapper sees. Both must land in failures.csv.
mkdir bin3; for t in reconstruct phenotype simulate; do cp -p "$BIN/$t" bin3/; done
printf '#!/bin/bash\ncase "$*" in *%s*) kill -9 $PPID; sleep 5;; *) kill -9 $$;; esac\n' "$A" > bin3/segment
chmod +x bin3/segment
PHENOPOD_BIN=$T/bin3 run e3.out camp --out R --cores 2
check "wrapper killed: failure with exit 137 and why" \
  'grep -q "^$A,segment,137,\"error: the job ended without a result (killed by SIGKILL, a time or memory limit" R/failures.csv'
check "stage killed: failure with the signal and a hint" \
  'grep -q "^$B,segment,137,\"error: killed by signal 9 (SIGKILL: out of memory" R/failures.csv'
check "no running status left behind" '[ -z "$(ls R/.workflow/status/*.running.json 2>/dev/null)" ]'
check "no segment marker" '[ ! -f R/scans/$A/segment/segment.json ] && [ ! -f R/scans/$B/segment/segment.json ]'
check "progress reports each (A, B and the scan added in (d))" '[ "$(grep -c "^\[job\] segment .*FAILED exit 137" e3.out)" = 3 ]'

echo "== (f) --dry-run"
mkdir -p other/sv/gt
printf '{"format": "phenopod.scan", "version": 1, "scan_id": "video-1", "kind": "stem_video"}\n' > other/sv/scan.json
cp other/sv/scan.json other/sv/gt/scan.json    # under gt/: must be ignored (else a duplicate id)
run f.out camp other --out R3 --dry-run
check "dry run exits 0" '[ "$(cat f.out.rc)" = 0 ]'
check "lists the jobs with reasons" '[ "$(grep -c "would run reconstruct .*Missing output files" f.out)" = 3 ]'
check "stem_video gets its stem_width job" 'grep -q "would run stem_width  video-1" f.out'
check "nothing ran" '[ ! -e R3/scans ]'
ma=$(mtime $RA)
run f2.out camp --out R --config c2.yaml --dry-run
check "dry run on R runs nothing" '[ "$(mtime $RA)" = "$ma" ] && [ "$(grep -c "would run phenotype" f2.out)" = 3 ] && ! grep -q "^\[job\]" f2.out'

if [ $fails -ne 0 ]; then
  echo "$fails check(s) failed; outputs:"; for f in *.out; do echo "--- $f"; cat "$f"; done
  exit 1
fi
echo "all workflow checks passed"
