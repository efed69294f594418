#!/usr/bin/env bash
# phenotype --in WORK end to end on ground-truth labels of a simulated greenhouse plant
# (`phenotype labels-from-gt` makes WORK/segment): every artefact, FORMATS.md's CSV columns,
# a skip on rerun, `phenotype evaluate` against the truth, a plant whose stem is not in the
# labels (status no_stem, nothing measured) and a truncated labels.ply exiting 3 with no marker. Usage: phenotype_end_to_end.sh BIN_DIR SRC_DIR
set -u
BIN=${1:?usage: phenotype_end_to_end.sh BIN_DIR SRC_DIR}
SRC=${2:?usage: phenotype_end_to_end.sh BIN_DIR SRC_DIR}
TMP=$(mktemp -d "${TMPDIR:-/tmp}/phenopod-phenotype-XXXXXX")
trap 'rm -rf "$TMP"' EXIT
PY=/usr/bin/python3
passed=0
failed=0
pass() { passed=$((passed + 1)); echo "ok   $1"; }
fail() { failed=$((failed + 1)); echo "FAIL $1"; shift; for l in "$@"; do echo "     $l"; done; }

SCAN="$TMP/scan"
"$BIN/simulate" turntable --seed 21 --out "$SCAN" --set simulate.gt.point_spacing_m=0.0025 >"$TMP/sim.log" 2>&1 \
  || { fail "simulate" "$(tail -3 "$TMP/sim.log")"; echo "$passed passed, $failed failed"; exit 1; }
WORK="$TMP/work"
if "$BIN/phenotype" labels-from-gt --gt "$SCAN/gt" --out "$WORK" >"$TMP/out" 2>"$TMP/err"; then
  pass "labels-from-gt"
else
  fail "labels-from-gt" "$(cat "$TMP/err")"
fi

if "$BIN/phenotype" --in "$WORK" >"$TMP/out" 2>"$TMP/err"; then pass "phenotype --in WORK"; else fail "phenotype --in WORK" "$(tail -3 "$TMP/err")"; fi
for f in phytomers.ply phytomers.json plant.csv phytomers.csv phenotype.json; do
  if [ -s "$WORK/phenotype/$f" ]; then pass "writes $f"; else fail "writes $f"; fi
done

# Columns exactly as FORMATS.md, and as scripts/phenopod concatenates them.
PLANT_HEADER=$(sed -n 's/^- `plant.csv`: `\(.*\)`$/\1/p' "$SRC/docs/contract.md")
PHYT_HEADER=$(sed -n 's/^- `phytomers.csv`: `\(.*\)`$/\1/p' "$SRC/docs/contract.md")
[ -n "$PLANT_HEADER" ] || PLANT_HEADER="scan_id,plot,plant,date,crop,environment,plant_height_cm,stem_diameter_mean_mm,stem_diameter_base_mm,node_count,leaf_count,leaf_area_total_cm2,internode_length_mean_cm,points,status,warnings"
[ -n "$PHYT_HEADER" ] || PHYT_HEADER="scan_id,plot,plant,date,phytomer,node_height_cm,internode_length_cm,stem_diameter_mm,leaf_length_cm,leaf_max_width_cm,leaf_area_cm2,leaf_angle_deg,leaf_azimuth_deg,leaf_points"
if [ "$(head -1 "$WORK/phenotype/plant.csv")" = "$PLANT_HEADER" ]; then pass "plant.csv header"; else fail "plant.csv header" "$(head -1 "$WORK/phenotype/plant.csv")"; fi
if [ "$(head -1 "$WORK/phenotype/phytomers.csv")" = "$PHYT_HEADER" ]; then pass "phytomers.csv header"; else fail "phytomers.csv header" "$(head -1 "$WORK/phenotype/phytomers.csv")"; fi
if $PY - "$SRC/scripts/phenopod" "$WORK/phenotype" "$SCAN/gt/plant.json" <<'EOF'
import csv, json, re, sys
src = open(sys.argv[1]).read()
def cols(name):
    m = re.search(name + r' = \(("[^)]*")\)', src, re.S)
    return "".join(re.findall(r'"([^"]*)"', m.group(1))).split(",")
