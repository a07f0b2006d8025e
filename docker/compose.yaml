# The whole system on one Docker host, every process a container on one bus:
# an eclipse/zenoh router (with the access control of zenoh/router.json5), one vlc-server,
# two SAC actors on two tasks, a Rerun web viewer, and (profile "train") the trainer, which
# hands each new model to the server over the bus.
#
#   docker compose -f docker/compose.yaml up --build            # router, rerun, server, 2 actors
#   docker compose -f docker/compose.yaml --profile train up     # + vlc-train --publish on ./data
#   open http://127.0.0.1:9090/?url=rerun%2Bhttp://127.0.0.1:9876/proxy     # the live view
#
# Ports are published on 127.0.0.1 only. Docker cannot run on the machine this was written
# on: tests/test_docker.py parses this file and checks every command against our CLIs.
name: vlc-critic

x-image: &build
  context: ..
  dockerfile: docker/Dockerfile

services:
  router:
    image: eclipse/zenoh:1.10.2
    command: ["--config", "/etc/zenoh/router.json5"]
    volumes:
      - ./zenoh:/etc/zenoh:ro
    ports:
      - "127.0.0.1:7447:7447"
    restart: unless-stopped

  rerun:
    image: vlc-critic/actor:cpu
    build: { <<: *build, target: actor }
    entrypoint: ["rerun"]
    command: ["--serve-web", "--bind", "0.0.0.0", "--port", "9876", "--web-viewer-port", "9090"]
    ports:
      - "127.0.0.1:9090:9090"
      - "127.0.0.1:9876:9876"

  server:
    image: vlc-critic/server:cpu
    build: { <<: *build, target: server }
    command: ["--zenoh-config", "/etc/vlc/zenoh/server.json5", "--server-id", "server-0",
              "--rerun", "connect:rerun+http://rerun:9876/proxy"]
    depends_on: [router, rerun]
    restart: unless-stopped

  actor-reach:
    image: vlc-critic/actor:cpu
    build: { <<: *build, target: actor }
    command: ["--task", "reach-v3", "--seed", "0", "--zenoh-config", "/etc/vlc/zenoh/client.json5",
              "--out", "/runs/actor-reach", "--rerun", "connect:rerun+http://rerun:9876/proxy"]
    volumes:
      - runs:/runs
    depends_on: [server]

  actor-button:
    image: vlc-critic/actor:cpu
    build: { <<: *build, target: actor }
    command: ["--task", "button-press-topdown-v3", "--seed", "0", "--zenoh-config", "/etc/vlc/zenoh/client.json5",
              "--out", "/runs/actor-button", "--rerun", "connect:rerun+http://rerun:9876/proxy"]
    volumes:
      - runs:/runs
    depends_on: [server]

  trainer:
    image: vlc-critic/trainer:cpu
    build: { <<: *build, target: trainer }
    profiles: ["train"]
    command: ["--data", "/data/mw50-train", "--tasks", "mw50", "--out", "/runs/train", "--publish",
              "--zenoh-config", "/etc/vlc/zenoh/client.json5", "--publish-hold-s", "-1"]
    volumes:
      - ../data:/data:ro
      - runs:/runs
    depends_on: [router]

volumes:
  runs:
