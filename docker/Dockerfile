# syntax=docker/dockerfile:1
# VLC Critic images: one build, three targets (build from the repository root).
#
#   docker build -f docker/Dockerfile --target server  -t vlc-critic/server:cpu  .
#   docker build -f docker/Dockerfile --target actor   -t vlc-critic/actor:cpu   .
#   docker build -f docker/Dockerfile --target trainer -t vlc-critic/trainer:cpu .
#   docker build -f docker/Dockerfile --target server --build-arg TORCH=cuda -t vlc-critic/server:cuda .
#
# TORCH=cpu (default) installs torch's CPU build from the PyTorch index and leaves out the
# CUDA libraries; TORCH=cuda installs requirements.lock as is (PyPI's torch bundles CUDA: the
# host needs only the NVIDIA driver and the container toolkit; run with `--gpus all` and
# `--device cuda`). Both pin exactly the versions of requirements.lock.
ARG PYTHON=3.11

FROM python:${PYTHON}-slim-bookworm AS base
ARG TORCH=cpu
# Offscreen MuJoCo rendering (EGL + Mesa's software GL), as scripts/install-system-deps.sh.
RUN apt-get update \
 && apt-get install -y --no-install-recommends libegl1 libegl-mesa0 libgl1-mesa-dri \
 && rm -rf /var/lib/apt/lists/*
ENV MUJOCO_GL=egl PYOPENGL_PLATFORM=egl PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1
WORKDIR /opt/vlc
COPY requirements.lock ./
COPY proto/ proto/
COPY client/ client/
COPY service/ service/
COPY trainer/ trainer/
COPY models/ models/
RUN if [ "$TORCH" = "cpu" ]; then \
      grep -v -E '^(nvidia-|triton==)' requirements.lock > /tmp/requirements.txt \
      && pip install --index-url https://download.pytorch.org/whl/cpu \
                     --extra-index-url https://pypi.org/simple -r /tmp/requirements.txt; \
    else \
      pip install -r requirements.lock; \
    fi
# Nothing runs as root; runs and data go to mounted volumes.
RUN useradd --create-home --uid 1000 vlc && mkdir -p /runs /data && chown vlc /runs /data
USER vlc
COPY docker/zenoh/ /etc/vlc/zenoh/

# The critic: the shipped models/vlc-mw50 unless --checkpoint is given.
FROM base AS server
ENTRYPOINT ["vlc-server"]
CMD ["--zenoh-config", "/etc/vlc/zenoh/server.json5"]

# A SAC actor on one Meta-World task.
FROM base AS actor
ENTRYPOINT ["vlc-actor"]
CMD ["--task", "reach-v3", "--zenoh-config", "/etc/vlc/zenoh/client.json5", "--out", "/runs/actor"]

# Offline data generation, training (with --publish to hand models to the servers), evaluation.
FROM base AS trainer
ENTRYPOINT ["vlc-train"]
CMD ["--help"]
