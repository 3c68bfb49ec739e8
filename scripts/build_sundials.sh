#!/usr/bin/env bash
# Builds SUNDIALS CVODE, CVODES and ARKODE optimized (-O3) from Debian's own source package and installs
# it into a project-local prefix, with its CMake package config.
#
#   bash scripts/build_sundials.sh [PREFIX]      (default PREFIX: <repo>/.deps/sundials-opt)
#
# Why: Debian 12's libsundials 6.4.1 is built without optimization (its debian/rules
# passes -DCMAKE_C_FLAGS=-fcommon, which replaces CMake's -O2), so every CVODE and
# N_Vector call in atc runs -O0 code.
#
# What is built: CVODE, CVODES (forward sensitivities) and ARKODE (one-step methods) + the serial N_Vector + dense SUNMatrix + dense SUNLinearSolver
# (CVODE also always builds the other generic SUNMatrix/SUNLinearSolver/SUNNonlinearSolver
# modules it bundles), double precision, 64-bit index (as Debian's sundials_config.h),
# STATIC libraries with -fPIC: nothing to find at run time, no rpath, and no way for
# the loader to silently pick Debian's unoptimized libsundials_cvode.so.6 instead.
# Flags: CMAKE_BUILD_TYPE=Release (-O3 -DNDEBUG), no -march=native (portable).
#
# Use from CMake:   -DSUNDIALS_DIR=PREFIX/lib/cmake/sundials   (or CMAKE_PREFIX_PATH=PREFIX)
# then find_package(SUNDIALS 6 CONFIG COMPONENTS cvode nvecserial sunmatrixdense sunlinsoldense)
# gives SUNDIALS::cvode, SUNDIALS::nvecserial, SUNDIALS::sunmatrixdense, SUNDIALS::sunlinsoldense.
#
# Idempotent and quiet: if PREFIX holds a complete install with the same flags (the stamp
# file PREFIX/share/atc-sundials-opt.stamp, written last) it exits 0 at once. Otherwise it
# prints one line at the end (where, how long). Needs root (or sudo) only to add a deb-src
# entry / apt-get update / install dpkg-dev when these are missing.
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
prefix="${1:-$repo/.deps/sundials-opt}"
mkdir -p "$prefix"
prefix="$(cd "$prefix" && pwd)"
stamp="$prefix/share/atc-sundials-opt.stamp"

# Configuration. Changing any of this changes the stamp and forces a rebuild.
cmake_args=(
  -DCMAKE_BUILD_TYPE=Release
  -DCMAKE_C_FLAGS_RELEASE="-O3 -DNDEBUG"
  -DCMAKE_POSITION_INDEPENDENT_CODE=ON
  -DBUILD_SHARED_LIBS=OFF -DBUILD_STATIC_LIBS=ON
  -DSUNDIALS_PRECISION=double -DSUNDIALS_INDEX_SIZE=64
  -DBUILD_CVODE=ON -DBUILD_ARKODE=ON -DBUILD_CVODES=ON -DBUILD_IDA=OFF
  -DBUILD_IDAS=OFF -DBUILD_KINSOL=OFF
  -DBUILD_FORTRAN_MODULE_INTERFACE=OFF
  -DEXAMPLES_ENABLE_C=OFF -DEXAMPLES_ENABLE_CXX=OFF -DEXAMPLES_INSTALL=OFF
  -DBUILD_BENCHMARKS=OFF -DSUNDIALS_TEST_UNITTESTS=OFF
  -DENABLE_MPI=OFF -DENABLE_OPENMP=OFF -DENABLE_PTHREAD=OFF -DENABLE_LAPACK=OFF
  -DENABLE_KLU=OFF -DENABLE_HYPRE=OFF -DENABLE_PETSC=OFF -DENABLE_SUPERLUMT=OFF
  -DENABLE_SUPERLUDIST=OFF -DENABLE_CUDA=OFF -DENABLE_HIP=OFF -DENABLE_SYCL=OFF
  -DENABLE_RAJA=OFF -DENABLE_TRILINOS=OFF -DENABLE_MAGMA=OFF -DENABLE_GINKGO=OFF
  -DENABLE_KOKKOS=OFF -DENABLE_XBRAID=OFF -DENABLE_ONEMKL=OFF
  -DSUNDIALS_BUILD_WITH_MONITORING=OFF -DSUNDIALS_BUILD_WITH_PROFILING=OFF
  -DCMAKE_INSTALL_LIBDIR=lib
)
flags_line="flags=${cmake_args[*]}"

complete() {
  [ -f "$stamp" ] && grep -qxF -- "$flags_line" "$stamp" \
    && [ -f "$prefix/lib/cmake/sundials/SUNDIALSConfig.cmake" ] \
    && [ -f "$prefix/lib/libsundials_cvode.a" ] && [ -f "$prefix/lib/libsundials_cvodes.a" ] \
    && [ -f "$prefix/lib/libsundials_arkode.a" ]
}
complete && exit 0

t0=$(date +%s)
# one build at a time per prefix (e.g. two configures at once); re-check after waiting
if command -v flock >/dev/null 2>&1; then
  exec 9>"$prefix/.build.lock"
  flock 9
  complete && exit 0
fi
sudo=""
if [ "$(id -u)" -ne 0 ]; then sudo="sudo"; fi
export DEBIAN_FRONTEND=noninteractive

work="$(mktemp -d "${TMPDIR:-/tmp}/atc-sundials.XXXXXX")"
chmod 755 "$work"   # so that apt's _apt user can write the download (no root warning)
log="$work/build.log"
cleanup() { rm -rf "$work"; }
fail() {
  echo "build_sundials.sh: $*; last lines of the log:" >&2
  tail -n 40 "$log" >&2 || true
  exit 1
}
trap cleanup EXIT

# dpkg-dev provides dpkg-source, which apt-get source needs to unpack.
if ! dpkg-query -W -f='${Status}' dpkg-dev 2>/dev/null | grep -q 'install ok installed'; then
  { $sudo apt-get update -qq && $sudo apt-get install -y -qq --no-install-recommends dpkg-dev; } \
    >>"$log" 2>&1 || fail "could not install dpkg-dev"
fi

# The Debian version matching the installed headers (libsundials-dev), if any.
want="$(dpkg-query -W -f='${source:Version}' libsundials-dev 2>/dev/null || true)"

fetch() {
  (cd "$work" && { { [ -n "$want" ] && apt-get source -qq "sundials=$want"; } \
                   || apt-get source -qq sundials; }) >>"$log" 2>&1
}

has_deb_src() {
  # a deb-src line in one-line format, or a deb822 stanza whose Types include deb-src
  grep -qsE '^[[:space:]]*deb-src[[:space:]]' /etc/apt/sources.list /etc/apt/sources.list.d/*.list \
    || grep -qsiE '^[[:space:]]*Types:.*deb-src' /etc/apt/sources.list.d/*.sources
}

add_deb_src() {
  local codename uri=""
  # shellcheck disable=SC1091
  codename="$(. /etc/os-release 2>/dev/null && echo "${VERSION_CODENAME:-}")"
  codename="${codename:-bookworm}"
  # reuse the mirror the machine already uses for Debian's main archive
  uri="$(grep -hsE '^[[:space:]]*deb[[:space:]]' /etc/apt/sources.list /etc/apt/sources.list.d/*.list \
           | grep -vE 'security' | grep -E "[[:space:]]${codename}[[:space:]]" \
           | sed -E 's/^[[:space:]]*deb[[:space:]]+(\[[^]]*\][[:space:]]+)?([^[:space:]]+).*/\2/' \
           | head -n1 || true)"
  if [ -z "$uri" ]; then
    uri="$(grep -hsiE '^[[:space:]]*URIs:' /etc/apt/sources.list.d/*.sources \
             | grep -viE 'security|nodesource|google' | head -n1 \
             | sed -E 's/^[[:space:]]*URIs:[[:space:]]*([^[:space:]]+).*/\1/' || true)"
  fi
  uri="${uri:-http://deb.debian.org/debian}"
  $sudo tee /etc/apt/sources.list.d/atc-deb-src.sources >/dev/null <<EOF
# Added by atc scripts/build_sundials.sh: Debian source packages (apt-get source sundials).
Types: deb-src
URIs: $uri
Suites: $codename $codename-updates
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
EOF
}

if ! fetch; then
  if [ ! -f /etc/apt/sources.list.d/atc-deb-src.sources ] && ! has_deb_src; then
    add_deb_src || fail "could not add a deb-src entry"
  fi
  # apt-get update returns 0 even when an unrelated third-party source is unreachable
  $sudo apt-get update -qq >>"$log" 2>&1 || true
  fetch || fail "apt-get source sundials failed"
fi

src="$(find "$work" -mindepth 1 -maxdepth 1 -type d -name 'sundials-*' | head -n1)"
[ -n "$src" ] || fail "no unpacked source tree"
dsc=("$work"/sundials_*.dsc)
version="$(basename "${dsc[0]}" .dsc)"
version="${version#sundials_}"

cmake -S "$src" -B "$work/build" "${cmake_args[@]}" -DCMAKE_INSTALL_PREFIX="$prefix" \
  >>"$log" 2>&1 || fail "cmake configure failed"
cmake --build "$work/build" -j"$(nproc 2>/dev/null || echo 2)" >>"$log" 2>&1 \
  || fail "build failed"
rm -f "$stamp"
cmake --install "$work/build" >>"$log" 2>&1 || fail "install failed"

# sanity: the installed configuration matches Debian's API (double, 64-bit index)
cfg="$prefix/include/sundials/sundials_config.h"
grep -q '#define SUNDIALS_DOUBLE_PRECISION 1' "$cfg" || fail "not double precision"
grep -q '#define SUNDIALS_INDEX_TYPE int64_t' "$cfg" || fail "index type is not int64_t"
[ -f "$prefix/lib/cmake/sundials/SUNDIALSConfig.cmake" ] || fail "no CMake package config"

mkdir -p "$(dirname "$stamp")"
{
  echo "version=$version"
  echo "built=$(date -u +%Y-%m-%dT%H:%M:%SZ) by scripts/build_sundials.sh"
  echo "compiler=$(cc --version | head -n1)"
  echo "$flags_line"
} >"$stamp.tmp"
mv "$stamp.tmp" "$stamp"

echo "build_sundials.sh: SUNDIALS $version (CVODE, CVODES, ARKODE, -O3, static+PIC) installed in $prefix in $(( $(date +%s) - t0 )) s"
