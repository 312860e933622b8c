#!/usr/bin/env bash
# Makes what a secured run needs for mutual TLS, with openssl and nothing
# downloaded: a certificate authority (ca.pem, ca.key) and, per name, a key
# and a certificate it signs (NAME.key, NAME.pem; for both server and client
# use, valid for the host names NAME, router and localhost and for
# 127.0.0.1), and a Zenoh configuration NAME.json5 that turns TLS with
# client certificates on for a role started with `--zenoh-config NAME.json5`
# and `quic/HOST:PORT` endpoints (Zenoh's QUIC link: TLS 1.3 over UDP).
# Every role also gets a password (DIR/passwords, `role:password` lines, one
# per role, kept when it exists), and every configuration carries its
# role's: Zenoh's user-password authentication, which the router asks of
# every session. On the network a role is known by its certificate; on a
# Unix socket of the router's (`unixsock-stream//PATH` endpoints: roles on
# the router's own machine, no TLS), by its password.
#
#   deploy/certs.sh DIR [NAME...]      # names default to: router learner primitive-server actor tap
#
# A name is a role (router, learner, primitive-server, actor, tap), or a role
# and a suffix after `-` or `_` (actor-host2): the certificate's common name
# is the role, and the router's configuration carries Zenoh access control
# by common name, so a learner's certificate may put weights and control,
# an actor's episodes, a primitive-server's candidates, a tap's test
# requests, a linked router's (another machine's router) what the roles
# behind it may, and nothing else may (deny by default); the same rules
# hold on a Unix socket for the role whose password a session gave. Every
# role may subscribe and query.
#
# The configurations name the files as the roles will see them: under DIR,
# or under $QMP_CERTS_AT when the roles run elsewhere (a container's mount).
# An existing authority in DIR is kept, so adding a machine is
# `deploy/certs.sh DIR actor-host2` and copying DIR/{ca.pem,actor-host2.*}
# there (and DIR/passwords where a router runs); the router needs no change. ca.key signs; keep it off the machines
# that run roles. Actors elsewhere reach the router as HOST: make its
# certificate valid for that name too, with QMP_CERTS_SAN=HOST[,HOST...]
# (names or IPv4 addresses). QMP_CERTS_MODE (default 600) is the mode of
# the keys, the configurations and the passwords (they hold secrets): a
# container that runs as another user than the one who made them needs 644.
set -euo pipefail
dir=${1:?usage: deploy/certs.sh DIR [NAME...]}
shift
names=("$@")
[ ${#names[@]} -gt 0 ] || names=(router learner primitive-server actor tap)
command -v openssl >/dev/null || { echo "openssl is needed (apt-get install openssl)" >&2; exit 1; }
mkdir -p "$dir"
dir=$(cd "$dir" && pwd)
at=${QMP_CERTS_AT:-$dir}
umask 077
# More names the certificates are valid for (a router reached as HOST).
san=
IFS=, read -ra extra <<<"${QMP_CERTS_SAN:-}"
for h in "${extra[@]}"; do
  case $h in
    "") ;;
    *[!0-9.]*) san+=",DNS:$h" ;;
    *) san+=",IP:$h" ;;
  esac
done
roles=(primitive-server router learner actor tap)
role_of() {
  local r
  for r in "${roles[@]}"; do
    case $1 in "$r"|"$r"-*|"$r"_*) echo "$r"; return ;; esac
  done
  return 1
}
if [ ! -f "$dir/ca.pem" ]; then
  openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days 825 \
    -subj "/CN=qmp run authority" -keyout "$dir/ca.key" -out "$dir/ca.pem" 2>/dev/null
