#!/usr/bin/env bash
# Screenshot of a page of the built site with the network off (issue 32): the site is served from
# 127.0.0.1 inside a network namespace that has only a loopback interface (`unshare -n`, as root),
# and Chromium is also sent through a proxy that does not exist, so nothing outside the site can load.
# Prints every URL the browser asked for (its net log) and how many equations MathJax typeset.
#
#   bash docs/screenshots/offline_shot.sh SITE_DIR [PAGE] [OUT.png] [WIDTH,HEIGHT]
#   (defaults: PAGE physics/, OUT docs/screenshots/physics_equations_offline.png, 1280,900)
set -euo pipefail
SITE=$(realpath "$1")
PAGE=${2:-physics/}
OUT=$(realpath -m "${3:-docs/screenshots/physics_equations_offline.png}")
SIZE=${4:-1280,900}
TMP=$(mktemp -d)
[ -f "$SITE/index.html" ] || { echo "$SITE is not a built site (mkdocs build -d $SITE)" >&2; exit 1; }

unshare -n bash -s "$SITE" "$PAGE" "$TMP" "$SIZE" <<'EOF'
set -euo pipefail
SITE=$1 PAGE=$2 TMP=$3 SIZE=$4
ip link set lo up
python3 -m http.server 8765 --bind 127.0.0.1 -d "$SITE" >"$TMP/server.log" 2>&1 &
SERVER=$!
trap 'kill $SERVER' EXIT
for _ in $(seq 50); do python3 -c 'import socket; socket.create_connection(("127.0.0.1", 8765), 1)' 2>/dev/null && break; sleep 0.1; done
FLAGS=(--headless --no-sandbox --disable-gpu --disable-quic --no-first-run --disable-background-networking
       --disable-component-update --disable-sync --hide-scrollbars --proxy-server=127.0.0.1:9
       --virtual-time-budget=10000 --window-size="$SIZE")
chromium "${FLAGS[@]}" --user-data-dir="$TMP/p1" --log-net-log="$TMP/netlog.json" \
    --screenshot="$TMP/shot.png" "http://127.0.0.1:8765/$PAGE" 2>"$TMP/chromium.log"
chromium "${FLAGS[@]}" --user-data-dir="$TMP/p2" --dump-dom "http://127.0.0.1:8765/$PAGE" >"$TMP/dom.html" 2>>"$TMP/chromium.log"
EOF

python3 - "$TMP" "$OUT" <<'EOF'
import json
import pathlib
import re
import sys

tmp, out = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
log = json.loads((tmp / "netlog.json").read_text(errors="replace"))
start = log["constants"]["logEventTypes"]["URL_REQUEST_START_JOB"]
jobs = [e["params"] for e in log["events"] if e["type"] == start and "url" in e.get("params", {})]
site = "http://127.0.0.1:8765"
# what the page asked for (its initiator is the site; the navigation itself has none) and what the
# browser's own services asked for (update checks, network time: no initiator, blocked all the same)
page = sorted({j["url"] for j in jobs if j.get("initiator") == site or j["url"].startswith(site + "/")})
own = sorted({j["url"].split("?")[0] for j in jobs if j["url"] not in page})
outside = [u for u in page if not u.startswith(site + "/") and not u.startswith("data:")]
print(f"the page loaded {len(page)} URLs, outside the site: {outside or 'none'}")
print(f"Chromium's own requests (not the page's; they fail offline): {own or 'none'}")
dom = (tmp / "dom.html").read_text(errors="replace")
typeset, errors = dom.count("<mjx-container"), dom.count("<mjx-merror")
raw = len(re.findall(r'class="arithmatex">\s*\\[(\[]', dom))  # an equation MathJax left as TeX
print(f"typeset by MathJax: {typeset} equations, {errors} errors, {raw} left as raw TeX")
try:
    from PIL import Image

    Image.open(tmp / "shot.png").convert("RGB").quantize(colors=128).save(out, optimize=True)
except ImportError:  # without Pillow: the full-colour file
    out.write_bytes((tmp / "shot.png").read_bytes())
print(f"screenshot: {out} ({out.stat().st_size} bytes)")
sys.exit(1 if outside or errors or raw or not typeset else 0)
EOF
