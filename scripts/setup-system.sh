#!/usr/bin/env bash
# Installs the system toolchains the build needs when they are missing: the Cortex-M0+ cross
# compiler and its C/C++ libraries, and clang-format (`make lint` checks our C++ with it) (Debian
# packages). Installs only as root with apt-get; otherwise says what to install and fails (a
# missing clang-format only warns: everything but `make lint` works without it).
set -euo pipefail
pkgs=(gcc-arm-none-eabi libnewlib-arm-none-eabi libstdc++-arm-none-eabi-newlib)
have() { command -v arm-none-eabi-g++ >/dev/null 2>&1 && \
         echo 'int main(){}' | arm-none-eabi-g++ -x c++ -mcpu=cortex-m0plus -mthumb --specs=nosys.specs -o /dev/null - >/dev/null 2>&1; }
for t in g++ make cmake; do
  command -v "$t" >/dev/null 2>&1 || { echo "flaplab setup: '$t' is missing; install it (Debian: apt-get install -y build-essential cmake)" >&2; exit 1; }
done
if ! command -v clang-format >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "flaplab setup: installing clang-format"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq clang-format >/dev/null
  else
    echo "flaplab setup: clang-format is missing (make lint needs it): sudo apt-get install -y clang-format" >&2
  fi
fi
have && exit 0
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
  echo "flaplab setup: installing ${pkgs[*]}"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${pkgs[@]}" >/dev/null
  have && exit 0
fi
echo "flaplab setup: the Cortex-M0+ toolchain is missing; install: sudo apt-get install -y ${pkgs[*]}" >&2
exit 1
