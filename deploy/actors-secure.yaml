# Actors on another machine for a secured run (deploy/secure.yaml): mutual
# TLS over QUIC with a certificate of the run's authority. Make it where the authority
# is, valid for the name the router is reached by, and copy it here:
#
#   QMP_CERTS_SAN=HOST QMP_CERTS_AT=/certs deploy/certs.sh deploy/certs router actor-host2   # then restart the router
#   QMP_CONNECT=quic/HOST:7447 QMP_CERT=actor-host2 \
#     docker compose -f deploy/actors.yaml -f deploy/actors-secure.yaml up --scale actor=4
#
# deploy/certs here holds ca.pem and actor-host2.{key,pem,json5} (QMP_CERTS for another directory).

services:
  actor:
    environment:
      QMP_ZENOH_CONFIG: /certs/${QMP_CERT:-actor}.json5
    volumes:
      - ${QMP_CERTS:-./certs}:/certs:ro
