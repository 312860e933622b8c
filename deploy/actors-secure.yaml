# Actors on another machine for a secured run (deploy/secure.yaml): this
# machine's router links to the run's over mutual TLS (QUIC) with a
# certificate of the run's authority, and its primitive-server and actors
# reach it through its Unix socket, each with its role's password: TLS
# where the traffic crosses the network, none on the candidate queries,
# which stay on this machine. Make the files where the authority is (the
# run's router valid for the name it is reached by) and copy them here:
#
#   QMP_CERTS_SAN=HOST QMP_CERTS_AT=/certs deploy/certs.sh deploy/certs router router-host2 primitive-server-host2 actor-host2   # then restart the router
#   QMP_CONNECT=quic/HOST:7447 QMP_HOST_NAME=host2 \
#     docker compose -f deploy/actors.yaml -f deploy/actors-secure.yaml up --scale actor=4
#
# deploy/certs here holds ca.pem, passwords (this router's dictionary) and
# {router,primitive-server,actor}-host2.{key,pem,json5} (QMP_CERTS for
# another directory). The run's router lets a linked router carry what the
# roles behind it may send; each role here is still checked by this
# machine's router against its own password. The machine's site (its actors
# ask its own server) is QMP_HOST_NAME too.

x-certs: &certs
  - ${QMP_CERTS:-./certs}:/certs:ro
  - router-socket:/run/qmp

x-local: &local
  QMP_CONNECT: unixsock-stream//run/qmp/router.sock

services:
  router:
    environment:
      QMP_LISTEN: unixsock-stream//run/qmp/router.sock
      QMP_ZENOH_CONFIG: /certs/router-${QMP_HOST_NAME:-host2}.json5
    volumes: *certs

  primitive-server:
    environment:
      <<: *local
      QMP_SITE: ${QMP_HOST_NAME:-host2}
      QMP_SERVER_ID: primitives-${QMP_HOST_NAME:-host2}
      QMP_ZENOH_CONFIG: /certs/primitive-server-${QMP_HOST_NAME:-host2}.json5
    volumes: *certs

  actor:
    environment:
      <<: *local
      QMP_SITE: ${QMP_HOST_NAME:-host2}
      QMP_ZENOH_CONFIG: /certs/actor-${QMP_HOST_NAME:-host2}.json5
    volumes: *certs

volumes:
  router-socket:
