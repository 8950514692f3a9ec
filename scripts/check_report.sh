#!/usr/bin/env bash
# Checks a `facenorm compare` report in a real browser (headless Chromium).
#
#   scripts/check_report.sh [--install] DIR
#
# - Copies DIR/index.html alone into an empty temporary folder (so any
#   reference to a file beside it, or to the network, shows up as a broken
#   image), loads it headless, and records in the DOM: the number of <img>
#   elements, those with naturalWidth 0, the summary table's rows, and
#   whether the difference picker computes an image when the pair changes.
# - Fails unless every image loaded, the table has one row per mode of
#   DIR/summary.csv, and the picker worked.
# - Writes a screenshot of the whole page to DIR/screenshot.png: 1400 px
#   wide and as tall as the page measured in the first load (at most
#   16000 px, Chromium's limit for one capture), so the spread plot and the
#   worst-face thumbnails at the bottom are in it.
# - Skips (exit 0, with a message) when Chromium is absent; --install
#   installs Debian's `chromium` package first.
set -euo pipefail

install=0
if [[ "${1:-}" == "--install" ]]; then
    install=1
    shift
fi
dir=${1:?usage: scripts/check_report.sh [--install] DIR}
html="$dir/index.html"
[[ -f "$html" ]] || { echo "check_report: $html not found" >&2; exit 1; }
[[ -f "$dir/summary.csv" ]] || { echo "check_report: $dir/summary.csv not found" >&2; exit 1; }

find_browser() {
    for b in chromium chromium-browser google-chrome; do
        if command -v "$b" >/dev/null 2>&1; then
            command -v "$b"
            return 0
        fi
    done
    return 1
}

browser=$(find_browser || true)
if [[ -z "$browser" && $install == 1 ]]; then
    sudo_cmd=""
    [[ $(id -u) == 0 ]] || sudo_cmd="sudo"
    $sudo_cmd apt-get install -y chromium >/dev/null
    browser=$(find_browser || true)
fi
if [[ -z "$browser" ]]; then
    echo "check_report: skipped: chromium not found (run with --install to install Debian's chromium)"
    exit 0
fi

# Modes: data rows of summary.csv (descriptions hold no line breaks).
modes=$(($(wc -l <"$dir/summary.csv") - 1))

# No external references at all: the page must work offline.
if grep -Eq '(src|href)="(https?:)?//|url\((https?:)?//' "$html"; then
    echo "check_report: FAIL: $html references the network" >&2
    exit 1
fi

work=$(mktemp -d)
profile=$(mktemp -d)
trap 'rm -rf "$work" "$profile"' EXIT

probe='<script>
window.addEventListener("load", function () {
  var imgs = document.images, broken = [];
  for (var i = 0; i < imgs.length; i++) {
    if (!(imgs[i].complete && imgs[i].naturalWidth > 0)) broken.push(imgs[i].alt || ("#" + i));
  }
  var rows = document.querySelectorAll("#summary tbody tr").length;
  var diff = "absent", db = document.getElementById("db");
  if (db && db.options.length > 1) {
    db.selectedIndex = (db.selectedIndex + 1) % db.options.length;
    db.dispatchEvent(new Event("change"));
    var cv = document.getElementById("diffcanvas"), cap = document.getElementById("diffcap");
    diff = (cv.style.display === "block" && cap.textContent.indexOf("cannot") < 0) ? "ok" : "fail";
  }
  // The page height before the probe adds its line, for the screenshot.
  var height = Math.ceil(Math.max(document.documentElement.scrollHeight, document.body.scrollHeight));
  var pre = document.createElement("pre");
  pre.textContent = "FACENORM-CHECK images=" + imgs.length + " broken=" + broken.length +
    " height=" + height +
    " rows=" + rows + " diff=" + diff + " missing=[" + broken.join("|") + "] END";
  document.body.appendChild(pre);
});
</script>'
# Insert the probe before </body> (the page's own scripts run first).
PROBE="$probe" awk '{ i = index($0, "</body>"); if (i) $0 = substr($0, 1, i - 1) ENVIRON["PROBE"] substr($0, i); print }' \
    "$html" >"$work/index.html"

flags=(--headless --no-sandbox --disable-gpu --disable-background-networking
    --disable-component-update --disable-sync --no-first-run --hide-scrollbars
    --user-data-dir="$profile")
# The same width as the screenshot, so the measured height is the one it needs.
width=1400
dom=$(timeout 180 "$browser" "${flags[@]}" --window-size=$width,3000 --virtual-time-budget=15000 --dump-dom \
    "file://$work/index.html" 2>/dev/null || true)
line=$(grep -o 'FACENORM-CHECK[^<]*END' <<<"$dom" || true)
if [[ -z "$line" ]]; then
    echo "check_report: FAIL: the page did not finish loading in $browser" >&2
    exit 1
fi
echo "check_report: $line (expected rows=$modes)"

num() { sed -n "s/.* $1=\([0-9a-z]*\).*/\1/p" <<<"$line"; }

# The whole page: its measured height plus a margin, within 600..16000 px.
height=$(num height)
[[ "$height" =~ ^[0-9]+$ ]] || height=8000
height=$((height + 40))
((height < 600)) && height=600
if ((height > 16000)); then
    echo "check_report: warning: the page is $height px tall; the screenshot stops at 16000" >&2
    height=16000
fi
shot="$(cd "$dir" && pwd)/screenshot.png"
rm -f "$shot"
timeout 180 "$browser" "${flags[@]}" --virtual-time-budget=15000 --window-size=$width,$height \
    --screenshot="$shot" "file://$(cd "$dir" && pwd)/index.html" >/dev/null 2>&1 || true
if [[ -s "$shot" ]]; then
    echo "check_report: screenshot $shot (${width}×${height})"
else
    echo "check_report: warning: no screenshot" >&2
fi
fail=0
[[ $(num images) -gt 0 ]] || { echo "check_report: FAIL: no images on the page" >&2; fail=1; }
[[ $(num broken) == 0 ]] || { echo "check_report: FAIL: broken images: $line" >&2; fail=1; }
[[ $(num rows) == "$modes" ]] || { echo "check_report: FAIL: table has $(num rows) rows, summary.csv has $modes modes" >&2; fail=1; }
[[ $(num diff) == ok ]] || { echo "check_report: FAIL: the difference picker did not draw" >&2; fail=1; }
[[ $fail == 0 ]] && echo "check_report: OK ($dir/screenshot.png)"
exit $fail