plant = list(csv.DictReader(open(sys.argv[2] + "/plant.csv")))
phyt = list(csv.DictReader(open(sys.argv[2] + "/phytomers.csv")))
assert list(plant[0].keys()) == cols("PLANT_COLUMNS"), "plant.csv columns differ from scripts/phenopod"
assert list(phyt[0].keys()) == cols("PHYTOMER_COLUMNS"), "phytomers.csv columns differ from scripts/phenopod"
assert len(plant) == 1
gt = json.load(open(sys.argv[3]))
p = plant[0]
assert p["scan_id"] == "SIM-turntable-s21" and p["environment"] == "greenhouse", p
# Units: cm and mm, against the truth (generous: this checks units, evaluate checks accuracy).
assert abs(float(p["plant_height_cm"]) - 100 * gt["plant_height_m"]) < 1.0, p["plant_height_cm"]
assert abs(float(p["stem_diameter_mean_mm"]) - 1000 * gt["stem_diameter_mean_m"]) < 1.0, p["stem_diameter_mean_mm"]
assert abs(float(p["leaf_area_total_cm2"]) - 1e4 * gt["leaf_area_total_m2"]) < 0.2 * 1e4 * gt["leaf_area_total_m2"]
assert int(p["node_count"]) == gt["node_count"], (p["node_count"], gt["node_count"])
for r in phyt:
    for k, v in r.items():
        assert v is not None
        if k.endswith(("_cm", "_mm", "_cm2", "_deg")) and v != "":
            float(v)
EOF
then pass "tables: columns agree with scripts/phenopod, units"; else fail "tables: columns agree with scripts/phenopod, units"; fi

if "$BIN/phenotype" --in "$WORK" >"$TMP/out" 2>"$TMP/err" && grep -q "up to date" "$TMP/err"; then pass "rerun is up to date"; else fail "rerun is up to date" "$(cat "$TMP/err")"; fi

