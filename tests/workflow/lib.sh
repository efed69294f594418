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
