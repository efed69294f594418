#!/bin/bash
# Campaign report (scripts/workflow/report.py, issue #7) in headless Chromium: a real tiny campaign
# (2 turntable scans, header-only tables) and the same RESULTS with hand-made plants.csv /
# phytomers.csv and a hand-made phytomers.ply. Checks: self-contained, no console errors, plant
# count and failures rows in the DOM, escaping, and a screenshot that is not blank.
#   tests/workflow/report.sh BIN_DIR SOURCE_DIR      (exit 77 = skipped: no usable chromium)
set -u
BIN=$(cd "$1" && pwd); SRC=$(cd "$2" && pwd)
export PHENOPOD_BIN=$BIN
T=$(mktemp -d /tmp/phenopod-report.XXXXXX)
trap "rm -rf \"$T\"" EXIT; [ -n "${KEEP:-}" ] && trap - EXIT
cd "$T"
fails=0
source "$SRC/tests/workflow/lib.sh" || exit 1  # check, tiny, with_failing_phenotype
with_failing_phenotype "$T/bin"

# -- chromium (Debian package), installed quietly if missing
CHROME=$(command -v chromium || command -v chromium-browser || true)
if [ -z "$CHROME" ] && [ "$(id -u)" = 0 ] && command -v apt-get > /dev/null; then
  echo "installing chromium (apt-get, quiet)"
  DEBIAN_FRONTEND=noninteractive timeout 150 apt-get install -y -qq chromium > "$T/apt.log" 2>&1 ||
    { DEBIAN_FRONTEND=noninteractive timeout 60 apt-get update -qq > /dev/null 2>&1 &&
      DEBIAN_FRONTEND=noninteractive timeout 150 apt-get install -y -qq chromium > "$T/apt.log" 2>&1; }
  CHROME=$(command -v chromium || true)
fi
[ -n "$CHROME" ] || { echo "SKIP: chromium is not installed and could not be installed"; exit 77; }
chrome() {  # chrome NAME ARGS... : a fresh profile each time, bounded, stderr to NAME.err
  local name=$1; shift
  timeout -k 5 40 "$CHROME" --headless --no-sandbox --disable-gpu --disable-background-networking \
    --disable-component-update --disable-sync --no-first-run --disable-dev-shm-usage \
    --user-data-dir="$T/profile-$name" --enable-logging=stderr --v=0 "$@" 2> "$name.err"
}
printf '<!DOCTYPE html><p id="x">hi</p>\n' > probe.html
chrome probe --dump-dom "file://$T/probe.html" > probe.dom
grep -q 'id="x"' probe.dom || { echo "SKIP: chromium does not start headless:"; tail -5 probe.err; exit 77; }

console_errors() { grep -E "Uncaught|ERROR:CONSOLE|:CONSOLE\(.*(Error|error)|Failed to load resource|Not allowed to load" "$1"; }
printf '<!DOCTYPE html><script>throw new Error("deliberate")</script><p id="x">e</p>\n' > bad.html
chrome bad --dump-dom "file://$T/bad.html" > bad.dom
CONSOLE_OK=1; console_errors bad.err > /dev/null || { CONSOLE_OK=0; echo "note: this chromium does not log console errors to stderr; the console check relies on having no <script> at all"; }

# -- a real tiny campaign (as in campaign.sh)
mkdir camp; tiny 1 camp/a; tiny 2 camp/b
A=SIM-turntable-s1; B=SIM-turntable-s2
timeout 120 "$SRC/scripts/phenopod" run camp --out R --cores 2 > run.out 2>&1
check "runner wrote report.html" '[ -s R/report.html ] && grep -q "^\[campaign\] report: " run.out'

