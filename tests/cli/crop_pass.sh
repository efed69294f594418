#!/usr/bin/env bash
# segment crop end to end on a tiny simulated broccoli pass (issue #8): outputs, up-to-date
# skip, bounded figures against ground truth, bad input (wrong crop, a missing frame, a truncated
# frame, every frame bad) and the tof chain of the campaign runner.
#   tests/cli/crop_pass.sh BIN_DIR SOURCE_DIR
set -uo pipefail
BIN="$1"; SRC="$2"
T="$(mktemp -d /tmp/phenopod-crop.XXXXXX)"
trap 'rm -rf "$T"' EXIT
fails=0
check() { if eval "$2"; then echo "ok   $1"; else echo "FAIL $1"; fails=$((fails + 1)); fi; }
cd "$T"
SIMSET=(--set simulate.tof.row_length_m=0.5 --set simulate.tof.frame_interval_s=1.0)
"$BIN/simulate" tof --crop broccoli --seed 21 --out scan "${SIMSET[@]}" --log-level warn > /dev/null || { echo "FAIL simulate"; exit 1; }
check "scan passes reconstruct validate" '"$BIN/reconstruct" validate scan > /dev/null 2>&1'
"$BIN/reconstruct" --scan scan --out w --log-level warn || { echo "FAIL reconstruct"; exit 1; }
"$BIN/segment" crop --in w --log-level warn; rc=$?
check "segment crop exits 0" '[ $rc = 0 ]'
check "marker, labels PNG per frame, crops.csv" '[ -f w/segment/crop/crop.json ] && [ "$(ls w/segment/crop/*.labels.png | wc -l)" = 5 ] && [ -f w/segment/crop/crops.csv ]'
check "crops.csv has FORMATS.md columns" '[ "$(head -1 w/segment/crop/crops.csv)" = "scan_id,plot,plant,x_m,y_m,frames,area_cm2,height_cm" ]'
check "second run is up to date" '"$BIN/segment" crop --in w 2>&1 | grep -q "up to date"'
"$BIN/segment" crop-evaluate --in w --gt scan/gt --json eval.json > eval.txt || echo "FAIL crop-evaluate"
cat eval.txt
# Bounds below the figures measured on this pass (seed 21): see docs/crop-weed.md.
/usr/bin/python3 - eval.json <<'PY' || fails=$((fails + 1))
import json, sys
d = json.load(open(sys.argv[1]))["ours"]
checks = [("crop pixel precision", d["pixel_precision_pct"], ">=", 90.0),
          ("crop pixel recall", d["pixel_recall_pct"], ">=", 65.0),
          ("recognition per frame", d["per_frame_recognition_pct"], ">=", 80.0),
          ("frames with a false detection", d["false_detection_frames_pct"], "<=", 20.0)]
bad = 0
for name, v, op, bound in checks:
    ok = v >= bound if op == ">=" else v <= bound
    bad += not ok
    print("%s %s: %.1f (%s %.1f)" % ("ok  " if ok else "FAIL", name, v, op, bound))
sys.exit(1 if bad else 0)
PY

echo "== bad input"
"$BIN/segment" crop --in w --crop tomato 2> e1; rc=$?
check "unknown --crop: exit 2 naming the choices" '[ $rc = 2 ] && grep -q "broccoli|greenbean" e1'
cp -r scan scan2; sed -i 's/"crop": *"broccoli"/"crop": "sorghum"/' scan2/scan.json
"$BIN/reconstruct" --scan scan2 --out w2 --log-level warn
"$BIN/segment" crop --in w2 2> e2; rc=$?
check "scan crop not broccoli/greenbean: exit 3 naming scan.json" '[ $rc = 3 ] && grep -q "scan.json: field .crop." e2 && [ ! -f w2/segment/crop/crop.json ]'
rm w/reconstruct/frames/f0002.pcd
head -c 3000 w/reconstruct/frames/f0001.pcd > t.pcd && mv t.pcd w/reconstruct/frames/f0001.pcd
"$BIN/segment" crop --in w 2> e3; rc=$?
check "missing and truncated frames are skipped and listed (exit 0)" \
  '[ $rc = 0 ] && grep -q "^f0002,skipped,.*missing" w/segment/crop/frames.csv && grep -q "^f0001,skipped,.*f0001.pcd" w/segment/crop/frames.csv && grep -q "skipped frame f0001" e3'
"$BIN/segment" crop --in w --set segment.crop.skip_bad_frames=false 2> e4; rc=$?
check "strict: a bad frame is exit 3 naming it, no marker" '[ $rc = 3 ] && grep -q "f000[12].pcd" e4 && [ ! -f w/segment/crop/crop.json ]'
for f in w/reconstruct/frames/*.pcd; do echo "garbage" > "$f"; done
"$BIN/segment" crop --in w 2> e5; rc=$?
check "every frame bad: exit 3 listing them" '[ $rc = 3 ] && grep -q "5 of 5 frames are bad" e5 && [ ! -f w/segment/crop/crop.json ]'

echo "== campaign runner: tof chain"
PHENOPOD_BIN="$BIN" "$SRC/scripts/phenopod" run scan --out R --cores 1 > run.out 2>&1; rc=$?
check "phenopod run: reconstruct then crop, exit 0" '[ $rc = 0 ] && [ -f R/scans/SIM-tof-broccoli-s21/segment/crop/crop.json ]'
check "RESULTS/crops.csv collects the plants" '[ "$(head -1 R/crops.csv)" = "scan_id,plot,plant,x_m,y_m,frames,area_cm2,height_cm" ] && [ "$(wc -l < R/crops.csv)" -ge 2 ]'
[ $fails = 0 ] || { cat run.out; echo "$fails failure(s)"; exit 1; }
echo "all ok"