if "$BIN/phenotype" evaluate --in "$WORK" --gt "$SCAN/gt" >"$TMP/eval.json" 2>"$TMP/err" && $PY - "$TMP/eval.json" <<'EOF'
import json, sys
e = json.load(open(sys.argv[1]))
n = e["nodes"]
assert n["detection_rate"] >= 0.95, n
assert e["leaf_count"]["exact"], e["leaf_count"]
t = e["traits"]
assert t["stem_diameter_m"]["rel_error_mean"] <= 0.05, t["stem_diameter_m"]
assert t["leaf_angle_deg"]["mae"] <= 5, t["leaf_angle_deg"]
# Blades of the same side that touch can lose their outer part to the neighbour's region (a
# known limit, docs/phenotype.md), so per plant the median blade is held to the targets; the
# pooled figures are scripts/eval-phenotype's.
def median_rel(trait):
    r = sorted(abs(p[trait] - p["gt_" + trait]) / p["gt_" + trait] for p in e["pairs"] if p[trait] is not None)
    return r[len(r) // 2]
assert median_rel("leaf_length_m") <= 0.05, median_rel("leaf_length_m")
assert median_rel("leaf_area_m2") <= 0.10, median_rel("leaf_area_m2")
assert abs(e["plant"]["plant_height_m"]["error"]) <= 0.01, e["plant"]["plant_height_m"]
EOF
then pass "evaluate: nodes, leaf count, stem, angle, height and median blade within targets"; else fail "evaluate: nodes, leaf count, stem, angle, height and median blade within targets" "$(head -c 1500 "$TMP/eval.json")"; fi

# No stem points: every stem label turned to leaf (a stem hidden from the cameras). Not bad
# input: the stage completes with status no_stem, the reason in the warnings, no phytomer and
# every trait empty (not measured, never 0); `phenotype evaluate` still reports.
NOSTEM="$TMP/nostem"
"$BIN/phenotype" labels-from-gt --gt "$SCAN/gt" --out "$NOSTEM" >/dev/null 2>&1
$PY - "$NOSTEM/segment/labels.ply" <<'EOF'
import sys
import numpy as np
path = sys.argv[1]
data = open(path, "rb").read()
end = data.index(b"end_header\n") + len(b"end_header\n")
header = data[:end].decode().splitlines()
n = next(int(l.split()[2]) for l in header if l.startswith("element vertex"))
sizes = {"float": 4, "uchar": 1, "int": 4}
props = [(l.split()[2], l.split()[1]) for l in header if l.startswith("property")]
dt = np.dtype([(name, {"float": "<f4", "uchar": "u1", "int": "<i4"}[t]) for name, t in props])
v = np.frombuffer(data[end:end + n * dt.itemsize], dtype=dt).copy()
v["label"][v["label"] == 1] = 2
open(path, "wb").write(data[:end] + v.tobytes() + data[end + n * dt.itemsize:])
EOF
"$BIN/phenotype" --in "$NOSTEM" --log-level warn >"$TMP/out" 2>"$TMP/err"
rc=$?
if [ $rc -eq 0 ] && grep -q "0 stem-labelled" "$TMP/err" \
   && "$BIN/phenotype" evaluate --in "$NOSTEM" --gt "$SCAN/gt" >"$TMP/nostem-eval.json" 2>>"$TMP/err" \
   && $PY - "$NOSTEM/phenotype" "$TMP/nostem-eval.json" <<'EOF'
import csv, json, sys
d = sys.argv[1]
marker = json.load(open(d + "/phenotype.json"))
assert marker["figures"]["status"] == "no_stem", marker["figures"]
doc = json.load(open(d + "/phytomers.json"))
assert doc["status"] == "no_stem" and doc["phytomers"] == [] and doc["node_count"] is None, doc["status"]
assert any("0 stem-labelled" in w and "labels.ply" in w for w in doc["warnings"]), doc["warnings"]
row = list(csv.DictReader(open(d + "/plant.csv")))
assert len(row) == 1 and row[0]["status"] == "no_stem", row
for k in ("plant_height_cm", "stem_diameter_mean_mm", "node_count", "leaf_count", "leaf_area_total_cm2"):
    assert row[0][k] == "", (k, row[0][k])
assert len(list(csv.DictReader(open(d + "/phytomers.csv")))) == 0
e = json.load(open(sys.argv[2]))
assert e["status"] == "no_stem" and e["nodes"]["predicted"] == 0 and e["leaf_count"]["predicted"] is None, e["nodes"]
EOF
then
  pass "no stem points: completes with status no_stem, nothing measured, evaluate reports"
else
  fail "no stem points: completes with status no_stem, nothing measured, evaluate reports" "exit $rc" "$(cat "$TMP/err")"
fi

# A truncated labels.ply: exit 3, no marker.
TRUNC="$TMP/trunc"
"$BIN/phenotype" labels-from-gt --gt "$SCAN/gt" --out "$TRUNC" >/dev/null 2>&1
size=$(stat -c %s "$TRUNC/segment/labels.ply")
truncate -s $((size / 2)) "$TRUNC/segment/labels.ply"
"$BIN/phenotype" --in "$TRUNC" >"$TMP/out" 2>"$TMP/err"
rc=$?
if [ $rc -eq 3 ] && grep -q "labels.ply" "$TMP/err" && [ ! -e "$TRUNC/phenotype/phenotype.json" ]; then
  pass "truncated labels.ply: exit 3, no marker"
else
  fail "truncated labels.ply: exit 3, no marker" "exit $rc" "$(cat "$TMP/err")"
fi

echo "$passed passed, $failed failed"
[ "$failed" -eq 0 ]
