#!/usr/bin/env bash
# A short simulated row pass through `phenotype stem-width` and `stem-width-evaluate`, with
# bounded figures (the full targets are scripts/eval-stem-width's, on held-out 3 m plots), the
# FORMATS.md headers and the stage's skip on rerun. Usage: stem_width_pass.sh BIN_DIR
set -u
BIN=${1:?usage: stem_width_pass.sh BIN_DIR}
T=$(mktemp -d "${TMPDIR:-/tmp}/phenopod-stemwidth-XXXXXX")
trap 'rm -rf "$T"' EXIT
cd "$T"
fails=0
check() { if eval "$2"; then echo "ok   $1"; else echo "FAIL $1"; fails=$((fails + 1)); fi; }
# Regression bounds for this 1 m pass (17 stems), set just under what the method measured
# (LIDAR 99.9 %, flow 98.0 %, 16 of 17 found, 0 double counts; the round before: 98.8 %, 97.0 %,
# 16 of 17, 0; before that: 99.0 %, 99.3 %,
# 17 of 17, 1; before the edge cut, solidity filter, 21 px dilation and track merging: 92.5 %,
# 90.8 %, 16 of 17, 2): they catch a regression, they are not the targets (98 % / 95 % /
# 90 % / 0 double counts, which scripts/eval-stem-width checks on held-out 3 m plots).
MIN_MATCH_LIDAR=99
MIN_MATCH_FLOW=97.5
MIN_FOUND_PCT=94
MAX_DOUBLE_COUNTS=0

"$BIN/simulate" stem-video --out scan --seed 5 > sim.out 2>&1 || { cat sim.out; exit 1; }
"$BIN/phenotype" stem-width --scan scan --out work > run.out 2>&1 || { cat run.out; exit 1; }
D=work/phenotype/stem_width
check "marker written" '[ -f $D/stem_width.json ]'
check "stems.csv header (FORMATS.md)" '[ "$(head -1 $D/stems.csv)" = "scan_id,plot,stem,x_m,frames,width_flow_mm,width_lidar_mm" ]'
check "plot_stem_width.csv header (FORMATS.md)" \
  '[ "$(head -1 $D/plot_stem_width.csv)" = "scan_id,plot,stems,width_flow_mean_mm,width_flow_sd_mm,width_lidar_mean_mm,width_lidar_sd_mm" ]'
check "frames.csv has a row per frame at least" '[ $(wc -l < $D/frames.csv) -gt 250 ]'
check "frames.csv: every row has the header's fields" "awk -F, 'NR==1{n=NF} NF!=n{bad=1} END{exit bad}' $D/frames.csv"
check "histogram written" '[ -s $D/histogram.png ]'
"$BIN/phenotype" stem-width-evaluate --gt scan/gt --in work --out eval.json > eval.out 2>&1 || { cat eval.out; exit 1; }
cat eval.out
fig() { /usr/bin/python3 -c "import json,sys; print(json.load(open('eval.json'))['$1'])"; }
ge() { /usr/bin/python3 -c "import sys; sys.exit(0 if float('$1') >= float('$2') else 1)"; }
check "plot-mean match with LIDAR >= $MIN_MATCH_LIDAR %" 'ge $(fig plot_mean_match_lidar_pct) $MIN_MATCH_LIDAR'
check "plot-mean match with flow >= $MIN_MATCH_FLOW %" 'ge $(fig plot_mean_match_flow_pct) $MIN_MATCH_FLOW'
check "visible stems found >= $MIN_FOUND_PCT %" 'ge $(fig visible_found_pct) $MIN_FOUND_PCT'
check "double counts <= $MAX_DOUBLE_COUNTS" '[ "$(fig double_counts)" -le $MAX_DOUBLE_COUNTS ]'
"$BIN/phenotype" stem-width --scan scan --out work > rerun.out 2>&1
check "rerun is up to date" 'grep -qi "up to date" rerun.out'
if [ $fails -ne 0 ]; then echo "$fails check(s) failed"; cat run.out; exit 1; fi
echo "all stem-width pass checks passed"
