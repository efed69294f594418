#!/usr/bin/env bash
# End to end on the committed pod sample (2 heights x 10 cameras, 640x480): calibrated SfM through
# COLMAP, PatchMatch, fusion; bounded figures against the ground truth; COLMAP-format depth maps;
# then bad input: a missing image, a corrupt PNG, rig camera names that do not match the captures,
# and a scan whose images do not overlap. Each exits 3, names the problem, leaves no marker.
# Bounds are regression guards below the figures measured at commit time (docs/reconstruct-pod.md
# has the figures and the issue's targets, which are not all met).
set -uo pipefail
BIN="$1"
SCENE="$2/sample_scenes/pod-field-s3"
WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT
fail=0
"$BIN/reconstruct" --scan "$SCENE" --out "$WORK/run" --log-level warn || { echo "FAIL reconstruct exited $?"; exit 1; }
"$BIN/reconstruct" evaluate --in "$WORK/run" --gt "$SCENE/gt" > "$WORK/eval.json" || { echo "FAIL evaluate"; exit 1; }
python3 - "$WORK/eval.json" "$WORK/run/reconstruct/reconstruct.json" "$WORK/run/reconstruct" <<'PY' || fail=1
import json, os, sys
d = json.load(open(sys.argv[1]))
marker = json.load(open(sys.argv[2]))["figures"]
out = sys.argv[3]
at = {s["tolerance_mm"]: s for s in d["surface"]}
# Measured with coarse-to-fine PatchMatch (docs/reconstruct-pod.md): plant accuracy 0.852 / 0.553
# at 5 / 2 mm, whole-scene 0.807 at 5 mm, plant completeness 0.029 at 5 mm, 19 657 points.
checks = [("plant accuracy at 5 mm", at[5.0]["plant_accuracy"], 0.80),
          ("plant accuracy at 2 mm", at[2.0]["plant_accuracy"], 0.50),
          ("accuracy at 5 mm (whole scene)", at[5.0]["accuracy"], 0.78),
          ("plant completeness at 5 mm", at[5.0]["plant_completeness"], 0.02),
          ("points", d["cloud_points"], 15000),
          ("registered images", marker["sfm"]["registered"], 20)]
# The rig bundle adjustment may not move the exact simulated rig poses far (measured: max
# 0.55-0.61 mm, 0.036-0.041 deg; the free bundle_adjuster moved them 2.4 mm, 0.18-0.22 deg).
refinement = marker["sfm"]["pose_refinement"]
if marker["sfm"]["bundle_adjustment"] != "rig":
    print("FAIL sfm.bundle_adjustment is %r, not 'rig' (the default)" % marker["sfm"]["bundle_adjustment"]); checks.append(("rig", 0, 1))
for key, bound in (("max_moved_mm", 1.5), ("max_turned_deg", 0.1)):
    ok = refinement[key] <= bound
    print(f"{'ok  ' if ok else 'FAIL'} bundle adjustment {key}: {refinement[key]} (<= {bound})")
    if not ok: checks.append((key, 0, 1))
bad = 0
for name, value, bound in checks:
    ok = value >= bound
    bad += not ok
    print(f"{'ok  ' if ok else 'FAIL'} {name}: {value} (>= {bound})")
poses = d.get("poses", {})
for key, bound in (("position_error_max_m", 0.001), ("angle_error_max_deg", 0.1)):
    if key in poses:
        ok = poses[key] <= bound
        bad += not ok
        print(f"{'ok  ' if ok else 'FAIL'} pose {key}: {poses[key]} (<= {bound})")
for name in ("sparse/cameras.txt", "sparse/images.txt", "sparse/points3D.txt",
             "stereo/depth_maps/images/h00/cam01.png.geometric.bin", "stereo/normal_maps/images/h00/cam01.png.geometric.bin"):
    if not os.path.exists(os.path.join(out, name)):
        print(f"FAIL missing {name}"); bad += 1
with open(os.path.join(out, "stereo/depth_maps/images/h00/cam01.png.geometric.bin"), "rb") as f:
    head = f.read(32).split(b"&")
    ok = head[2] == b"1" and int(head[0]) > 0 and int(head[1]) > 0
    bad += not ok
    print(f"{'ok  ' if ok else 'FAIL'} depth map header {head[:3]}")
sys.exit(1 if bad else 0)
PY

# expect NAME EXPECTED_TEXT SCAN: exit 3, the text on stderr, no reconstruct.json.
expect_bad() {
  local name="$1" text="$2" scan="$3"
  rm -rf "$WORK/bad"
  "$BIN/reconstruct" --scan "$scan" --out "$WORK/bad" --log-level warn 2> "$WORK/bad.err"
  local rc=$?
  if [ $rc -eq 3 ] && grep -q -- "$text" "$WORK/bad.err" && [ ! -e "$WORK/bad/reconstruct/reconstruct.json" ] \
     && [ ! -e "$WORK/bad/reconstruct/cloud.ply" ]; then
    echo "ok   $name: exit 3, '$text' named, no marker, no cloud"
  else
    echo "FAIL $name: exit $rc, stderr: $(tail -3 "$WORK/bad.err")"; fail=1
  fi
}
copy() { rm -rf "$WORK/$1"; mkdir -p "$WORK/$1"; cp -r "$SCENE"/scan.json "$SCENE"/rig.json "$SCENE"/images "$WORK/$1"/; }

copy missing; rm "$WORK/missing/images/h01/cam04.png"
expect_bad "missing image" "cam04.png" "$WORK/missing"
copy corrupt; head -c 1000 "$SCENE/images/h00/cam02.png" > "$WORK/corrupt/images/h00/cam02.png"
expect_bad "corrupt PNG" "cam02.png" "$WORK/corrupt"
copy names; sed -i 's/"cam07"/"camera7"/' "$WORK/names/rig.json"
expect_bad "rig camera names" "cam07" "$WORK/names"

# No overlap: two cameras of one height that see unrelated random patterns.
copy noverlap
python3 - "$WORK/noverlap" <<'PY'
import json, random, struct, sys, zlib
folder = sys.argv[1]
def png(path, seed, w=640, h=480):
    rnd = random.Random(seed)
    # blocks of 4x4 pixels, so SIFT finds features that match nothing in the other image
    cells = [[rnd.randrange(256) for _ in range(w // 4)] for _ in range(h // 4)]
    raw = b"".join(b"\x00" + bytes(cells[y // 4][x // 4] for x in range(w)) for y in range(h))
    chunk = lambda t, d: struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xffffffff)
    open(path, "wb").write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0))
                           + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))
png(folder + "/images/h00/cam00.png", 1)
png(folder + "/images/h00/cam03.png", 2)
scan = json.load(open(folder + "/scan.json"))
scan["captures"] = [scan["captures"][0]]
scan["captures"][0]["images"] = {"cam00": "images/h00/cam00.png", "cam03": "images/h00/cam03.png"}
json.dump(scan, open(folder + "/scan.json", "w"))
PY
expect_bad "no overlap" "do not overlap" "$WORK/noverlap"
exit $fail
