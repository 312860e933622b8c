# The qmp image: one binary that is every role (`qmp router | learner | actor
# | primitive-server | tap`), the shipped primitives, nothing else.
#
# BASE is a Debian bookworm root file system. Without a registry,
# deploy/base-image.sh makes `qmp-base:bookworm` from Debian's packages
# (debootstrap, then docker import); with one, pass
# `--build-arg BASE=debian:bookworm-slim`. deploy/build.sh stages the
# context (the release binary and primitives/) and builds this file.
ARG BASE=qmp-base:bookworm
FROM ${BASE}
COPY qmp /usr/local/bin/qmp
COPY primitives /opt/qmp/primitives
WORKDIR /opt/qmp
# Each role writes this file once it is ready for work (compose's health check).
ENV QMP_READY_FILE=/tmp/qmp-ready
STOPSIGNAL SIGTERM
ENTRYPOINT ["/usr/local/bin/qmp"]
