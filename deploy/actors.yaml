# Actors on another machine: they need only the router's address.
#
#   QMP_CONNECT=tcp/HOST:7447 docker compose -f deploy/actors.yaml up --scale actor=4
#
# HOST is the machine running deploy/compose.yaml (its published port 7447).
# Same image (deploy/build.sh there, or `docker save qmp:latest | ssh HOST docker load`).
#
# This machine gets its own router, linked to the run's, and its own
# primitive-server (the primitives are frozen and shipped in the image):
# the actors talk to them, so the weights cross between the machines once,
# not once per actor, and candidate queries stay on this machine (its
# server and actors share a site, QMP_SITE, default host2, one name per
# machine; a server answers its own site's queries only). tests/two-hosts.sh
# measures the link (docs/distributed.md, "Running it").

x-role: &role
  image: ${QMP_IMAGE:-qmp:latest}
  restart: on-failure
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
  # This machine's site (one name per machine): its actors ask its own server.
  QMP_SITE: ${QMP_SITE:-host2}

services:
  router:
    <<: *role
    command: ["router"]
    environment:
      QMP_CONNECT: ${QMP_CONNECT:?set QMP_CONNECT=tcp/HOST:7447, the router of the run}
      QMP_LOG: ${QMP_LOG:-info,zenoh=error}
    # `host.docker.internal` is this machine, for a router published here.
    extra_hosts:
      - "host.docker.internal:host-gateway"

  primitive-server:
    <<: *role
    command: ["primitive-server"]
    environment:
      <<: *client
      QMP_PRIMITIVES_DIR: /opt/qmp/primitives
      # Its own name in the run's metrics (the run's server is `primitives`).
      QMP_SERVER_ID: primitives-${QMP_SITE:-host2}
    depends_on:
      router:
        condition: service_healthy

  actor:
    <<: *role
    command: ["actor"]
    environment:
      <<: *client
      QMP_ENVS: ${QMP_ENVS:-4}
    scale: ${QMP_ACTORS:-2}
    depends_on:
      router:
        condition: service_healthy
