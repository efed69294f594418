#!/usr/bin/env bash
# The uncalibrated pod mode end to end on a small simulated scan (one arm height x 10 cameras,
# 640x480, rig with pod_from_camera but without params): COLMAP's mapper with unknown
# intrinsics, then scale from the rig baseline, gravity from the rig's orientation, origin from
# world_from_pod, then a rig bundle adjustment (rig held rigid, intrinsics refined). Checks against the simulator's camera truth: metric scale within 0.5 % (the
# issue's target), z up within 0.5 deg, camera centres within 5 mm; reconstruct.json names the
# cues. Then the same scan without pod_from_camera has no scale cue (one height: no arm motion)
# and exits 3 naming the scan, before any work, with no marker and no cloud. The arm-motion cue
# (two heights) is measured on the pod sample (docs/reconstruct-pod.md) and unit-tested.
set -uo pipefail
BIN="$1"
WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT
fail=0
"$BIN/simulate" pod --out "$WORK/scan" --heights 1 --seed 11 --set simulate.pod.image_width=640 \
  --set simulate.pod.image_height=480 --set simulate.render.supersample=1 --log-level warn > /dev/null \
  || { echo "FAIL simulate"; exit 1; }
/usr/bin/python3 - "$WORK/scan" <<'PY' || exit 1
import json, sys
folder = sys.argv[1]
rig = json.load(open(folder + "/rig.json"))
for c in rig["cameras"]:
    del c["params"]
json.dump(rig, open(folder + "/rig_no_params.json", "w"))
scan = json.load(open(folder + "/scan.json"))
scan["rig"] = "rig_no_params.json"
json.dump(scan, open(folder + "/scan_no_params.json", "w"))
PY

"$BIN/reconstruct" --scan "$WORK/scan/scan_no_params.json" --out "$WORK/run" --log-level warn \
  --set reconstruct.pod.depth_cameras=cam01,cam02,cam05,cam06 || { echo "FAIL reconstruct exited $?"; exit 1; }
"$BIN/reconstruct" evaluate --in "$WORK/run" --gt "$WORK/scan/gt" > "$WORK/eval.json" || { echo "FAIL evaluate"; exit 1; }
/usr/bin/python3 - "$WORK/eval.json" "$WORK/run/reconstruct" "$WORK/scan/gt/cameras.json" <<'PY' || fail=1
import json, math, os, sys
import numpy as np
d = json.load(open(sys.argv[1]))
out = sys.argv[2]
figures = json.load(open(os.path.join(out, "reconstruct.json")))["figures"]
truth = {t["image"].replace("../", ""): np.array(t["world_from_camera"]).reshape(4, 4) for t in json.load(open(sys.argv[3]))["images"]}
SCALE_TOL = 0.005      # the issue's target for uncalibrated mode
UP_TOL_DEG = 0.5
CENTRE_TOL_M = 0.005
bad = 0
def check(name, ok, text):
    global bad
    bad += not ok
    print(f"{'ok  ' if ok else 'FAIL'} {name}: {text}")
sfm = figures["sfm"]
check("mode", sfm["mode"] == "uncalibrated", sfm["mode"])
check("scale fixed by the rig baseline", sfm["alignment"]["scale"]["fixed_by"] == ["rig_baseline"], sfm["alignment"]["scale"]["fixed_by"])
check("gravity fixed by the rig orientation", sfm["alignment"]["gravity"]["fixed_by"] == "rig_orientation", sfm["alignment"]["gravity"])
check("intrinsics refined by the mapper", sfm["intrinsics"] == "refined_by_mapper", sfm["intrinsics"])
check("rig adjustment after the mapper", sfm["bundle_adjustment"] == "mapper_then_rig", sfm["bundle_adjustment"])
check("metric cues at the top level", "metric_cues" in figures, list(figures))
check("registered", sfm["registered"] == 10, f"{sfm['registered']} of {sfm['images']}")
# The sparse model's cameras against the truth.
est = {}
lines = [l for l in open(os.path.join(out, "sparse/images.txt")) if not l.startswith("#")]
for header in lines[0::2]:
    f = header.split()
    if len(f) < 10: continue
    qw, qx, qy, qz, tx, ty, tz = map(float, f[1:8])
    r = np.array([[1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
                  [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
                  [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)]])
    est[f[9]] = (r.T, -r.T @ np.array([tx, ty, tz]))
names = sorted(n for n in est if n in truth)
c_est = np.array([est[n][1] for n in names])
c_true = np.array([truth[n][:3, 3] for n in names])
i, j = np.triu_indices(len(names), 1)
d_est = np.linalg.norm(c_est[i] - c_est[j], axis=1)
d_true = np.linalg.norm(c_true[i] - c_true[j], axis=1)
scale_error = float(np.sum(d_est * d_true) / np.sum(d_true * d_true) - 1)
check("metric scale", abs(scale_error) <= SCALE_TOL, f"{100 * scale_error:+.3f} % over {len(names)} cameras (|.| <= {100 * SCALE_TOL} %)")
up = max(math.degrees(math.acos(max(-1.0, min(1.0, float(est[n][0][:, 1] @ truth[n][:3, 1]))))) for n in names)
check("z up (camera image-down axes)", up <= UP_TOL_DEG, f"max {up:.3f} deg (<= {UP_TOL_DEG})")
centre = float(np.max(np.linalg.norm(c_est - c_true, axis=1)))
check("camera centres", centre <= CENTRE_TOL_M, f"max {1000 * centre:.2f} mm (<= {1000 * CENTRE_TOL_M} mm)")
at = {s["tolerance_mm"]: s for s in d["surface"]}
# Regression guard below the measured 0.68 and 0.47 (two runs: the mapper is not deterministic;
# the calibrated mode's figures are in docs/reconstruct-pod.md).
check("plant accuracy at 5 mm", at[5.0]["plant_accuracy"] >= 0.35, f"{at[5.0]['plant_accuracy']:.3f} (>= 0.35)")
print(f"     pose error (evaluate): {d.get('poses')}")
print(f"     scale cues: {sfm['alignment']['scale']['cues']}")
sys.exit(1 if bad else 0)
PY

# No scale cue: one arm height, no pod_from_camera. Refused before any work.
rm -rf "$WORK/bad"
"$BIN/reconstruct" --scan "$WORK/scan/scan_uncalibrated.json" --out "$WORK/bad" --log-level warn 2> "$WORK/bad.err"
rc=$?
if [ $rc -eq 3 ] && grep -q "no cue can fix the metric scale" "$WORK/bad.err" && grep -q "SIM-pod-s11" "$WORK/bad.err" \
   && [ ! -e "$WORK/bad/reconstruct/reconstruct.json" ] && [ ! -e "$WORK/bad/reconstruct/cloud.ply" ]; then
  echo "ok   no scale cue: exit 3, scan named, no marker, no cloud"
else
  echo "FAIL no scale cue: exit $rc, stderr: $(tail -3 "$WORK/bad.err")"; fail=1
fi
exit $fail