# -- hand-made tables (one plant not in the campaign, with markup in its ids) and phytomers.ply
cat > plants.csv <<'EOF'
scan_id,plot,plant,date,crop,environment,plant_height_cm,stem_diameter_mean_mm,stem_diameter_base_mm,node_count,leaf_count,leaf_area_total_cm2,internode_length_mean_cm,points,status,warnings
SIM-turntable-s1,P1,1,2026-07-15,sorghum,field,121.5,14.2,19.0,9,9,1830,11.2,52000,ok,
SIM-turntable-s2,P1,2,2026-07-15,sorghum,field,98.0,,17.1,8,7,1402,10.1,48000,ok,
<b>HAND-3</b>,P2 & co,1,2026-07-15,sorghum,field,140.25,18.7,24.3,11,10,2400,12.0,61000,ok,"a,b"
EOF
{
  echo "scan_id,plot,plant,date,phytomer,node_height_cm,internode_length_cm,stem_diameter_mm,leaf_length_cm,leaf_max_width_cm,leaf_area_cm2,leaf_angle_deg,leaf_azimuth_deg,leaf_points"
  for p in 1 2 3 4; do echo "SIM-turntable-s1,P1,1,2026-07-15,$p,$((p*10)),10,15,$((40+p*9)),6,200,$((20+p*7)),$((p*180%360)),900"; done
  for p in 1 2 3; do echo "SIM-turntable-s2,P1,2,2026-07-15,$p,$((p*11)),11,14,$((35+p*8)),5,180,$((30+p*5)),0,800"; done
  for p in 1 2 3 4 5; do echo "<b>HAND-3</b>,P2 & co,1,2026-07-15,$p,$((p*12)),12,19,$((50+p*6)),7,260,$((25+p*4)),90,1000"; done
} > phytomers.csv
mkdir -p R/scans/$A/phenotype
/usr/bin/python3 - R/scans/$A/reconstruct/cloud.ply R/scans/$A/phenotype/phytomers.ply <<'PY'
# the cloud plus phytomer (int, by height band) and organ (uchar), like phenotype's output
import sys, numpy as np
data = open(sys.argv[1], "rb").read()
end = data.index(b"end_header\n") + len(b"end_header\n")
head = data[:end].decode()
types = {"float": "<f4", "uchar": "u1", "int": "<i4"}
props = [l.split()[1:] for l in head.splitlines() if l.startswith("property")]
v = np.frombuffer(data[end:], dtype=np.dtype([(n, types[t]) for t, n in props]))
z = v["z"]; band = np.floor((z - z.min()) / max(z.max() - z.min(), 1e-9) * 4).astype(int)
dt = np.dtype(v.dtype.descr + [("phytomer", "<i4"), ("organ", "u1")])
out = np.zeros(len(v), dtype=dt)
for n in v.dtype.names: out[n] = v[n]
out["phytomer"] = np.clip(band + 1, 1, 4); out["organ"] = 1
head = head.replace("end_header", "property int phytomer\nproperty uchar organ\nend_header")
open(sys.argv[2], "wb").write(head.encode() + out.tobytes())
PY
timeout 60 /usr/bin/python3 "$SRC/scripts/workflow/report.py" --results R --plants plants.csv \
  --phytomers phytomers.csv --started 1000 --finished 1100.5 --out hand.html > report.out 2>&1
check "report.py on hand-made tables" '[ -s hand.html ]'

# -- static checks
for f in R/report.html hand.html; do
  check "$f: self-contained (no URL but the SVG namespace, no script, no external src/href)" \
    '! sed "s#xmlns=\"http://www.w3.org/2000/svg\"##g" $f | grep -Eqi "https?://|<script|<link|src=\"[^d]|href=\"[^#]"'
done
check "runner report: 'no phenotype tables yet' note, no plots" \
  'grep -q "id=\"no-tables\"" R/report.html && ! grep -q "<svg" R/report.html'
check "runner report: thumbnails fall back to cloud.ply by height" \
  '[ "$(grep -o "no phytomers.ply yet: reconstruct/cloud.ply" R/report.html | wc -l)" -ge 2 ]'
check "hand report: 4 trait plots as inline SVG" '[ "$(grep -o "<figure data-trait" hand.html | wc -l)" = 4 ]'
check "hand report: phytomer-coloured thumbnail for $A" 'grep -q "coloured by phytomer (4 phytomers" hand.html'
check "hand report: total time" 'grep -q "100.5 s" hand.html'

# -- in Chromium
for name in runner hand; do
  f=$([ $name = runner ] && echo "$T/R/report.html" || echo "$T/hand.html")
  chrome $name-dom --dump-dom "file://$f" > $name.dom
  chrome $name-shot --screenshot="$T/$name.png" --window-size=1000,1400 --hide-scrollbars "file://$f" > /dev/null
  check "$name: loads (DOM dumped)" 'grep -q "</body>" $name.dom'
  check "$name: no console errors" '! console_errors $name-dom.err && ! console_errors $name-shot.err'
