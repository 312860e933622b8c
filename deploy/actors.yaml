# Actors on another machine: they need only the router's address.
#
#   QMP_CONNECT=tcp/HOST:7447 docker compose -f deploy/actors.yaml up --scale actor=4
#
# HOST is the machine running deploy/compose.yaml (its published port 7447).
# Same image (deploy/build.sh there, or `docker save qmp:latest | ssh HOST docker load`).

services:
  actor:
    image: ${QMP_IMAGE:-qmp:latest}
    command: ["actor"]
    restart: on-failure
    stop_grace_period: 20s
    environment:
      QMP_RUN: ${QMP_RUN:-default}
      QMP_MODE: client
      QMP_CONNECT: ${QMP_CONNECT:?set QMP_CONNECT=tcp/HOST:7447, the router of the run}
      QMP_ENVS: ${QMP_ENVS:-4}
      QMP_LOG: ${QMP_LOG:-info,zenoh=error}
    scale: ${QMP_ACTORS:-2}
    # `host.docker.internal` is this machine, for a router published here.
    extra_hosts:
      - "host.docker.internal:host-gateway"
    healthcheck:
      test: ["CMD", "test", "-f", "/tmp/qmp-ready"]
      interval: 2s
      timeout: 2s
      retries: 60
