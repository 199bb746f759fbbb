#!/usr/bin/env bash
# The speed table of README "Measured" (issue 20): `fat deidentify` against a plain
# `ffmpeg -c:v libx264 -preset veryfast -crf 20 -c:a copy` transcode of the same clip, in one run,
# the configurations alternated within each round so that the machine's changing speed falls on
# all of them alike. Prints a Markdown table of median wall times and ratios (plain / fat).
#
#   scripts/speed.sh [ROUNDS] [FAT] [DATA]     (defaults: 3, target/release/fat, ../shared/data)
#
# The clips are composed from DATA/obama (kept in a temporary folder): s01 (720p, one face), s01
# scaled to 1080p, s01 and s03 side by side (two faces of about 150 px in 720p), and s01, s03, s05
# and s07 in a 2x2 grid (four). The landmark-file path runs on the one-face clips, with s01's
# OpenFace file (scaled for 1080p). A measurement, not a test: nothing asserts a time.
set -euo pipefail

rounds=${1:-3}
fat=$(realpath "${2:-target/release/fat}")
data=$(realpath "${3:-../shared/data}")
obama=$data/obama
[ -x "$fat" ] || { echo "speed.sh: no fat at $fat (cargo build --release)" >&2; exit 2; }
[ -f "$obama/s01.mp4" ] || { echo "speed.sh: no $obama/s01.mp4" >&2; exit 2; }

dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
cd "$dir"

ff() { ffmpeg -v error -nostdin -y "$@"; }
ff -i "$obama/s01.mp4" -c copy s01.mp4
cp "$obama/s01.openface.csv" s01.csv
ff -i "$obama/s01.mp4" -vf scale=1920:1080 -c:v libx264 -crf 18 -c:a copy s01_1080.mp4
python3 - "$obama/s01.openface.csv" s01_1080.csv <<'EOF'
import csv, sys
rows = list(csv.reader(open(sys.argv[1])))
cols = [i for i, h in enumerate(rows[0]) if h.strip()[:2] in ("x_", "y_") and h.strip()[2:].isdigit()]
for r in rows[1:]:
    for i in cols:
        r[i] = "%.3f" % (float(r[i]) * 1.5)
csv.writer(open(sys.argv[2], "w", newline="")).writerows(rows)
EOF
ff -i "$obama/s01.mp4" -i "$obama/s03.mp4" -filter_complex \
    "[0:v]scale=640:360[a];[1:v]scale=640:360[b];[a][b]hstack,pad=1280:720:0:180[v]" \
    -map "[v]" -frames:v 110 -c:v libx264 -crf 18 two.mp4
ff -i "$obama/s01.mp4" -i "$obama/s03.mp4" -i "$obama/s05.mp4" -i "$obama/s07.mp4" -filter_complex \
    "[0:v]scale=640:360[a];[1:v]scale=640:360[b];[2:v]scale=640:360[c];[3:v]scale=640:360[d];\
[a][b]hstack[t];[c][d]hstack[u];[t][u]vstack[v]" -map "[v]" -frames:v 110 -c:v libx264 -crf 18 four.mp4

# name|input|fat's arguments after the input ("-" for the plain transcode)
configs=(
  "s01 720p, plain transcode|s01.mp4|-"
  "s01 720p, **default**|s01.mp4|"
  "s01 720p, --landmarks|s01.mp4|--landmarks s01.csv"
  "s01 1080p, plain transcode|s01_1080.mp4|-"
  "s01 1080p, **default**|s01_1080.mp4|"
  "s01 1080p, --landmarks|s01_1080.mp4|--landmarks s01_1080.csv"
  "two people 720p, plain transcode|two.mp4|-"
  "two people 720p, **default**|two.mp4|"
  "four people 720p, plain transcode|four.mp4|-"
  "four people 720p, **default**|four.mp4|"
)

declare -A times
for r in $(seq "$rounds"); do
  for c in "${configs[@]}"; do
    IFS='|' read -r name input args <<<"$c"
    rm -f out.mp4
    start=$(date +%s.%N)
    if [ "$args" = "-" ]; then
      ff -i "$input" -c:v libx264 -preset veryfast -crf 20 -c:a copy out.mp4
    else
      # shellcheck disable=SC2086
      "$fat" deidentify "$input" $args -o out.mp4 -q >log.txt 2>&1 || { cat log.txt >&2; exit 1; }
    fi
    t=$(echo "$(date +%s.%N) - $start" | bc -l)
    times[$name]="${times[$name]:-} $t"
    echo "round $r: $name: $(printf %.2f "$t") s" >&2
  done
done

median() { tr ' ' '\n' | grep . | sort -g | awk '{a[NR]=$1} END {print (NR%2 ? a[(NR+1)/2] : (a[NR/2]+a[NR/2+1])/2)}'; }
echo "| clip, path | wall time (median of $rounds) | × the plain transcode |"
echo "|---|---|---|"
for c in "${configs[@]}"; do
  IFS='|' read -r name input args <<<"$c"
  m=$(echo "${times[$name]}" | median)
  if [ "$args" = "-" ]; then
    plain=$m
    printf '| %s | %.2f s | 1 |\n' "$name" "$m"
  else
    printf '| %s | %.2f s | %.2f |\n' "$name" "$m" "$(echo "$plain / $m" | bc -l)"
  fi
done
