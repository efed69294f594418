#!/usr/bin/env bash
# segment end to end on the committed greenhouse sample (reconstruct -> segment -> evaluate with
# a bounded accuracy), then its bad-input behaviour on altered copies of the reconstruction.
# Bounds: measured on this sample (docs/segment.md); the bound leaves a margin for float noise.
set -uo pipefail
BIN="$1"
SCENE="$2/sample_scenes/turntable-greenhouse-s5"
PY=/usr/bin/python3
WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT
fail=0
ok()  { echo "ok   $*"; }
bad() { echo "FAIL $*"; fail=1; }

"$BIN/reconstruct" --scan "$SCENE" --out "$WORK/w" --log-level warn || { echo "FAIL reconstruct exited $?"; exit 1; }
"$BIN/segment" --in "$WORK/w" --log-level warn || { echo "FAIL segment exited $?"; exit 1; }
[ -f "$WORK/w/segment/segment.json" ] && ok "segment.json written" || bad "no segment.json"
"$BIN/segment" evaluate --in "$WORK/w" --gt "$SCENE/gt" > "$WORK/eval.json" || { echo "FAIL evaluate exited $?"; exit 1; }
$PY - "$WORK/eval.json" "$WORK/w/segment/labels.ply" <<'PY' || fail=1
import json, sys
d = json.load(open(sys.argv[1]))
header = open(sys.argv[2], "rb").read(4000).split(b"end_header")[0].decode()
bad = 0
def check(name, cond, value):
    global bad
    bad += not cond
    print(("ok   " if cond else "FAIL ") + f"{name}: {value}")
for prop in ("property uchar label", "property uchar label_svm", "property float prob_stem", "property float nx"):
    check(f"labels.ply has '{prop}'", prop in header, prop in header)
check("SVM+CRF accuracy >= 0.90", d["svm_crf"]["accuracy"] >= 0.90, d["svm_crf"]["accuracy"])
check("SVM accuracy >= 0.85", d["svm"]["accuracy"] >= 0.85, d["svm"]["accuracy"])
check("stem IoU (SVM+CRF) >= 0.5", d["svm_crf"]["classes"]["stem"]["iou"] >= 0.5, d["svm_crf"]["classes"]["stem"]["iou"])
check("unmatched counted", "unmatched" in d and d["matched"] + d["unmatched"] == d["points"], d["unmatched"])
sys.exit(1 if bad else 0)
PY
if "$BIN/segment" --in "$WORK/w" 2>&1 | grep -q "up to date"; then ok "second run up to date"; else bad "second run not skipped"; fi

# Altered copies: a PLY writer for the cases below.
mkply() {  # mkply OUT MODE
  $PY - "$WORK/w/reconstruct/cloud.ply" "$1" "$2" <<'PY'
import sys, numpy as np
src, out, mode = sys.argv[1:4]
f = open(src, "rb"); hdr = []
while True:
    l = f.readline().decode().strip(); hdr.append(l)
    if l == "end_header": break
tmap = {"float": "f4", "uchar": "u1", "int": "i4", "double": "f8", "uint": "u4", "ushort": "u2"}
props = [(l.split()[2], tmap[l.split()[1]]) for l in hdr if l.startswith("property")]
n = int([l for l in hdr if l.startswith("element vertex")][0].split()[2])
d = np.frombuffer(f.read(), dtype=np.dtype([(a, "<" + b) for a, b in props]), count=n)
cols = ["x", "y", "z", "nx", "ny", "nz"]
if mode == "nonormals": cols = ["x", "y", "z"]
rows = np.stack([d[c].astype(np.float64) for c in cols], axis=1)
if mode == "nan": rows[::100, 0] = np.nan
if mode == "empty": rows = rows[:0]
with open(out, "w") as o:
    o.write("ply\nformat ascii 1.0\nelement vertex %d\n" % len(rows))
    for c in cols: o.write("property float %s\n" % c)
    o.write("end_header\n")
    np.savetxt(o, rows, fmt="%.7g")
PY
}
variant() {  # variant NAME MODE -> a work folder with the reconstruct marker and an altered cloud
  mkdir -p "$WORK/$1/reconstruct"
  cp "$WORK/w/reconstruct/reconstruct.json" "$WORK/$1/reconstruct/"
  mkply "$WORK/$1/reconstruct/cloud.ply" "$2"
}

variant empty empty
"$BIN/segment" --in "$WORK/empty" 2> "$WORK/empty.err"; rc=$?
if [ $rc -eq 3 ] && grep -q "cloud.ply" "$WORK/empty.err" && [ ! -e "$WORK/empty/segment/segment.json" ]; then
  ok "empty cloud: exit 3, file named, no marker"; else bad "empty cloud: exit $rc: $(cat "$WORK/empty.err")"; fi

variant nonormals nonormals
if "$BIN/segment" --in "$WORK/nonormals" --log-level warn && head -c 600 "$WORK/nonormals/segment/labels.ply" | grep -q "property float nx"; then
  ok "cloud without normals: normals computed and written"; else bad "cloud without normals"; fi

variant nan nan
"$BIN/segment" --in "$WORK/nan" --log-level warn 2> "$WORK/nan.err"; rc=$?
dropped=$($PY -c 'import json,sys; print(json.load(open(sys.argv[1]))["figures"]["non_finite_dropped"])' "$WORK/nan/segment/segment.json" 2>/dev/null)
if [ $rc -eq 0 ] && [ "${dropped:-0}" -gt 0 ] && grep -q "non-finite" "$WORK/nan.err"; then
  ok "NaN coordinates dropped and counted ($dropped)"; else bad "NaN coordinates: exit $rc, dropped '$dropped': $(cat "$WORK/nan.err")"; fi

"$BIN/segment" --in "$WORK/w" --force --set segment.features.k_fpfh=60 2> "$WORK/layout.err"; rc=$?
if [ $rc -eq 3 ] && grep -q "k=125" "$WORK/layout.err" && grep -q "k=60" "$WORK/layout.err"; then
  ok "model of another feature layout refused, both layouts named"; else bad "layout: exit $rc: $(cat "$WORK/layout.err")"; fi

"$BIN/segment" --in "$WORK/w" --force --set segment.model=/nonexistent/x.model 2> "$WORK/missing.err"; rc=$?
if [ $rc -eq 3 ] && grep -q "/nonexistent/x.model" "$WORK/missing.err" && grep -q "does not exist" "$WORK/missing.err"; then
  ok "missing model file: exit 3, clear message"; else bad "missing model: exit $rc: $(cat "$WORK/missing.err")"; fi

# Training on a labelled cloud with fewer stem points than the sampler wants (the sample's own
# ground truth: under 1000 stem points): uses what there is and warns.
"$BIN/segment" train --labelled "$SCENE/gt/points.ply" --model "$WORK/t.model" --gamma 0.3 --cost 10 \
  --report "$WORK/t.json" 2> "$WORK/train.err" > /dev/null; rc=$?
if [ $rc -eq 0 ] && grep -q "fewer than the 1000 per class wanted" "$WORK/train.err" && [ -s "$WORK/t.model" ]; then
  ok "too few stem points for the sampler: used what there is, warned"; else bad "too few stem points: exit $rc: $(cat "$WORK/train.err")"; fi
exit $fail
