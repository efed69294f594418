#!/usr/bin/env bash
# End to end on the committed greenhouse sample: reconstruct fuses it with bounded figures
# against its ground truth, and a second run is skipped as up to date.
# Bounds: measured plant accuracy 0.954 and completeness 0.940 at 5 mm; mean pose error 0.40 deg.
set -uo pipefail
BIN="$1"
SCENE="$2/sample_scenes/turntable-greenhouse-s5"
WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT
fail=0
"$BIN/reconstruct" --scan "$SCENE" --out "$WORK" --log-level warn || { echo "FAIL reconstruct exited $?"; exit 1; }
"$BIN/reconstruct" evaluate --in "$WORK" --gt "$SCENE/gt" > "$WORK/eval.json" || { echo "FAIL evaluate"; exit 1; }
python3 - "$WORK/eval.json" <<'PY' || fail=1
import json, sys
d = json.load(open(sys.argv[1]))
at5 = [s for s in d["surface"] if s["tolerance_mm"] == 5.0][0]
checks = [("plant accuracy at 5 mm", at5["plant_accuracy"], 0.90),
          ("plant completeness at 5 mm", at5["plant_completeness"], 0.85),
          ("points", d["cloud_points"], 20000)]
bad = 0
for name, value, bound in checks:
    ok = value >= bound
    bad += not ok
    print(f"{'ok  ' if ok else 'FAIL'} {name}: {value} (>= {bound})")
ok = d["poses"]["angle_error_mean_deg"] <= 0.7
bad += not ok
print(f"{'ok  ' if ok else 'FAIL'} mean pose angle error: {d['poses']['angle_error_mean_deg']:.3f} deg (<= 0.7)")
sys.exit(1 if bad else 0)
PY
if "$BIN/reconstruct" --scan "$SCENE" --out "$WORK" 2>&1 | grep -q "up to date"; then
  echo "ok   second run skipped as up to date"
else
  echo "FAIL second run was not skipped"; fail=1
fi
# Bad input: a corrupt depth PNG in a copy of the scene exits 3, names the file, and leaves no
# reconstruct.json behind (the old one is removed before the work starts).
cp -r "$SCENE" "$WORK/broken"
echo "not a png" > "$WORK/broken/depth/t090.png"
"$BIN/reconstruct" --scan "$WORK/broken" --out "$WORK" --log-level warn 2> "$WORK/broken.err"
rc=$?
if [ $rc -eq 3 ] && grep -q "t090.png" "$WORK/broken.err" && [ ! -e "$WORK/reconstruct/reconstruct.json" ]; then
  echo "ok   corrupt depth PNG: exit 3, file named, no marker left"
else
  echo "FAIL corrupt depth PNG: exit $rc, stderr: $(cat "$WORK/broken.err")"; fail=1
fi
exit $fail
