#!/usr/bin/env bash
# Makes what a secured run needs for mutual TLS, with openssl and nothing
# downloaded: a certificate authority (ca.pem, ca.key) and, per name, a key
# and a certificate it signs (NAME.key, NAME.pem; for both server and client
# use, valid for the host names NAME, router and localhost and for
# 127.0.0.1), and a Zenoh configuration NAME.json5 that turns TLS with
# client certificates on for a role started with `--zenoh-config NAME.json5`
# and `tls/...` endpoints.
#
#   deploy/certs.sh DIR [NAME...]      # names default to: router learner primitive-server actor tap
#
# The configurations name the files as the roles will see them: under DIR,
# or under $QMP_CERTS_AT when the roles run elsewhere (a container's mount).
# An existing authority in DIR is kept, so adding a machine is
# `deploy/certs.sh DIR actor-on-host2` and copying DIR/{ca.pem,actor-on-host2.*}
# there. ca.key signs; keep it off the machines that run roles.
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
if [ ! -f "$dir/ca.pem" ]; then
  openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days 825 \
    -subj "/CN=qmp run authority" -keyout "$dir/ca.key" -out "$dir/ca.pem" 2>/dev/null
fi
for name in "${names[@]}"; do
  case $name in *[!A-Za-z0-9_-]*|"") echo "name \`$name\`: use letters, digits, - and _" >&2; exit 2 ;; esac
  ext=$(mktemp)
  printf 'subjectAltName=DNS:%s,DNS:router,DNS:localhost,IP:127.0.0.1\nextendedKeyUsage=serverAuth,clientAuth\n' "$name" >"$ext"
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -subj "/CN=$name" \
    -keyout "$dir/$name.key" -out "$dir/$name.csr" 2>/dev/null
  openssl x509 -req -in "$dir/$name.csr" -CA "$dir/ca.pem" -CAkey "$dir/ca.key" -CAcreateserial \
    -days 825 -extfile "$ext" -out "$dir/$name.pem" 2>/dev/null
  rm -f "$dir/$name.csr" "$ext"
  cat >"$dir/$name.json5" <<EOF
// Mutual TLS for \`$name\` (deploy/certs.sh): use with tls/HOST:PORT endpoints.
{
  transport: {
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
  },
}
EOF
done
chmod 644 "$dir"/*.pem "$dir"/*.json5
echo "certificates for ${names[*]} in $dir"
