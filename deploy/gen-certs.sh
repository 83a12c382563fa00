#!/usr/bin/env bash
# Test certificates for Zenoh mutual TLS: a CA, the router's certificate and one client
# certificate per role. The client certificates' common names (CN = role) are what the
# router's access control matches (`cert_common_names`), next to the user name.
#
#   deploy/gen-certs.sh [-o DIR] [-s SAN]... [-d DAYS] [ROLE...]
#
#   -o DIR   output directory (default: ./certs); created with mode 0700
#   -s SAN   extra subjectAltName of the router certificate, repeatable, e.g.
#            -s IP:192.168.1.10 -s DNS:robot-pc  (always included: DNS:localhost, IP:127.0.0.1)
#            Clients verify the router's name: the address in their `connect` endpoint
#            (tls/HOST:7447) must be one of these.
#   -d DAYS  validity (default: 825)
#   ROLE     client roles (default: robot controller operator viewer recorder)
#
# Writes DIR/ca.pem (+ ca.key, keep it offline), DIR/router.{pem,key} and
# DIR/ROLE.{pem,key}. Keys are EC P-256, PKCS#8, mode 0600. Re-running replaces the files.
# These are for tests and first deployments; a site with its own PKI uses its own.
set -euo pipefail

out=certs
days=825
sans=("DNS:localhost" "IP:127.0.0.1")
usage() { sed -n '2,18p' "$0" | sed 's/^# \{0,1\}//'; exit "${1:-0}"; }
while getopts "o:s:d:h" opt; do
    case "$opt" in
        o) out=$OPTARG ;;
        s) sans+=("$OPTARG") ;;
        d) days=$OPTARG ;;
        h) usage 0 ;;
        *) usage 2 ;;
    esac
done
shift $((OPTIND - 1))
roles=("$@")
[ ${#roles[@]} -gt 0 ] || roles=(robot controller operator viewer recorder)
command -v openssl >/dev/null 2>&1 || { echo "gen-certs.sh: openssl not found (deploy/install-system-deps.sh installs it)" >&2; exit 1; }
for r in router "${roles[@]}"; do
    [[ $r =~ ^[A-Za-z0-9][A-Za-z0-9._-]*$ ]] || { echo "gen-certs.sh: bad role name '$r' (letters, digits, . _ -)" >&2; exit 2; }
done

umask 077
mkdir -p "$out"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

newkey() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }

# CA
newkey "$out/ca.key"
openssl req -x509 -new -key "$out/ca.key" -sha256 -days "$days" -subj "/O=rabic-hil/CN=rabic-hil test CA" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -out "$out/ca.pem"

# leaf NAME EKU SAN
leaf() {
    local name=$1 eku=$2 san=$3
    newkey "$out/$name.key"
    openssl req -new -key "$out/$name.key" -subj "/O=rabic-hil/CN=$name" -out "$tmp/$name.csr"
    {
        echo "basicConstraints=critical,CA:FALSE"
        echo "keyUsage=critical,digitalSignature"
        echo "extendedKeyUsage=$eku"
        echo "subjectAltName=$san"
    } >"$tmp/$name.ext"
    openssl x509 -req -in "$tmp/$name.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" -CAcreateserial \
        -CAserial "$tmp/ca.srl" -days "$days" -sha256 -extfile "$tmp/$name.ext" -out "$out/$name.pem" 2>/dev/null
}

router_san=$(IFS=,; echo "${sans[*]}")
leaf router "serverAuth,clientAuth" "$router_san"
for r in "${roles[@]}"; do
    leaf "$r" "clientAuth" "DNS:$r"
done
chmod 0644 "$out"/*.pem
echo "wrote $out: ca.pem router.pem (${router_san}) ${roles[*]/%/.pem}"
