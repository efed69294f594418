# Shared by the workflow tests: source after setting BIN (the build's bin folder).

fails=0
# check NAME CONDITION: prints ok/FAIL and counts failures.
check() { if eval "$2"; then echo "ok   $1"; else echo "FAIL $1"; fails=$((fails + 1)); fi; }

# tiny SEED FOLDER: a small, quick turntable scan (160x120, a frame every 90 deg).
tiny() {
  "$BIN/simulate" turntable --seed "$1" --out "$2" --set turntable.image_width=160 \
    --set turntable.image_height=120 --set turntable.step_deg=90 --set render.supersample=1 \
    > /dev/null 2>&1 || { echo "simulate failed"; exit 1; }
}

# with_failing_phenotype DIR: BIN (and PHENOPOD_BIN) become DIR, holding the real reconstruct,
# segment and simulate and a phenotype that always fails with exit 1 and an error line that
# says it is injected. The runner's failure isolation, retries and reports are tested against a
# failure that is certain, whatever the real phenotype makes of a tiny scan.
with_failing_phenotype() {
  mkdir -p "$1"
  for t in reconstruct segment simulate; do cp -p "$BIN/$t" "$1/"; done
  printf '#!/bin/bash\necho "phenotype: error: injected failure (workflow test)" >&2\nexit 1\n' > "$1/phenotype"
  chmod +x "$1/phenotype"
  BIN=$(cd "$1" && pwd); export PHENOPOD_BIN=$BIN
}
