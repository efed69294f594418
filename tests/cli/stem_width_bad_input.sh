#!/usr/bin/env bash
# `phenotype stem-width` on damaged stem_video scans: each gets a clear one-line message and the
# documented exit code, and no stage marker; frames without sensor data are skipped and counted.
# Usage: stem_width_bad_input.sh BIN_DIR
set -u
BIN=${1:?usage: stem_width_bad_input.sh BIN_DIR}
T=$(mktemp -d "${TMPDIR:-/tmp}/phenopod-stemwidth-bad-XXXXXX")
trap 'rm -rf "$T"' EXIT
cd "$T"
fails=0
check() { if eval "$2"; then echo "ok   $1"; else echo "FAIL $1"; echo "     stderr: $(head -c 600 err 2>/dev/null)"; fails=$((fails + 1)); fi; }

"$BIN/simulate" stem-video --out base --seed 11 --length-m 0.3 >/dev/null || { echo "simulate failed"; exit 1; }
fresh() { rm -rf s w; cp -r base s; }
stage() { "$BIN/phenotype" stem-width --scan s --out w "$@" >out 2>err; echo $? >rc; }
nomarker() { [ ! -f w/phenotype/stem_width/stem_width.json ]; }

fresh; printf 'not a video at all' > s/video/pass.avi; stage
check "video that does not open: exit 3, names the video" '[ "$(cat rc)" = 3 ] && grep -q "pass.avi: OpenCV cannot open" err && nomarker'

fresh; head -c 400000 base/video/pass.avi > s/video/pass.avi; stage
check "video that stops early: exit 3, says so" '[ "$(cat rc)" = 3 ] && grep -q "pass.avi.*\(stops early\|no frame could be read\|cannot open\)" err && nomarker'

fresh; awk -F, 'NR==1{print;next}{printf "%.4f,%s\n", $1+100, $2}' base/sensors/encoder.csv > s/sensors/encoder.csv; stage
check "encoder timestamps not covering the video: exit 3" '[ "$(cat rc)" = 3 ] && grep -q "do not cover the video" err && nomarker'

fresh; awk -F, 'NR==1{print;next}{printf "%.4f,%s,%s\n", $1+100, $2, $3}' base/sensors/lidar.csv > s/sensors/lidar.csv; stage
check "LIDAR timestamps not covering the video: exit 3" '[ "$(cat rc)" = 3 ] && grep -q "do not cover the video" err && nomarker'

fresh; head -1 base/sensors/lidar.csv > s/sensors/lidar.csv; stage
check "LIDAR file with no returns: exit 3" '[ "$(cat rc)" = 3 ] && grep -q "lidar.csv: no LIDAR returns" err && nomarker'

fresh; awk -F, 'NR==1{print;next}{printf "%s,%s,0\n", $1, $2}' base/sensors/lidar.csv > s/sensors/lidar.csv; stage
check "every LIDAR scan empty: exit 3" '[ "$(cat rc)" = 3 ] && grep -q "lidar.csv: no LIDAR scan has" err && nomarker'

fresh; stage --set phenotype.stem_width.camera=front
check "camera not in rig.json: exit 3, names the rig and its cameras" '[ "$(cat rc)" = 3 ] && grep -q "rig.json: no camera named \"front\".*side" err && nomarker'

fresh; stage --set phenotype.stem_width.linse=3
check "unknown option: exit 2" '[ "$(cat rc)" = 2 ] && grep -q "did you mean" err'

# Half the encoder readings: the other half of the frames are skipped and counted, not fatal.
fresh; n=$(wc -l < base/sensors/encoder.csv); head -n $((n / 2)) base/sensors/encoder.csv > s/sensors/encoder.csv
# One empty LIDAR scan in the middle: a warning, and its frames have no distance.
awk -F, 'NR==1{print;next}{ if ($1 == "0.5000") printf "%s,%s,0\n", $1, $2; else print }' base/sensors/lidar.csv > s/sensors/lidar.csv
stage
check "partial sensor coverage: exit 0 with a warning" '[ "$(cat rc)" = 0 ] && grep -q "frames skipped without sensor data" err && grep -q "1 of .* LIDAR scans have too few" err'
check "skipped frames counted in the marker and listed in frames.csv" \
  'grep -q "\"no_encoder\": [1-9]" w/phenotype/stem_width/stem_width.json && grep -q ",no_encoder," w/phenotype/stem_width/frames.csv'

if [ $fails -ne 0 ]; then echo "$fails check(s) failed"; exit 1; fi
echo "all stem-width bad-input checks passed"
