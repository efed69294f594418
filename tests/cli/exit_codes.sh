#!/usr/bin/env bash
# CLI contract of the three stage executables: --help, usage errors (exit 2) and bad input data
# (exit 3, one line on stderr naming the file). Usage: exit_codes.sh BIN_DIR
set -u

BIN=${1:?usage: exit_codes.sh BIN_DIR}
TMP=$(mktemp -d "${TMPDIR:-/tmp}/phenopod-cli-XXXXXX")
trap 'rm -rf "$TMP"' EXIT

passed=0
failed=0
OUT="$TMP/stdout"
ERR="$TMP/stderr"

pass() { passed=$((passed + 1)); echo "ok   $1"; }
fail() {
  failed=$((failed + 1))
  echo "FAIL $1"
  shift
  for line in "$@"; do echo "     $line"; done
  echo "     stdout: $(head -c 2000 "$OUT")"
  echo "     stderr: $(head -c 2000 "$ERR")"
}

# run NAME EXPECTED_RC CMD...: runs CMD, capturing stdout/stderr; checks the exit code.
run() {
  local name=$1 want=$2
  shift 2
  "$@" >"$OUT" 2>"$ERR"
  local rc=$?
  if [ "$rc" -eq "$want" ]; then
    return 0
  fi
  fail "$name" "exit code $rc, expected $want"
  return 1
}

# contains FILE TEXT: fixed-string search.
contains() { grep -qF -- "$2" "$1"; }

# expect_bad_input NAME FILE CMD...: exit 3, exactly one line on stderr, naming FILE.
expect_bad_input() {
  local name=$1 file=$2
  shift 2
  run "$name" 3 "$@" || return
  local lines
  lines=$(wc -l <"$ERR")
  if [ "$lines" -ne 1 ]; then
    fail "$name" "stderr has $lines lines, expected one"
  elif ! contains "$ERR" "$file"; then
    fail "$name" "stderr does not name $file"
  else
    pass "$name"
  fi
}

for tool in reconstruct segment phenotype; do
  exe="$BIN/$tool"
  if [ ! -x "$exe" ]; then
    fail "$tool exists" "$exe is not an executable"
    continue
  fi

  if run "$tool --help" 0 "$exe" --help; then
    if contains "$OUT" "Exit codes" && contains "$OUT" "--set"; then
      pass "$tool --help"
    else
      fail "$tool --help" "help lacks 'Exit codes' or --set"
    fi
  fi

  if run "$tool unknown option" 2 "$exe" --no-such-option; then
    if contains "$ERR" "--no-such-option"; then pass "$tool unknown option"; else fail "$tool unknown option" "stderr does not name the option"; fi
  fi

  if run "$tool stray argument" 2 "$exe" stray-argument; then pass "$tool stray argument"; fi

  if run "$tool bad --log-level" 2 "$exe" --log-level loud; then pass "$tool bad --log-level"; fi
done

# ---- bad --set keys suggest the nearest key; bad values name the key and the rule ----
check_set() {
  local tool=$1 key=$2 suggestion=$3
  if run "$tool --set unknown key" 2 "$BIN/$tool" --set "$key"; then
    if contains "$ERR" "did you mean '$suggestion'?"; then
      pass "$tool --set unknown key"
    else
      fail "$tool --set unknown key" "stderr does not suggest '$suggestion'"
    fi
  fi
}
check_set reconstruct colmap.binar=colmap reconstruct.colmap.binary
check_set segment segment.features.k_normal=3 segment.features.k_normals
check_set phenotype nodes.radius_expansio=0.3 phenotype.nodes.radius_expansion

if run "segment --set bad value" 2 "$BIN/segment" --set features.k_normals=abc; then
  if contains "$ERR" "segment.features.k_normals" && contains "$ERR" "abc"; then pass "segment --set bad value"; else fail "segment --set bad value" "stderr does not name key and value"; fi
fi
if run "segment --set value against the rule" 2 "$BIN/segment" --set features.k_normals=1; then
  if contains "$ERR" "segment.features.k_normals" && contains "$ERR" "must be >= 3"; then pass "segment --set value against the rule"; else fail "segment --set value against the rule" "stderr does not name key and rule"; fi
fi
if run "phenotype --set value out of range" 2 "$BIN/phenotype" --set phenotype.nodes.radius_expansion=5; then
  if contains "$ERR" "must be in [0, 2]"; then pass "phenotype --set value out of range"; else fail "phenotype --set value out of range" "stderr lacks the rule"; fi
fi

# A config file with a misspelt section.
printf 'segmnt:\n  features:\n    k_normals: 20\n' >"$TMP/bad.yaml"
if run "segment --config unknown section" 2 "$BIN/segment" --config "$TMP/bad.yaml" --in "$TMP"; then
  if contains "$ERR" "did you mean 'segment'?"; then pass "segment --config unknown section"; else fail "segment --config unknown section" "no suggestion"; fi
fi
if run "segment --config missing file" 2 "$BIN/segment" --config "$TMP/none.yaml" --in "$TMP"; then pass "segment --config missing file"; fi

# Required folders.
if run "reconstruct without --scan" 2 "$BIN/reconstruct" --out "$TMP/w"; then pass "reconstruct without --scan"; fi
if run "segment without --in" 2 "$BIN/segment"; then pass "segment without --in"; fi
if run "phenotype without --in" 2 "$BIN/phenotype"; then pass "phenotype without --in"; fi

