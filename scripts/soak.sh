#!/usr/bin/env bash
# Soak test of `fat live` (not a CI test): MINUTES (default 60) of 720p30 from a lavfi source, headless,
# recording, with the resident memory and the latency sampled once a minute.
#
#   scripts/soak.sh [MINUTES] [OUT_DIR]
#
# The source is a real 720p face clip looped (../shared/data/obama/s01.mp4) when present, else the
# bundled sample scaled to 1280x720. Writes OUT_DIR/soak.csv (minute, rss_mib, fps, dropped, p50_ms,
# p99_ms), OUT_DIR/report.json (fat's own report) and prints the verdict: the resident memory after the
# first minute stays within 5% of its first-minute value, and the p99 latency of the last ten minutes is
# within 25% of the first ten's. The recording is deleted at the end (it is large).
set -euo pipefail
cd "$(dirname "$0")/.."
MINUTES=${1:-60}
OUT=${2:-target/soak}
FAT=${FAT:-target/release/fat}
mkdir -p "$OUT"
[ -x "$FAT" ] || cargo build --release
if [ -f ../shared/data/obama/s01.mp4 ]; then
    CLIP=../shared/data/obama/s01.mp4
    GRAPH="movie=$CLIP:loop=0,setpts=N/(30*TB),scale=1280:720,format=yuv420p"
else
    CLIP=samples/clip.mp4
    GRAPH="movie=$CLIP:loop=0,setpts=N/(30*TB),scale=1280:720,format=yuv420p"
fi
"$FAT" target --image samples/target.png --landmarks samples/target.pts -o "$OUT/target.fatt" -q
LOG="$OUT/live.log"
"$FAT" live --no-window -i "lavfi:$GRAPH" --target "$OUT/target.fatt" \
    --record "$OUT/soak.mkv" --duration $((MINUTES * 60)) --report "$OUT/report.json" \
    2> "$LOG" &
PID=$!
trap 'kill $PID 2>/dev/null || true' EXIT
echo "minute,rss_mib,fps,dropped,p50_ms,p99_ms" > "$OUT/soak.csv"
for m in $(seq 1 "$MINUTES"); do
    sleep 60
    if ! kill -0 $PID 2>/dev/null; then
        [ "$m" -lt "$MINUTES" ] && echo "fat live ended early (see $LOG)"
        break
    fi
    rss=$(awk '/VmRSS/ {printf "%.1f", $2 / 1024}' /proc/$PID/status)
    # The last status line: "fat live  61.0 s |  30.0 fps  dropped 3 … end to end p50 16.1 p99 40.2 ms …"
    line=$(tr '\r' '\n' < "$LOG" | grep '^fat live .* s |' | tail -1)
    fps=$(sed -E 's/.*\| *([0-9.]+) fps.*/\1/' <<< "$line")
    dropped=$(sed -E 's/.*dropped ([0-9]+).*/\1/' <<< "$line")
    p50=$(sed -E 's/.*p50 ([0-9.]+).*/\1/' <<< "$line")
    p99=$(sed -E 's/.*p99 ([0-9.]+) ms.*/\1/' <<< "$line")
    echo "$m,$rss,$fps,$dropped,$p50,$p99" | tee -a "$OUT/soak.csv"
done
wait $PID || true
trap - EXIT
rm -f "$OUT/soak.mkv"
python3 - "$OUT/soak.csv" <<'PY'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
if len(rows) < 3:
    sys.exit("too few samples")
rss = [float(r["rss_mib"]) for r in rows]
p99 = [float(r["p99_ms"]) for r in rows]
base = rss[0]
spread = max(abs(x - base) / base for x in rss[1:])
k = max(1, min(10, len(rows) // 3))
first, last = sum(p99[:k]) / k, sum(p99[-k:]) / k
print(f"resident memory: first minute {base:.1f} MiB, then {min(rss[1:]):.1f}..{max(rss[1:]):.1f} MiB "
      f"(at most {100 * spread:.1f}% from the first minute)")
print(f"p99 latency: first {k} min {first:.1f} ms, last {k} min {last:.1f} ms; "
      f"dropped frames at the end: {rows[-1]['dropped']}")
ok = spread <= 0.05 and last <= 1.25 * first
print("soak: " + ("flat" if ok else "NOT flat"))
sys.exit(0 if ok else 1)
PY
