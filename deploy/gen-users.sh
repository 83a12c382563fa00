#!/usr/bin/env bash
# Users and passwords of a rabic-hil site: one random password per role.
#
#   deploy/gen-users.sh [-o DIR] [ROLE...]
#
#   -o DIR   output directory (default: ./site); created with mode 0700
#   ROLE     roles (default: robot controller operator viewer recorder); each needs a
#            client configuration deploy/zenoh/ROLE.json5
#
# Writes DIR/users.txt, the router's dictionary (`user:password` lines, for
# transport/auth/usrpwd/dictionary_file), and DIR/zenoh/ROLE.json5: deploy/zenoh/ROLE.json5
# with that role's password filled in. Every file holds a secret (mode 0600): install each
# on the host that runs the role, readable by the service user only (deploy/README.md).
# Re-running makes new passwords: install users.txt and the client files together.
set -euo pipefail

here=$(cd "$(dirname "$0")" && pwd)
out=site
usage() { sed -n '2,14p' "$0" | sed 's/^# \{0,1\}//'; exit "${1:-0}"; }
while getopts "o:h" opt; do
    case "$opt" in
        o) out=$OPTARG ;;
        h) usage 0 ;;
        *) usage 2 ;;
    esac
done
shift $((OPTIND - 1))
roles=("$@")
[ ${#roles[@]} -gt 0 ] || roles=(robot controller operator viewer recorder)
command -v openssl >/dev/null 2>&1 || { echo "gen-users.sh: openssl not found (deploy/install-system-deps.sh installs it)" >&2; exit 1; }

umask 077
mkdir -p "$out/zenoh"
users="$out/users.txt"
: >"$users.tmp"
trap 'rm -f "$users.tmp"' EXIT
for r in "${roles[@]}"; do
    template="$here/zenoh/$r.json5"
    [ -f "$template" ] || { echo "gen-users.sh: no client configuration $template for role '$r'" >&2; exit 2; }
    pw=$(openssl rand -base64 32 | tr -dc 'A-Za-z0-9' | head -c 24)
    [ ${#pw} -eq 24 ] || { echo "gen-users.sh: could not make a password" >&2; exit 1; }
    echo "$r:$pw" >>"$users.tmp"
    sed "s|password: \"change-me\"|password: \"$pw\"|" "$template" >"$out/zenoh/$r.json5"
    grep -q "password: \"$pw\"" "$out/zenoh/$r.json5" || {
        echo "gen-users.sh: $template has no 'password: \"change-me\"' placeholder" >&2
        exit 2
    }
done
mv "$users.tmp" "$users"
echo "wrote $users and $out/zenoh/{$(IFS=,; echo "${roles[*]}")}.json5"
