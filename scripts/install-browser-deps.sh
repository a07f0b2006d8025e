#!/usr/bin/env bash
# The browser check's tools (tests/browser): Debian's Chromium, and playwright-core from npm
# as pinned by tests/browser/package-lock.json. Idempotent; `make install-browser` calls it.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! command -v chromium >/dev/null; then
  command -v apt-get >/dev/null || { echo "error: need Debian's chromium for the browser check and no apt-get" >&2; exit 1; }
  sudo=""
  if [ "$(id -u)" -ne 0 ]; then
    command -v sudo >/dev/null || { echo "error: need root (or sudo) to apt-get install chromium" >&2; exit 1; }
    sudo="sudo"
  fi
  echo "installing chromium (the browser check of the Rerun view)"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends chromium fonts-dejavu-core
fi
command -v npm >/dev/null || { echo "error: need node and npm for the browser check (playwright-core)" >&2; exit 1; }
if [ ! -d tests/browser/node_modules/playwright-core ] || [ tests/browser/package-lock.json -nt tests/browser/node_modules ]; then
  npm ci --prefix tests/browser --no-audit --no-fund --loglevel=error
  touch tests/browser/node_modules
fi
