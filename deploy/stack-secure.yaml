# The secured variant of stack.yaml: every link is mutual TLS (Zenoh's
# QUIC link, UDP port 7447), every session gives its role's password, and
# the router enforces access control by certificate, as deploy/secure.yaml
# does for compose. Unlike there, no role uses the router's Unix socket: a
# task may run on any node. The certificates are Swarm secrets, so no node
# needs them on its disk: each task finds its role's key, certificate and
# Zenoh configuration (with its password), and the authority's
# certificate, under /run/secrets; the router also finds the passwords.
#
#   QMP_CERTS_AT=/run/secrets deploy/certs.sh deploy/certs
#   docker stack deploy --resolve-image never -c deploy/stack.yaml -c deploy/stack-secure.yaml qmp
#
# QMP_CERTS names another directory (default deploy/certs). Secrets cannot
# change under a running stack: new certificates need `docker stack rm`
# first. Tools on the manager reach the run with a certificate of the same
# authority: `deploy/certs.sh deploy/certs tap-host`, then
# `qmp tap --mode client --connect quic/127.0.0.1:7447 --zenoh-config deploy/certs/tap-host.json5`.

x-ca: &ca
  source: ca.pem
  target: ca.pem

services:
  router:
    environment:
      QMP_LISTEN: quic/0.0.0.0:7447
      QMP_ZENOH_CONFIG: /run/secrets/router.json5
    # QUIC is UDP: published beside stack.yaml's TCP port, where nothing listens now.
    ports:
      - target: 7447
        published: ${QMP_ROUTER_PORT:-7447}
        protocol: udp
        mode: host
    secrets:
      - *ca
      - { source: router.key, target: router.key }
      - { source: router.pem, target: router.pem }
      - { source: router.json5, target: router.json5 }
      - { source: passwords, target: passwords }

  learner:
    environment:
      QMP_CONNECT: quic/router:7447
      QMP_ZENOH_CONFIG: /run/secrets/learner.json5
    secrets:
      - *ca
      - { source: learner.key, target: learner.key }
      - { source: learner.pem, target: learner.pem }
      - { source: learner.json5, target: learner.json5 }

  primitive-server:
    environment:
      QMP_CONNECT: quic/router:7447
      QMP_ZENOH_CONFIG: /run/secrets/primitive-server.json5
    secrets:
      - *ca
      - { source: primitive-server.key, target: primitive-server.key }
      - { source: primitive-server.pem, target: primitive-server.pem }
      - { source: primitive-server.json5, target: primitive-server.json5 }

  actor:
    environment:
      QMP_CONNECT: quic/router:7447
      QMP_ZENOH_CONFIG: /run/secrets/actor.json5
    secrets:
      - *ca
      - { source: actor.key, target: actor.key }
      - { source: actor.pem, target: actor.pem }
      - { source: actor.json5, target: actor.json5 }

  tap:
    environment:
      QMP_CONNECT: quic/router:7447
      QMP_ZENOH_CONFIG: /run/secrets/tap.json5
    secrets:
      - *ca
      - { source: tap.key, target: tap.key }
      - { source: tap.pem, target: tap.pem }
      - { source: tap.json5, target: tap.json5 }

secrets:
  ca.pem:
    file: ${QMP_CERTS:-./certs}/ca.pem
  router.key:
    file: ${QMP_CERTS:-./certs}/router.key
  router.pem:
    file: ${QMP_CERTS:-./certs}/router.pem
  router.json5:
    file: ${QMP_CERTS:-./certs}/router.json5
  passwords:
    file: ${QMP_CERTS:-./certs}/passwords
  learner.key:
    file: ${QMP_CERTS:-./certs}/learner.key
  learner.pem:
    file: ${QMP_CERTS:-./certs}/learner.pem
  learner.json5:
    file: ${QMP_CERTS:-./certs}/learner.json5
  primitive-server.key:
    file: ${QMP_CERTS:-./certs}/primitive-server.key
  primitive-server.pem:
    file: ${QMP_CERTS:-./certs}/primitive-server.pem
  primitive-server.json5:
    file: ${QMP_CERTS:-./certs}/primitive-server.json5
  actor.key:
    file: ${QMP_CERTS:-./certs}/actor.key
  actor.pem:
    file: ${QMP_CERTS:-./certs}/actor.pem
  actor.json5:
    file: ${QMP_CERTS:-./certs}/actor.json5
  tap.key:
    file: ${QMP_CERTS:-./certs}/tap.key
  tap.pem:
    file: ${QMP_CERTS:-./certs}/tap.pem
  tap.json5:
    file: ${QMP_CERTS:-./certs}/tap.json5
