#!/usr/bin/env bash
# Install the Debian packages needed for the hardware-in-the-loop tests:
# avr-gcc + avr-libc (firmware), simavr + libsimavr headers/parts (board emulator).
# Idempotent and non-interactive; prints what it did. Exits non-zero, saying why, when it cannot
# install them (no apt-get, no root and no sudo, apt-get failing): `make test` then fails; `make test
# HIL=off` runs the suite without the HIL tests and does not call this script.
set -euo pipefail
packages=(gcc-avr avr-libc simavr libsimavr-dev libsimavrparts1)
fail() {
    echo "setup_hil: $*; install ${packages[*]} by hand, or run the suite without the HIL tests: make test HIL=off" >&2
    exit 1
}
missing=()
for p in "${packages[@]}"; do
    if dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
        echo "setup_hil: $p already installed"
    else
        missing+=("$p")
    fi
done
if [ ${#missing[@]} -eq 0 ]; then
    echo "setup_hil: nothing to do"
    exit 0
fi
command -v apt-get >/dev/null || fail "apt-get not found (not a Debian or Ubuntu machine?): cannot install ${missing[*]}"
sudo_cmd=()
if [ "$(id -u)" -ne 0 ]; then
    command -v sudo >/dev/null || fail "not root and no sudo: cannot install ${missing[*]}"
    sudo_cmd=(sudo)
fi
echo "setup_hil: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
"${sudo_cmd[@]}" apt-get update -q || fail "apt-get update failed"
"${sudo_cmd[@]}" apt-get install -y -q --no-install-recommends "${missing[@]}" ||
    fail "apt-get install ${missing[*]} failed"
echo "setup_hil: installed ${missing[*]}"
