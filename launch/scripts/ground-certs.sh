#!/usr/bin/env bash
# The certificates of a TLS ground link with mutual authentication ([telemetry.tls] and
# `dimu ground --tls-*`): one CA, and a certificate of each end signed by it.
#
#   launch/scripts/ground-certs.sh DIR
#
# writes DIR/ca.pem (give it to both ends), DIR/vehicle.pem + vehicle.key (the vehicle's
# [telemetry.tls]) and DIR/ground.pem + ground.key (dimu ground's), keys 0600, and keeps
# the CA's key in DIR/ca.key (move it off the vehicle). An end that listens must be named
# in its certificate by the address the other end dials (checked on connect):
#
#   VEHICLE_NAMES="IP:10.0.0.2,DNS:vehicle.local" GROUND_NAMES="IP:10.0.0.9" \
#       launch/scripts/ground-certs.sh /etc/dimu/tls
#
# Both default to this machine (IP:127.0.0.1,DNS:localhost). Needs openssl (1.1.1 or later).
set -euo pipefail
dir=${1:?usage: ground-certs.sh DIR (VEHICLE_NAMES, GROUND_NAMES: subjectAltNames)}
days=${DAYS:-825}
mkdir -p "$dir"
cd "$dir"
umask 077
# P-256 keys, PKCS#8 PEM (what rustls, under Zenoh's TLS link, reads).
openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes \
  -keyout ca.key -out ca.pem -days 3650 -subj "/CN=dimu ground link CA" \
  -addext "basicConstraints=critical,CA:TRUE" \
  -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
issue() { # issue NAME SUBJECT_ALT_NAMES
  local extensions
  extensions=$(mktemp)
  printf 'basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\nsubjectAltName=%s\n' "$2" >"$extensions"
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes \
    -keyout "$1.key" -out "$1.csr" -subj "/CN=dimu $1" 2>/dev/null
  openssl x509 -req -in "$1.csr" -CA ca.pem -CAkey ca.key -CAcreateserial \
    -days "$days" -out "$1.pem" -extfile "$extensions" 2>/dev/null
  rm -f "$1.csr" "$extensions"
}
issue vehicle "${VEHICLE_NAMES:-IP:127.0.0.1,DNS:localhost}"
issue ground "${GROUND_NAMES:-IP:127.0.0.1,DNS:localhost}"
chmod 0644 ca.pem vehicle.pem ground.pem
echo "in $dir: ca.pem, vehicle.pem + vehicle.key, ground.pem + ground.key (ca.key: keep it elsewhere)"
