#!/usr/bin/env bash
# Install the Debian packages needed for the hardware-in-the-loop tests:
# avr-gcc + avr-libc (firmware), simavr + libsimavr headers/parts (board emulator).
# Idempotent and non-interactive; prints what it did.
set -euo pipefail
packages=(gcc-avr avr-libc simavr libsimavr-dev libsimavrparts1)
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
sudo_cmd=()
if [ "$(id -u)" -ne 0 ]; then
    sudo_cmd=(sudo)
fi
echo "setup_hil: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
"${sudo_cmd[@]}" apt-get update -q
"${sudo_cmd[@]}" apt-get install -y -q --no-install-recommends "${missing[@]}"
echo "setup_hil: installed ${missing[*]}"
