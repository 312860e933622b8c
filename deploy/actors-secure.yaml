# Actors on another machine for a secured run (deploy/secure.yaml): mutual
# TLS over QUIC with certificates of the run's authority, for this
# machine's router, primitive-server and actors. Make them where the
# authority is (the run's router valid for the name it is reached by) and
# copy them here:
#
#   QMP_CERTS_SAN=HOST QMP_CERTS_AT=/certs deploy/certs.sh deploy/certs router router-host2 primitive-server-host2 actor-host2   # then restart the router
#   QMP_CONNECT=quic/HOST:7447 QMP_HOST_NAME=host2 \
#     docker compose -f deploy/actors.yaml -f deploy/actors-secure.yaml up --scale actor=4
#
# deploy/certs here holds ca.pem and {router,primitive-server,actor}-host2.{key,pem,json5}
# (QMP_CERTS for another directory). The run's router lets a linked router
# carry what the roles behind it may send; each role here is still
# checked by this machine's router against its own certificate. The
# machine's site (its actors ask its own server) is QMP_HOST_NAME too.

x-certs: &certs
  - ${QMP_CERTS:-./certs}:/certs:ro

services:
  router:
    environment:
      QMP_LISTEN: quic/0.0.0.0:7447
      QMP_ZENOH_CONFIG: /certs/router-${QMP_HOST_NAME:-host2}.json5
    volumes: *certs

  primitive-server:
    environment:
      QMP_SITE: ${QMP_HOST_NAME:-host2}
      QMP_SERVER_ID: primitives-${QMP_HOST_NAME:-host2}
      QMP_CONNECT: quic/router:7447
      QMP_ZENOH_CONFIG: /certs/primitive-server-${QMP_HOST_NAME:-host2}.json5
    volumes: *certs

  actor:
    environment:
      QMP_SITE: ${QMP_HOST_NAME:-host2}
      QMP_CONNECT: quic/router:7447
      QMP_ZENOH_CONFIG: /certs/actor-${QMP_HOST_NAME:-host2}.json5
    volumes: *certs
