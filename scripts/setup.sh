#!/usr/bin/env bash
# Installs the Debian 12 packages atc needs to build, test, benchmark and draw its figures
# (ATC_SETUP_FUZZ=1: also clang, for scripts/fuzz.sh).
# Idempotent: when everything is present it prints nothing and touches nothing.
set -euo pipefail

packages=(
  build-essential cmake pkg-config
  libsundials-dev libeigen3-dev libboost-program-options-dev
  libhdf5-dev hdf5-tools nlohmann-json3-dev libgtest-dev librandom123-dev libopenmpi-dev openmpi-bin libbenchmark-dev
  python3-h5py python3-numpy python3-scipy python3-matplotlib python3-jsonschema python3-pytest
  libnlopt-cxx-dev pybind11-dev python3-dev   # atc tune (NLopt), the Python module (pybind11)
  slurm-wlm munge   # tests/slurm: a single-node Slurm runs scripts/slurm/ (the test starts its own daemons)
)

# scripts/fuzz.sh also needs clang and its libFuzzer runtime.
[ "${ATC_SETUP_FUZZ:-0}" = 1 ] && packages+=(clang libclang-rt-14-dev)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed'; then
    missing+=("$p")
  fi
done
[ ${#missing[@]} -eq 0 ] && exit 0

echo "setup: installing ${missing[*]}" >&2
sudo=""
[ "$(id -u)" -ne 0 ] && sudo="sudo"
export DEBIAN_FRONTEND=noninteractive
$sudo apt-get update -qq
$sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
