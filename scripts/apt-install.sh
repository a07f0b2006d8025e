#!/usr/bin/env bash
# apt-install.sh WHY PACKAGE...: installs those Debian packages that are missing, as root or
# through sudo, and says why; a clear error where neither apt-get nor root is at hand.
# Idempotent (nothing runs when all are installed); the other install scripts call it.
set -euo pipefail
why=$1
shift
missing=()
for p in "$@"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
command -v apt-get >/dev/null || { echo "error: need ${missing[*]} for $why and no apt-get to install them" >&2; exit 1; }
sudo=""
if [ "$(id -u)" -ne 0 ]; then
  command -v sudo >/dev/null || { echo "error: need root (or sudo) to apt-get install ${missing[*]}" >&2; exit 1; }
  sudo="sudo"
fi
echo "installing ${missing[*]} ($why)"
$sudo apt-get update -qq
DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
