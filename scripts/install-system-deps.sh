#!/usr/bin/env bash
# Debian libraries for headless MuJoCo rendering (EGL + Mesa's software GL).
# Idempotent: installs only what is missing; `make install` calls it.
set -euo pipefail
exec "$(dirname "$0")/apt-install.sh" "offscreen rendering" libegl1 libegl-mesa0 libgl1-mesa-dri
