# The run as a Docker Swarm stack: the same image and roles as compose.yaml,
# scheduled over the swarm's nodes. Actors are a replicated service spread
# over the nodes, the primitive-server runs once on every node and answers
# that node's actors (their site is the node's host name), the learner
# stays on the node that keeps its volume, and the router publishes its
# port on that node.
#
#   docker swarm init                                  # once (or join the nodes to a swarm)
#   docker stack deploy --resolve-image never -c deploy/stack.yaml qmp
#   docker service scale qmp_actor=6                   # more actors, anywhere in the swarm
#   docker service logs -f qmp_tap                     # live metrics; the page on port 8080
#   docker stack rm qmp
#
# Every node needs the image (deploy/build.sh there, or `docker save
# qmp:latest | ssh NODE docker load`; with a registry, QMP_IMAGE names it and
# --resolve-image can stay at its default). The learner and the router go
# to a manager node; QMP_LEARNER_NODE is another placement constraint for
# them, e.g. `node.hostname == gpu1` or `node.labels.qmp-runs == true`
# (after `docker node update --label-add qmp-runs=true NODE`). The secured
# variant is deploy/stack-secure.yaml. Variables are compose.yaml's
# (deploy/README.md, "Configuration").

x-role: &role
  image: ${QMP_IMAGE:-qmp:latest}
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

# A role that cannot reach the router yet (the swarm starts services in no
# particular order) exits with an error and is started again.
x-restart: &restart
  restart_policy:
    condition: on-failure
    delay: 3s

services:
  router:
    <<: *role
    command: ["router"]
    environment:
      QMP_LOG: ${QMP_LOG:-info,zenoh=error}
    # The port opens on the router's node itself (not the routing mesh), so
    # tools and actors.yaml elsewhere reach it as NODE:7447.
    ports:
      - target: 7447
        published: ${QMP_ROUTER_PORT:-7447}
        protocol: tcp
        mode: host
    deploy:
      # Roles resolve `router` to the task itself, not a virtual address:
      # one hop less, and QUIC (UDP) in the secured variant needs no NAT.
      endpoint_mode: dnsrr
      placement:
        constraints: ["${QMP_LEARNER_NODE:-node.role == manager}"]
      restart_policy:
        condition: any
        delay: 1s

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
    deploy:
      # Pinned: the run's directory is in this node's volume.
      placement:
        constraints: ["${QMP_LEARNER_NODE:-node.role == manager}"]
      # Once the run is complete the learner exits 0 and stays down.
      <<: *restart

  primitive-server:
    <<: *role
    command: ["primitive-server"]
    environment:
      <<: *client
      QMP_PRIMITIVES_DIR: /opt/qmp/primitives
      QMP_SITE: "{{.Node.Hostname}}"
      QMP_SERVER_ID: "primitives-{{.Node.Hostname}}"
    deploy:
      mode: global
      <<: *restart

  actor:
    <<: *role
    command: ["actor"]
    # Ids and seeds come from each task's host name (its container id): unique per replica.
    environment:
      <<: *client
      QMP_ENVS: ${QMP_ENVS:-4}
      # Candidate queries go to this node's primitive-server.
      QMP_SITE: "{{.Node.Hostname}}"
    deploy:
      replicas: ${QMP_ACTORS:-3}
      placement:
        preferences:
          - spread: node.id
      <<: *restart

  tap:
    <<: *role
    command: ["tap", "--every", "${QMP_TAP_EVERY:-5}"]
    environment:
      <<: *client
      QMP_TAP_HTTP: 0.0.0.0:8080
    ports:
      - target: 8080
        published: ${QMP_TAP_PORT:-8080}
        protocol: tcp
        mode: host
    deploy:
      placement:
        constraints: ["${QMP_LEARNER_NODE:-node.role == manager}"]
      <<: *restart

volumes:
  runs:
