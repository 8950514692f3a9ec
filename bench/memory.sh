#!/usr/bin/env bash
# Peak resident memory of `facenorm run` on the London set (102 faces) and
# on the same set listed 4 times (408 images, as links under other names),
# for the memory target of issue #5 (< 300 MB; < 10% growth at 4×).
#
#   bench/memory.sh [MODE]      MODE: similarity (default) or tps
#   FACENORM_BIN=path/to/facenorm bench/memory.sh   (another build)
#
# Needs GNU time (/usr/bin/time) and a release build.
set -euo pipefail
cd "$(dirname "$0")/.."
mode=${1:-similarity}
faces=${FACENORM_FACES:-../shared/data/faces/frl_london_neutral}
bin=${FACENORM_BIN:-./target/release/facenorm}
[[ -x $bin ]] || cargo build --release
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# The 4× set: each JPEG linked under four names, the CSV rows repeated.
mkdir -p "$work/x4"
head -1 "$faces/dlib68_wide.csv" >"$work/x4/landmarks.csv"
for k in 1 2 3 4; do
  for f in "$faces"/*.jpg; do
    ln -s "$(cd "$(dirname "$f")" && pwd)/$(basename "$f")" "$work/x4/c${k}_$(basename "$f")"
  done
  tail -n +2 "$faces/dlib68_wide.csv" | sed "s/^/c${k}_/" >>"$work/x4/landmarks.csv"
done

peak() { # label landmarks
  /usr/bin/time -f "%M" -o "$work/rss" "$bin" -q run --landmarks "$2" --template ibug68 \
    --mode "$mode" --size 1024x1024 --out "$work/out-$1" >/dev/null 2>&1 || true
  local kb; kb=$(tail -1 "$work/rss")
  echo "$1: $(wc -l <"$2" | awk '{print $1 - 1}') faces, peak RSS $((kb / 1024)) MB" >&2
  echo "$kb"
}
a=$(peak london "$faces/dlib68_wide.csv")
b=$(peak london-x4 "$work/x4/landmarks.csv")
awk -v a="$a" -v b="$b" -v m="$mode" 'BEGIN {
  printf "mode %s: 102 faces %.0f MB, 408 faces %.0f MB, growth %+.1f%% (targets: < 300 MB, < 10%%)\n", m, a/1024, b/1024, 100*(b-a)/a }'
