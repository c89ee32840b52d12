#!/usr/bin/env bash
# End-to-end test of the browser app: first tests/e2e/modules.mjs (no browser: no import cycles,
# no module over 400 lines, nothing of the npm core re-implemented in www/, the message kinds,
# the point maths), then builds the site (scripts/www_build.sh), serves it on a free
# localhost port (cross-origin isolated: the threaded engine), runs tests/e2e/run.mjs in headless
# Chromium twice (with --enable-unsafe-webgpu, and without it: the CPU path), then once against a
# second server without COOP/COEP (the single-threaded engine), then tests/e2e/tour.mjs (the tour
# queue across a reload, its zip, the mesh view, stereo views, WebXR's entry), stops the servers.
# Screenshots, exports and summary.json land in
# target/e2e/. Installs Chromium (apt) and playwright-core (npm, tests/e2e/node_modules) if missing.
#   bash scripts/www_test.sh [--mode webgpu|cpu|both]
set -euo pipefail
cd "$(dirname "$0")/.."
mode=both
if [ "${1:-}" = "--mode" ]; then mode=${2:?--mode needs webgpu, cpu or both}; fi

log() { printf '[www_test] %s\n' "$*" >&2; }
start=$(date +%s)

command -v node >/dev/null 2>&1 || bash scripts/setup.sh
if [ ! -x "${CHROMIUM:-/usr/bin/chromium}" ]; then
  log "apt-get install chromium"
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium
fi

log "module checks (tests/e2e/modules.mjs)"
node tests/e2e/modules.mjs --www www

bash scripts/www_build.sh

if [ ! -f tests/e2e/node_modules/playwright-core/package.json ]; then
  log "npm install (playwright-core)"
  (cd tests/e2e && npm install --prefer-offline --no-audit --no-fund --loglevel=error)
fi

out=target/e2e
rm -rf "$out"
mkdir -p "$out"
# Two servers of the site (their pids in `servers`); url_of LOG prints a server's URL once it
# listens.
servers=()
trap 'kill "${servers[@]}" 2>/dev/null || true; wait "${servers[@]}" 2>/dev/null || true' EXIT
url_of() {
  local u
  for _ in $(seq 100); do
    u=$(sed -n 's/^rpg360 app: //p' "$1")
    [ -n "$u" ] && { echo "$u"; return 0; }
    sleep 0.1
  done
  log "the server did not start"; cat "$1" >&2; return 1
}
node scripts/www_server.mjs target/www-site --port 0 > "$out/server.log" 2>&1 &
servers+=($!)
# The same site without COOP/COEP, as a plain static host serves it: the page runs single-threaded.
node scripts/www_server.mjs target/www-site --port 0 --no-isolation > "$out/server-plain.log" 2>&1 &
servers+=($!)
url=$(url_of "$out/server.log")
plain_url=$(url_of "$out/server-plain.log")
log "serving target/www-site at $url (cross-origin isolated) and $plain_url (not isolated)"

rc=0
(cd tests/e2e && node run.mjs --url "$url" --plain-url "$plain_url" --site ../../target/www-site --out "../../$out" --mode "$mode") || rc=$?
# The tour (queue, reload, resume, export zip), the mesh view, the stereo views and WebXR's entry.
log "tour, mesh, stereo and WebXR (tests/e2e/tour.mjs)"
(cd tests/e2e && node tour.mjs --url "$url" --site ../../target/www-site --out "../../$out/tour") || rc=$?
log "done in $(( $(date +%s) - start )) s (rc $rc); screenshots and exports in $out/"
exit $rc