# ---- reconstruct --help lists the validate subcommand and the config keys with defaults ----
if run "reconstruct --help content" 0 "$BIN/reconstruct" --help; then
  if contains "$OUT" "validate" && contains "$OUT" "reconstruct.colmap.binary = colmap"; then
    pass "reconstruct --help content"
  else
    fail "reconstruct --help content" "help lacks 'validate' or 'reconstruct.colmap.binary = colmap'"
  fi
fi
if run "segment --help keys" 0 "$BIN/segment" --help; then
  if contains "$OUT" "segment.features.k_normals = 15"; then pass "segment --help keys"; else fail "segment --help keys" "help lacks the key with its default"; fi
fi
if run "phenotype --help keys" 0 "$BIN/phenotype" --help; then
  if contains "$OUT" "phenotype.nodes.radius_expansion = 0.25"; then pass "phenotype --help keys"; else fail "phenotype --help keys" "help lacks the key with its default"; fi
fi

# ---- bad input data: exit 3, one line naming the file ----

# reconstruct: a scan folder whose scan.json has the wrong version.
SCAN="$TMP/scan"
mkdir -p "$SCAN"
printf 'placeholder' >"$SCAN/c0.png"
printf 'placeholder' >"$SCAN/d0.png"
cat >"$SCAN/scan.json" <<'EOF'
{ "format": "phenopod.scan", "version": 2,
  "scan_id": "cli-test", "plot": "P1", "plant": "1", "date": "2019-01-31",
  "crop": "sorghum", "environment": "greenhouse", "kind": "rgbd",
  "captures": [ { "id": "frame0", "color": "c0.png", "depth": "d0.png", "depth_scale": 0.001 } ] }
EOF
expect_bad_input "reconstruct wrong scan.json version" "$SCAN/scan.json" \
  "$BIN/reconstruct" --scan "$SCAN" --out "$TMP/work-r"
if contains "$ERR" "version"; then pass "reconstruct message names the field"; else fail "reconstruct message names the field" "no 'version' in the message"; fi
if [ -e "$TMP/work-r/reconstruct/reconstruct.json" ]; then fail "reconstruct writes no marker on bad input" "a marker exists"; else pass "reconstruct writes no marker on bad input"; fi
expect_bad_input "reconstruct validate wrong version" "$SCAN/scan.json" "$BIN/reconstruct" validate "$SCAN"
expect_bad_input "reconstruct missing scan.json" "$TMP/empty/scan.json" \
  bash -c 'mkdir -p "$1/empty" && exec "$2" --scan "$1/empty" --out "$1/work-e"' _ "$TMP" "$BIN/reconstruct"

# A value with a line break in it still gives a one-line message.
SCAN_NL="$TMP/scan-nl"
mkdir -p "$SCAN_NL"
sed -e 's/"version": 2/"version": 1/' -e 's/"scan_id": "cli-test"/"scan_id": "two\\nlines"/' "$SCAN/scan.json" >"$SCAN_NL/scan.json"
cp "$SCAN/c0.png" "$SCAN/d0.png" "$SCAN_NL/"
expect_bad_input "reconstruct one line for a value with a line break" "$SCAN_NL/scan.json" \
  "$BIN/reconstruct" --scan "$SCAN_NL" --out "$TMP/work-nl"

# The same scan with the right version validates.
sed -i 's/"version": 2/"version": 1/' "$SCAN/scan.json"
if run "reconstruct validate good scan" 0 "$BIN/reconstruct" validate "$SCAN"; then
  if contains "$OUT" "cli-test: kind rgbd"; then pass "reconstruct validate good scan"; else fail "reconstruct validate good scan" "no summary line"; fi
fi
if run "reconstruct validate without scans" 2 "$BIN/reconstruct" validate; then pass "reconstruct validate without scans"; fi

# segment: a WORK with a valid reconstruct marker but a truncated binary cloud.ply.
WORK="$TMP/work-s"
mkdir -p "$WORK/reconstruct"
printf '{"format": "phenopod.reconstruct", "version": 1}\n' >"$WORK/reconstruct/reconstruct.json"
{
  printf 'ply\nformat binary_little_endian 1.0\nelement vertex 1000\n'
  printf 'property float x\nproperty float y\nproperty float z\n'
  printf 'property float nx\nproperty float ny\nproperty float nz\nend_header\n'
  head -c 100 /dev/zero  # 1000 vertices of 24 bytes declared, 100 bytes present
} >"$WORK/reconstruct/cloud.ply"
expect_bad_input "segment truncated cloud.ply" "$WORK/reconstruct/cloud.ply" "$BIN/segment" --in "$WORK"

# segment: no reconstruct marker at all.
mkdir -p "$TMP/work-none"
expect_bad_input "segment without reconstruct marker" "$TMP/work-none/reconstruct/reconstruct.json" \
  "$BIN/segment" --in "$TMP/work-none"

# segment: a reconstruct marker of another format.
WORK2="$TMP/work-f"
mkdir -p "$WORK2/reconstruct"
printf '{"format": "phenopod.segment", "version": 1}\n' >"$WORK2/reconstruct/reconstruct.json"
expect_bad_input "segment with a marker of another format" "$WORK2/reconstruct/reconstruct.json" \
  "$BIN/segment" --in "$WORK2"

# phenotype: a WORK with no segment marker.
expect_bad_input "phenotype without segment marker" "$WORK/segment/segment.json" "$BIN/phenotype" --in "$WORK"

echo "$passed passed, $failed failed"
[ "$failed" -eq 0 ]
