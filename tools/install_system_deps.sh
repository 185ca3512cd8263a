#!/usr/bin/env bash
# System packages the test suite needs beyond the venv: the Arduino toolchain that builds the
# brake firmware (arduino-builder, Debian's Arduino AVR core, avr-gcc) and simavr to run it
# (tests/test_firmware.py). Installs only what is missing, and only as root with apt-get;
# otherwise it says what to install and exits 0 (the firmware tests then skip with a reason).
set -euo pipefail

packages=(arduino-builder arduino-core-avr arduino-ctags gcc-avr avr-libc binutils-avr
          simavr libsimavr-dev gcc)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi
if [ "$(id -u)" -ne 0 ] || ! command -v apt-get >/dev/null; then
  echo "install_system_deps: missing ${missing[*]}; as root: apt-get install ${missing[*]}" \
       "(the firmware tests skip without them)" >&2
  exit 0
fi
echo "install_system_deps: apt-get install ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends "${missing[@]}"
