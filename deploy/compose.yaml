# Distributed training in containers: a Zenoh router, the learner, the
# primitive-server, actors and the tap. Every role connects to the router by
# service name; the router's port is published (7447), so tools and actors
# on other machines reach the run through it (deploy/actors.yaml), and so is
# the tap's live page (8080).
#
#   deploy/build.sh                                   # the qmp:latest image
#   docker compose -f deploy/compose.yaml up          # trains push (or docker-compose)
#   QMP_TASK=reach docker compose -f deploy/compose.yaml up --scale actor=4
#
# Configuration is by environment variables named after the flags
# (`qmp <role> --help`); those below pass through from the shell.

x-role: &role
  image: ${QMP_IMAGE:-qmp:latest}
  restart: unless-stopped
  # A role stops cleanly on SIGTERM (the learner has written its last
  # checkpoint at the end of the last cycle; actors hand over finished episodes).
  stop_grace_period: 20s
  healthcheck:
    test: ["CMD", "test", "-f", "/tmp/qmp-ready"]
    interval: 2s
    timeout: 2s
    retries: 60

x-client: &client
  QMP_RUN: ${QMP_RUN:-default}
  QMP_MODE: client
  QMP_CONNECT: tcp/router:7447
  QMP_LOG: ${QMP_LOG:-info,zenoh=error}

services:
  router:
    <<: *role
    command: ["router"]
    environment:
      QMP_LOG: ${QMP_LOG:-info,zenoh=error}
    ports:
      - "${QMP_ROUTER_PORT:-7447}:7447"

  learner:
    <<: *role
    # --continue: a restarted learner continues the run in the volume.
    command: ["learner", "--continue"]
    environment:
      <<: *client
      QMP_TASK: ${QMP_TASK:-push}
      QMP_METHOD: ${QMP_METHOD:-}
      QMP_CYCLES: ${QMP_CYCLES:-50}
      QMP_SEED: ${QMP_SEED:-0}
      QMP_SET: ${QMP_SET:-}
      QMP_FREE_RUN: ${QMP_FREE_RUN:-}
      QMP_OUT: /runs/${QMP_TASK:-push}-${QMP_RUN:-default}-s${QMP_SEED:-0}
    volumes:
      - runs:/runs
    depends_on:
      router:
        condition: service_healthy
    # Once the run is complete the learner exits 0 and stays down.
    restart: on-failure

  primitive-server:
    <<: *role
    command: ["primitive-server"]
    environment:
      <<: *client
      QMP_PRIMITIVES_DIR: /opt/qmp/primitives
    depends_on:
      router:
        condition: service_healthy

  actor:
    <<: *role
    command: ["actor"]
    # Ids and seeds come from each container's host name: unique per replica.
    environment:
      <<: *client
      QMP_ENVS: ${QMP_ENVS:-4}
      # /opt/qmp/primitives: the actors answer candidate queries themselves
      # from the image's primitives, with no query to the primitive-server.
      QMP_ACTOR_PRIMITIVES_DIR: ${QMP_ACTOR_PRIMITIVES_DIR:-}
    scale: ${QMP_ACTORS:-2}
    depends_on:
      router:
        condition: service_healthy
    restart: on-failure

  tap:
    <<: *role
    command: ["tap", "--every", "${QMP_TAP_EVERY:-5}"]
    environment:
      <<: *client
      # The live page: http://localhost:8080/ on the host (QMP_TAP_PORT to change).
      QMP_TAP_HTTP: 0.0.0.0:8080
    ports:
      - "${QMP_TAP_PORT:-8080}:8080"
    depends_on:
      router:
        condition: service_healthy

volumes:
  runs:
