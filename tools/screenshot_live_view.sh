#!/usr/bin/env bash
# The README's live-view picture: `reactor-sim run config/pid_setpoint.yaml --foxglove` drawn by
# tests/live_client/layout_page.html (config/foxglove_layout.json's panels, a page of ours on @foxglove/ws-protocol;
# not the Foxglove app) in headless Chromium (Debian package chromium), driven through its DevTools port by
# tests/live_client/screenshot.mjs. Run it in a private network (e.g. the machine's isolation wrapper): the
# server listens on 127.0.0.1:${PORT:-8765}.  Usage: tools/screenshot_live_view.sh [OUT.png]
set -euo pipefail
cd "$(dirname "$0")/.."
. tools/env.sh
out=${1:-docs/live_view.png}
port=${PORT:-8765}
build=tests/live_client/build
mkdir -p "$build"
tests/live_client/node_modules/.bin/esbuild tests/live_client/layout_page.mjs --bundle --format=iife \
  --log-level=warning --outfile="$build/layout_page.js"
cp tests/live_client/layout_page.html "$build/"
reactor-sim run config/pid_setpoint.yaml --foxglove "127.0.0.1:$port" >/dev/null &
run=$!
chromium --headless --no-sandbox --disable-gpu --disable-background-networking --disable-component-update \
  --disable-sync --no-first-run --hide-scrollbars --window-size=1400,860 --remote-debugging-port=9223 \
  about:blank 2>/dev/null &
browser=$!
# the page connects once the server is up, the lockstep run starts with its subscription, the shot is taken once
# the stream has ended (the page's title says "rendered")
status=0
node tests/live_client/screenshot.mjs 9223 "file://$PWD/$build/layout_page.html?url=ws://127.0.0.1:$port" "$out" \
  "${SHOT_TIMEOUT_S:-400}" || status=$?
kill "$browser"
wait "$run" || status=$?
exit "$status"