done
count() { grep -o "$1" "$2" | wc -l; }
check "runner: 2 plants, data-plant-count=2" \
  'grep -q "data-plant-count=\"2\"" runner.dom && [ "$(count "class=\"plant\" data-scan" runner.dom)" = 2 ]'
check "runner: 2 failures rows (phenotype fails, injected), data-failure-count=2" \
  'grep -q "data-failure-count=\"2\"" runner.dom && [ "$(count "<tr class=\"failure\"" runner.dom)" = 2 ] && [ "$(count "injected failure" runner.dom)" -ge 2 ]'
check "hand: 3 plants (2 scans + 1 plants.csv-only row)" \
  'grep -q "data-plant-count=\"3\"" hand.dom && [ "$(count "class=\"plant\" data-scan" hand.dom)" = 3 ]'
check "hand: 2 failures rows" '[ "$(count "<tr class=\"failure\"" hand.dom)" = 2 ]'
check "hand: markup from the tables is escaped, not elements" \
  'grep -q "&lt;b&gt;HAND-3&lt;/b&gt;" hand.dom && ! grep -q "<b>HAND-3" hand.dom && grep -q "P2 &amp; co" hand.dom'
check "hand: 4 SVG plots in the DOM with points" \
  '[ "$(count "<svg" hand.dom)" = 4 ] && [ "$(count "<circle" hand.dom)" -ge 20 ]'
pixel_stats() {  # PNG -> "W H distinct stddev" (8-bit RGB/RGBA, all five filters)
  /usr/bin/python3 - "$1" <<'PY'
import sys, struct, zlib
d = open(sys.argv[1], "rb").read()
assert d[:8] == b"\x89PNG\r\n\x1a\n"
i, idat = 8, b""
while i < len(d):
    n, tag = struct.unpack(">I4s", d[i:i + 8]); body = d[i + 8:i + 8 + n]; i += 12 + n
    if tag == b"IHDR": w, h, depth, ct = struct.unpack(">IIBB", body[:10])
    elif tag == b"IDAT": idat += body
assert depth == 8 and ct in (2, 6), (depth, ct)
bpp = 3 if ct == 2 else 4; stride = w * bpp
raw = zlib.decompress(idat); prev = bytearray(stride); rows = []
for y in range(h):
    f = raw[y * (stride + 1)]; line = bytearray(raw[y * (stride + 1) + 1:(y + 1) * (stride + 1)])
    if f == 1:
        for x in range(bpp, stride): line[x] = (line[x] + line[x - bpp]) & 255
    elif f == 2:
        line = bytearray((a + b) & 255 for a, b in zip(line, prev))
    elif f == 3:
        for x in range(stride): line[x] = (line[x] + ((line[x - bpp] if x >= bpp else 0) + prev[x]) // 2) & 255
    elif f == 4:
        for x in range(stride):
            a = line[x - bpp] if x >= bpp else 0; b = prev[x]; c = prev[x - bpp] if x >= bpp else 0
            p = a + b - c; pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
            line[x] = (line[x] + (a if pa <= pb and pa <= pc else (b if pb <= pc else c))) & 255
    rows.append(bytes(line)); prev = line
grey = [sum(r[x:x + 3]) / 3 for r in rows[::4] for x in range(0, stride, bpp * 4)]
colours = {r[x:x + 3] for r in rows[::2] for x in range(0, stride, bpp * 2)}
m = sum(grey) / len(grey)
print(w, h, len(colours), round((sum((g - m) ** 2 for g in grey) / len(grey)) ** 0.5, 2))
PY
}
for name in runner hand; do
  s=$(timeout 60 bash -c "$(declare -f pixel_stats); pixel_stats $name.png" 2>&1 || echo "0 0 0 0")
  echo "     $name.png: width height distinct-colours grey-stddev = $s"
  read -r _ _ ncol sd <<< "$s"
  check "$name: screenshot not blank (>= 20 colours, grey sd > 5)" '[ "${ncol:-0}" -ge 20 ] && awk -v s="${sd:-0}" "BEGIN { exit !(s > 5) }"'
done

if [ $fails -ne 0 ]; then
  echo "$fails check(s) failed"; for f in run.out report.out *.err; do echo "--- $f"; tail -20 "$f"; done
  exit 1
fi
echo "all report checks passed"
