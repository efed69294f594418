#!/usr/bin/env bash
# `segment leaves --scan`: each bad frame gets a clear message naming its problem, the other
# frames still run (exit 0); a scan whose frames are all bad exits 3. Usage: leaves_bad_input.sh BIN_DIR
set -u
BIN=${1:?usage: leaves_bad_input.sh BIN_DIR}
TMP=$(mktemp -d "${TMPDIR:-/tmp}/phenopod-leaves-XXXXXX")
trap 'rm -rf "$TMP"' EXIT
failed=0
check() { if eval "$2"; then echo "ok   $1"; else echo "FAIL $1"; failed=$((failed + 1)); cat "$TMP/err" | head -20; fi; }

"$BIN/simulate" rgbd --out "$TMP/scan" --seed 3 --frames 6 >/dev/null 2>&1 || { echo "FAIL simulate"; exit 1; }
S="$TMP/scan"
# f01: colour of another size; f02: depth_scale missing; f03: absurd depth_scale; f04: all-zero depth; f05: 8-bit depth.
/usr/bin/python3 - "$S" <<'PY'
import json, sys, numpy as np
from PIL import Image
s = sys.argv[1]
doc = json.load(open(f"{s}/scan.json"))
c = doc["captures"]
Image.open(f"{s}/color/f01.png").resize((320, 240)).save(f"{s}/color/f01.png")
del c[2]["depth_scale"]
c[3]["depth_scale"] = 1000.0
Image.fromarray(np.zeros((480, 640), np.uint16)).save(f"{s}/depth/f04.png")
d = np.array(Image.open(f"{s}/depth/f05.png"))
Image.fromarray((d // 16).astype(np.uint8)).save(f"{s}/depth/f05.png")
json.dump(doc, open(f"{s}/scan.json", "w"))
PY
"$BIN/segment" leaves --in "$TMP/work" --scan "$S" >"$TMP/out" 2>"$TMP/err"
rc=$?
check "good frame still runs (exit 0)" "[ $rc -eq 0 ] && [ -f $TMP/work/segment/leaves/f00.instances.png ] && [ -f $TMP/work/segment/leaves/leaves.json ]"
check "bad frames have no output" "! ls $TMP/work/segment/leaves/f0[1-5].instances.png >/dev/null 2>&1"
check "size mismatch named" "grep -q 'f01.png.*is 320x240\|depth is 640x480 but the colour image f01.png is 320x240' $TMP/err"
check "missing depth_scale named" "grep -q \"capture 'f02': depth_scale is missing\" $TMP/err"
check "absurd depth_scale named" "grep -q \"capture 'f03': depth_scale 1000.0 is absurd\" $TMP/err"
check "all-invalid depth named" "grep -q 'f04.png.*every depth pixel is 0' $TMP/err"
check "8-bit depth named" "grep -q 'f05.png.*depth is 8-bit' $TMP/err"
check "csv has only f00 rows" "! cut -d, -f2 $TMP/work/segment/leaves/leaves.csv | tail -n +2 | grep -qv f00"
# Only bad frames: exit 3, no marker.
/usr/bin/python3 - "$S" <<'PY'
import json, sys
s = sys.argv[1]
doc = json.load(open(f"{s}/scan.json"))
doc["captures"] = doc["captures"][1:]
json.dump(doc, open(f"{s}/scan.json", "w"))
PY
"$BIN/segment" leaves --in "$TMP/work2" --scan "$S" >"$TMP/out" 2>"$TMP/err"
rc=$?
check "all frames bad -> exit 3, no marker" "[ $rc -eq 3 ] && [ ! -f $TMP/work2/segment/leaves/leaves.json ]"
exit $failed
