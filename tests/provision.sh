#!/usr/bin/env bash
# The outside the tests check against, from Debian's packages: run by `make test` before pytest.
# As root (CI, a lab machine) it installs what is missing; as anyone else it prints the one command
# that would, and the tests that need a missing tool skip, naming it.
#
# Each line: a command the tests run, and the Debian package that brings it.
set -uo pipefail
NEEDED="
chromium chromium
mcs mono-mcs
mono mono-runtime
systemd-analyze systemd
systemd-notify systemd
systemd-socket-activate systemd
openssl openssl
unshare util-linux
setpriv util-linux
cc gcc
make make
x86_64-w64-mingw32-gcc gcc-mingw-w64-x86-64
wine wine
wineboot wine
wineserver wine
/usr/lib/wine/wine64 wine64
"
missing=()
while read -r cmd pkg; do
    [ -z "$cmd" ] && continue
    command -v "$cmd" >/dev/null 2>&1 || missing+=("$pkg")
done <<< "$NEEDED"
[ ${#missing[@]} -eq 0 ] && exit 0
pkgs=$(printf '%s\n' "${missing[@]}" | sort -u | tr '\n' ' ')
if [ "$(id -u)" -ne 0 ]; then
    echo "tests/provision.sh: the outside tests need Debian packages that are not installed; as root run:"
    echo "    apt-get update && apt-get install -y --no-install-recommends $pkgs"
    echo "(the tests that need them skip until then, each naming what it needs)"
    exit 0
fi
echo "tests/provision.sh: installing the outside tests' tools: $pkgs"
export DEBIAN_FRONTEND=noninteractive
if ! { apt-get update -q >/dev/null && apt-get install -y -q --no-install-recommends $pkgs >/dev/null; }; then
    echo "tests/provision.sh: apt-get could not install: $pkgs" >&2
    # CI must not pass with the outside checks silently skipped
    [ "${CI:-}" = "true" ] && exit 1
fi
exit 0