fi
# One password per role, made once.
touch "$dir/passwords"
password_of() {
  local line
  line=$(grep "^$1:" "$dir/passwords" || true)
  if [ -z "$line" ]; then
    line="$1:$(openssl rand -hex 24)"
    echo "$line" >>"$dir/passwords"
  fi
  echo "${line#*:}"
}
# Zenoh access control for the router: by certificate name on the network,
# by the password's user on a Unix socket (a machine-local session).
acl() {
  cat <<'ACL'

  access_control: {
    enabled: true,
    default_permission: "deny",
    rules: [
      { id: "read", permission: "allow", flows: ["ingress"], key_exprs: ["qmp/**"],
        messages: ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"] },
      { id: "deliver", permission: "allow", flows: ["egress"], key_exprs: ["qmp/**"],
        messages: ["put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
                   "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"] },
      { id: "learner-puts", permission: "allow", flows: ["ingress"], messages: ["put"],
        key_exprs: ["qmp/*/weights", "qmp/*/control", "qmp/*/metrics/learner/*"] },
      { id: "learner-answers", permission: "allow", flows: ["ingress"], messages: ["declare_queryable", "reply"],
        key_exprs: ["qmp/*/weights", "qmp/*/progress"] },
      { id: "learner-alive", permission: "allow", flows: ["ingress"], messages: ["liveliness_token"],
        key_exprs: ["qmp/*/alive/learner/*"] },
      { id: "actor-puts", permission: "allow", flows: ["ingress"], messages: ["put"],
        key_exprs: ["qmp/*/episodes", "qmp/*/metrics/actor/*", "qmp/*/tests/*"] },
      { id: "actor-alive", permission: "allow", flows: ["ingress"], messages: ["liveliness_token"],
        key_exprs: ["qmp/*/alive/actor/*"] },
      { id: "server-answers", permission: "allow", flows: ["ingress"], messages: ["declare_queryable", "reply"],
        key_exprs: ["qmp/*/candidates/*"] },
      { id: "server-puts", permission: "allow", flows: ["ingress"], messages: ["put"],
        key_exprs: ["qmp/*/metrics/primitive-server/*"] },
      { id: "server-alive", permission: "allow", flows: ["ingress"], messages: ["liveliness_token"],
        key_exprs: ["qmp/*/alive/primitive-server/*"] },
      { id: "tap-puts", permission: "allow", flows: ["ingress"], messages: ["put"],
        key_exprs: ["qmp/*/test-requests"] },
      { id: "tap-alive", permission: "allow", flows: ["ingress"], messages: ["liveliness_token"],
        key_exprs: ["qmp/*/alive/tap/*"] },
    ],
    subjects: [
      { id: "learner", cert_common_names: ["learner"] },
      { id: "actor", cert_common_names: ["actor"] },
      { id: "primitive-server", cert_common_names: ["primitive-server"] },
      { id: "tap", cert_common_names: ["tap"] },
      { id: "router", cert_common_names: ["router"] },
      { id: "learner-here", usernames: ["learner"], link_protocols: ["unixsock-stream"] },
      { id: "actor-here", usernames: ["actor"], link_protocols: ["unixsock-stream"] },
      { id: "primitive-server-here", usernames: ["primitive-server"], link_protocols: ["unixsock-stream"] },
      { id: "tap-here", usernames: ["tap"], link_protocols: ["unixsock-stream"] },
    ],
    policies: [
      { subjects: ["learner", "actor", "primitive-server", "tap",
                   "learner-here", "actor-here", "primitive-server-here", "tap-here"], rules: ["read", "deliver"] },
      { subjects: ["learner", "learner-here"], rules: ["learner-puts", "learner-answers", "learner-alive"] },
      { subjects: ["actor", "actor-here"], rules: ["actor-puts", "actor-alive"] },
      { subjects: ["primitive-server", "primitive-server-here"], rules: ["server-answers", "server-puts", "server-alive"] },
      { subjects: ["tap", "tap-here"], rules: ["tap-puts", "tap-alive"] },
      // A linked router (a machine's own, deploy/actors.yaml) carries what
      // the roles behind it may send, whichever they are.
      { subjects: ["router"], rules: ["read", "deliver", "learner-puts", "learner-answers", "learner-alive",
                                      "actor-puts", "actor-alive", "server-answers", "server-puts", "server-alive",
                                      "tap-puts", "tap-alive"] },
    ],
  },
ACL
}
for name in "${names[@]}"; do
  case $name in *[!A-Za-z0-9_-]*|"") echo "name \`$name\`: use letters, digits, - and _" >&2; exit 2 ;; esac
  role=$(role_of "$name") || { echo "name \`$name\`: start it with a role (${roles[*]}), e.g. actor-host2" >&2; exit 2; }
  ext=$(mktemp)
  printf 'subjectAltName=DNS:%s,DNS:router,DNS:localhost,IP:127.0.0.1%s\nextendedKeyUsage=serverAuth,clientAuth\n' "$name" "$san" >"$ext"
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -subj "/CN=$role" \
    -keyout "$dir/$name.key" -out "$dir/$name.csr" 2>/dev/null
  openssl x509 -req -in "$dir/$name.csr" -CA "$dir/ca.pem" -CAkey "$dir/ca.key" -CAcreateserial \
    -days 825 -extfile "$ext" -out "$dir/$name.pem" 2>/dev/null
  rm -f "$dir/$name.csr" "$ext"
  password=$(password_of "$role")
  dictionary=
  [ "$role" != router ] || dictionary=", dictionary_file: \"$at/passwords\""
  cat >"$dir/$name.json5" <<EOF
// Mutual TLS for \`$name\` (deploy/certs.sh): use with quic/HOST:PORT endpoints,
// and the role's password, which the router asks of every session (on its
// Unix socket, unixsock-stream//PATH, the password alone says the role).
// (Zenoh's QUIC link reads its TLS settings from transport.link.tls.)
{
  transport: {
    auth: { usrpwd: { user: "$role", password: "$password"$dictionary } },
    link: {
      tls: {
        root_ca_certificate: "$at/ca.pem",
        listen_private_key: "$at/$name.key",
        listen_certificate: "$at/$name.pem",
        connect_private_key: "$at/$name.key",
        connect_certificate: "$at/$name.pem",
        enable_mtls: true,
      },
    },
  },$( [ "$role" = router ] && acl )
}
EOF
done
chmod 644 "$dir"/*.pem
chmod "${QMP_CERTS_MODE:-600}" "$dir"/*.key "$dir"/*.json5 "$dir/passwords"
chmod 600 "$dir/ca.key"
echo "certificates for ${names[*]} in $dir"
