#!/usr/bin/env bash
# LeRobot beside the project, for the LeRobot round-trip test (tests/trainer/lerobot/test_lerobot_package.py)
# and scripts/make_lerobot_fixture.py. LeRobot 0.4.4, the newest release for Python 3.11, pins
# torch < 2.11, av < 16, rerun-sdk < 0.27 and huggingface-hub < 0.36, so it cannot be an extra of
# this venv: it goes, without its own dependencies, into .lerobot/, which runs on top of the venv
# (PYTHONPATH=.lerobot), with the few pure-Python packages its dataset code needs that the venv
# lacks. Its video decoder, torchcodec, needs FFmpeg's shared libraries from Debian.
# Idempotent: `make install-lerobot` (and `make test-all`) call it.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/apt-install.sh "LeRobot's video decoder (torchcodec)" \
  libavcodec59 libavformat59 libavutil57 libswscale6 libswresample4 libavdevice59 libavfilter8
TARGET=.lerobot
PACKAGES=(
  lerobot==0.4.4 torchcodec==0.17.0 datasets==4.8.5 draccus==0.10.0 jsonlines==4.0.0 deepdiff==9.3.0
  orderly-set==5.5.0 mergedeep==1.3.4 pyyaml-include==2.2 toml==0.10.2 typing-inspect==0.9.0
  mypy-extensions==1.2.0 dill==0.4.1 multiprocess==0.70.19 xxhash==4.1.0 einops==0.8.2 termcolor==3.4.0
  pandas==3.1.2 python-dateutil==4.0.0 tzdata==2026.6 requests==2.34.2 urllib3==2.8.1 idna==3.22
  certifi==2026.10.19.post1 charset-normalizer==3.5.3 httpx==0.29.0 httpcore==1.0.9 h11==0.16.0
  accelerate==1.16.0 psutil==7.2.2
)
STAMP=$TARGET/.installed
WANT="${PACKAGES[*]}"
[ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$WANT" ] && exit 0
rm -rf "$TARGET"
echo "installing LeRobot 0.4.4 into $TARGET (without its pinned dependencies)"
.venv/bin/pip install -q --no-deps --target "$TARGET" "${PACKAGES[@]}"
echo "$WANT" > "$STAMP"
