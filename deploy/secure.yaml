# The secured variant of compose.yaml. The router's network port is mutual
# TLS only (Zenoh's QUIC link, UDP port 7447), for tools and machines
# elsewhere; the roles on this machine reach the router through its Unix
# socket in a volume only they mount (no network, no TLS to pay for on
# every candidate query). Every session gives its role's password, and the
# router enforces Zenoh access control: by certificate on QUIC, by password
# on the socket (only the learner puts weights and control, only actors
# episodes, only the primitive-server answers candidate queries). The
# certificates and passwords come from deploy/certs.sh, made for the paths
# the containers see (/certs):
#
#   QMP_CERTS_AT=/certs deploy/certs.sh deploy/certs
#   docker compose -f deploy/compose.yaml -f deploy/secure.yaml up
#
# QMP_CERTS names another directory (default deploy/certs). Tools on the
# host reach the run through the published port with a certificate of the
# same authority: `deploy/certs.sh deploy/certs tap-host`, then
# `qmp tap --mode client --connect quic/127.0.0.1:7447 --zenoh-config deploy/certs/tap-host.json5`.
# Plain TCP finds no listener; QUIC without a certificate of this authority
# is refused, and so is a session without a role's password.

x-certs: &certs
  - ${QMP_CERTS:-./certs}:/certs:ro
  - router-socket:/run/qmp

x-local: &local
  QMP_CONNECT: unixsock-stream//run/qmp/router.sock

services:
  router:
    environment:
      QMP_LISTEN: quic/0.0.0.0:7447,unixsock-stream//run/qmp/router.sock
      QMP_ZENOH_CONFIG: /certs/router.json5
    volumes: *certs
    # QUIC is UDP: published beside compose.yaml's TCP port, where nothing listens now.
    ports:
      - "${QMP_ROUTER_PORT:-7447}:7447/udp"

  learner:
    environment:
      <<: *local
      QMP_ZENOH_CONFIG: /certs/learner.json5
    volumes:
      - runs:/runs
      - ${QMP_CERTS:-./certs}:/certs:ro
      - router-socket:/run/qmp

  primitive-server:
    environment:
      <<: *local
      QMP_ZENOH_CONFIG: /certs/primitive-server.json5
    volumes: *certs

  actor:
    environment:
      <<: *local
      QMP_ZENOH_CONFIG: /certs/actor.json5
    volumes: *certs

  tap:
    environment:
      <<: *local
      QMP_ZENOH_CONFIG: /certs/tap.json5
    volumes: *certs

volumes:
  # The router's Unix socket, shared by the roles of this machine only.
  router-socket:
