#!/usr/bin/env bash
# Builds the app if needed (scripts/www_build.sh) and serves it on localhost:
#   bash scripts/www_serve.sh            → http://127.0.0.1:8360/   (PORT=... to change)
# Open the printed URL and click "Try the sample panorama". Ctrl-C stops the server.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh # idempotent: seconds when everything is there
bash scripts/www_build.sh
exec node scripts/www_server.mjs target/www-site --port "${PORT:-8360}" --host "${HOST:-127.0.0.1}"
