#!/usr/bin/env bash
# Measures how well fat keeps expressions on the shared real clips: for every clip of
# ../shared/data/obama, every London target given and both landmark paths (the clip's landmark file,
# and the built-in tracker), `fat deidentify` then `fat audit --json`, and a Markdown table of the
# audit's figures per clip and per target group.
#
#   scripts/expressions.sh [OUT] [CLIPS] [TUNED] [HELD_OUT]
#
# OUT (default target/expressions) holds the targets, outputs and audits; CLIPS the clip names
# ("s01 s02 …", default all seven); TUNED and HELD_OUT the targets (defaults "001 010 042" and
# "005 020 033 038"): London subjects (a target is made from the photo), built-in targets
# (`builtin:NAME`), or `default` (no --target: the built-in target fat chooses); the table reports
# the two groups separately. FAT_BIN names the binary
# (default target/release/fat); PATHS ("file tracked") the landmark paths.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-target/expressions}
CLIPS=${2:-"s01 s02 s03 s04 s05 s06 s07"}
TUNED=${3:-"001 010 042"}
HELD=${4:-"005 020 033 038"}
PATHS=${PATHS:-"file tracked"}
FAT=${FAT_BIN:-target/release/fat}
DATA=../shared/data
[ -d "$DATA/obama" ] || { echo "expressions: $DATA/obama is missing" >&2; exit 1; }
mkdir -p "$OUT"
for t in $TUNED $HELD; do
  case "$t" in builtin:*|default) continue ;; esac
  [ -f "$OUT/t$t.fatt" ] || "$FAT" -q target --image "$DATA/london/${t}_neutral.jpg" \
    --landmarks "$DATA/london/${t}_neutral.pts" -o "$OUT/t$t.fatt"
done
# The --target arguments of target $1.
target_args() {
  case "$1" in
    default) ;;
    builtin:*) echo "--target $1" ;;
    *) echo "--target $OUT/t$1.fatt" ;;
  esac
}
for c in $CLIPS; do
  for t in $TUNED $HELD; do
    for p in $PATHS; do
      name="$OUT/$c.$t.$p"
      args=()
      [ "$p" = file ] && args=(--landmarks "$DATA/obama/$c.openface.csv")
      # shellcheck disable=SC2046
      "$FAT" -q deidentify "$DATA/obama/$c.mp4" "${args[@]}" $(target_args "$t") \
        -o "$name.mp4" --report "$name.report.json"
      "$FAT" -q audit "$DATA/obama/$c.mp4" "$name.mp4" --json "$name.audit.json" >/dev/null || true
      echo "expressions: $name" >&2
    done
  done
done
python3 - "$OUT" "$CLIPS" "$TUNED" "$HELD" "$PATHS" <<'EOF'
import json, sys, statistics as st
out, clips, tuned, held, paths = sys.argv[1], *[a.split() for a in sys.argv[2:]]
acts = ["mouth_open", "mouth_width", "brow_raise", "eye_open"]
def load(c, t, p):
    with open(f"{out}/{c}.{t}.{p}.audit.json") as f:
        return json.load(f)
def fmt(x):
    return "—" if x is None else f"{x:.2f}"
for group, targets in (("tuned on", tuned), ("held out", held)):
    if not targets:
        continue
    print(f"\n### Targets {group}: {', '.join(targets)}\n")
    print("| clip | path | mouth open r | mouth open gain | mouth width r | brow r | eye r | eye gain | jitter out/orig | re-identified | obscured |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    summary = {p: {k: [] for k in ["mo", "mg", "mw", "br", "ey", "eg", "reid"]} for p in paths}
    for c in clips:
        for p in paths:
            rows = [load(c, t, p) for t in targets]
            def mean(key, act=None):
                v = [r[key][act] if act else r[key] for r in rows]
                v = [x for x in v if x is not None]
                return st.mean(v) if v else None
            mo, mg = mean("motion_correlation", "mouth_open"), mean("motion_gain", "mouth_open")
            mw, br = mean("motion_correlation", "mouth_width"), mean("motion_correlation", "brow_raise")
            ey, eg = mean("motion_correlation", "eye_open"), mean("motion_gain", "eye_open")
            jo, jr = mean("jitter_output"), mean("jitter_original")
            reid = sum(r["reidentified_rate"] > 0 for r in rows)
            obsc = sum(r["obscured_frames"] for r in rows)
            frames = sum(r["frames_with_face"] for r in rows)
            mins = min(r["motion_correlation"]["mouth_open"] or 0 for r in rows)
            for k, v in zip(["mo", "mg", "mw", "br", "ey", "eg"], [mo, mg, mw, br, ey, eg]):
                summary[p][k].append(v)
            summary[p]["reid"].append(reid)
            summary[p].setdefault("min", []).append(mins)
            print(f"| {c} | {p} | {fmt(mo)} (min {fmt(mins)}) | {fmt(mg)} | {fmt(mw)} | {fmt(br)} | {fmt(ey)} | {fmt(eg)} | {fmt(jo)} / {fmt(jr)} | {reid} of {len(rows)} | {obsc} / {frames} |")
    for p in paths:
        s = summary[p]
        m = lambda k: st.mean([x for x in s[k] if x is not None])
        print(f"| **all** | {p} | **{m('mo'):.2f}** (min {min(s['min']):.2f}) | **{m('mg'):.2f}** | {m('mw'):.2f} | **{m('br'):.2f}** | **{m('ey'):.2f}** | {m('eg'):.2f} | | {sum(s['reid'])} | |")
EOF
