#!/usr/bin/env bash
# The browser check's tools (tests/browser): Debian's Chromium, and playwright-core from npm
# as pinned by tests/browser/package-lock.json. Idempotent; `make install-browser` calls it.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/apt-install.sh "the browser check of the Rerun view" chromium fonts-dejavu-core
command -v npm >/dev/null || { echo "error: need node and npm for the browser check (playwright-core)" >&2; exit 1; }
if [ ! -d tests/browser/node_modules/playwright-core ] || [ tests/browser/package-lock.json -nt tests/browser/node_modules ]; then
  npm ci --prefix tests/browser --no-audit --no-fund --loglevel=error
  touch tests/browser/node_modules
fi
