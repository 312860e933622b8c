# The secured variant of compose.yaml: every link is mutual TLS (Zenoh's
# QUIC link, UDP port 7447), and the
# router enforces Zenoh access control by certificate (only the learner puts
# weights and control, only actors episodes, only the primitive-server
# answers candidate queries). The certificates come from deploy/certs.sh,
# made for the paths the containers see (/certs):
#
#   QMP_CERTS_AT=/certs deploy/certs.sh deploy/certs
#   docker compose -f deploy/compose.yaml -f deploy/secure.yaml up
#
# QMP_CERTS names another directory (default deploy/certs). Tools on the
# host reach the run through the published port with a certificate of the
# same authority: `deploy/certs.sh deploy/certs tap-host`, then
# `qmp tap --mode client --connect quic/127.0.0.1:7447 --zenoh-config deploy/certs/tap-host.json5`.
# Plain TCP finds no listener; QUIC without a certificate of this authority is refused.

x-certs: &certs
  - ${QMP_CERTS:-./certs}:/certs:ro

services:
  router:
    environment:
      QMP_LISTEN: quic/0.0.0.0:7447
      QMP_ZENOH_CONFIG: /certs/router.json5
    volumes: *certs
    # QUIC is UDP: published beside compose.yaml's TCP port, where nothing listens now.
    ports:
      - "${QMP_ROUTER_PORT:-7447}:7447/udp"

  learner:
    environment:
      QMP_CONNECT: quic/router:7447
      QMP_ZENOH_CONFIG: /certs/learner.json5
    volumes:
      - runs:/runs
      - ${QMP_CERTS:-./certs}:/certs:ro

  primitive-server:
    environment:
      QMP_CONNECT: quic/router:7447
      QMP_ZENOH_CONFIG: /certs/primitive-server.json5
    volumes: *certs

  actor:
    environment:
      QMP_CONNECT: quic/router:7447
      QMP_ZENOH_CONFIG: /certs/actor.json5
    volumes: *certs

  tap:
    environment:
      QMP_CONNECT: quic/router:7447
      QMP_ZENOH_CONFIG: /certs/tap.json5
    volumes: *certs
