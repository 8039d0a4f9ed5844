#!/usr/bin/env bash
# CalculiX ccx 2.20 able to load grainmat at run time (see docs/host-calculix.md).
#
# Debian's calculix-ccx binary is built without -DCALCULIX_EXTERNAL_BEHAVIOURS_SUPPORT, so a
# material named @ABAQUS_<LIB> is accepted but never called. This script rebuilds ccx 2.20 from
# Debian's own source package (apt-get source calculix-ccx, with Debian's patches and build
# flags) plus that one define, unmodified otherwise, and caches the binary OUTSIDE the clone:
#   ${GRAINMAT_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/grainmat}/ccx-2.20/bin/ccx
# keyed by a stamp of version + flags, so every clone on this machine reuses it. Idempotent: when
# the cached binary is there (and its shared libraries resolve) it only prints where it is.
#   bash scripts/setup-calculix.sh            # build once, then reuse
#   bash scripts/setup-calculix.sh --force    # rebuild
set -euo pipefail

VERSION=2.20
# Change the stamp whenever the build recipe below changes: cached binaries with another stamp
# are rebuilt.
STAMP="calculix-ccx ${VERSION} debian-source +CALCULIX_EXTERNAL_BEHAVIOURS_SUPPORT recipe-1"
cache="${GRAINMAT_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/grainmat}/ccx-${VERSION}"
ccx="$cache/bin/ccx"
runtime_pkgs=(libspooles2.2 libarpack2 liblapack3 libblas3 libgfortran5 libgomp1)
build_pkgs=(gfortran libarpack2-dev libspooles-dev liblapack-dev dpkg-dev make bzip2 xz-utils binutils)

# Other set-up scripts may run apt at the same time: wait for its locks.
apt_get() {
  local i
  for i in $(seq 1 60); do
    DEBIAN_FRONTEND=noninteractive apt-get -o DPkg::Lock::Timeout=600 "$@" && return 0
    echo "setup-calculix: apt-get $1 failed (lock held?), retrying in 10 s" >&2
    sleep 10
  done
  return 1
}
apt_install() {
  local missing=() p
  for p in "$@"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  echo "setup-calculix: apt-get install ${missing[*]}"
  apt_get update -qq
  apt_get install -y -qq "${missing[@]}" >/dev/null
}

if [ "${1:-}" != "--force" ] && [ -x "$ccx" ] && [ "$(cat "$cache/stamp" 2>/dev/null)" = "$STAMP" ]; then
  if ldd "$ccx" | grep -q "not found"; then
    # Same cache, other machine image: only the run-time libraries are missing.
    apt_install "${runtime_pkgs[@]}"
  fi
  echo "setup-calculix: ccx ${VERSION} (external UMAT support) at $ccx"
  exit 0
fi

t0=$(date +%s)
export DEBIAN_FRONTEND=noninteractive
# Debian's source package needs a deb-src line: mirror the machine's deb entries.
if ! apt-cache showsrc calculix-ccx 2>/dev/null | grep -q "^Version: ${VERSION}"; then
  rm -f /etc/apt/sources.list.d/grainmat-deb-src.*
  list=/etc/apt/sources.list.d/grainmat-deb-src
  if [ -f /etc/apt/sources.list.d/debian.sources ]; then
    sed -e 's/^Types:.*/Types: deb-src/' /etc/apt/sources.list.d/debian.sources >"$list.sources"
  elif [ -f /etc/apt/sources.list ]; then
    grep '^deb ' /etc/apt/sources.list | sed -e 's/^deb /deb-src /' >"$list.list"
  else
    echo "setup-calculix: no apt source list to derive a deb-src line from" >&2
    exit 1
  fi
  echo "setup-calculix: added deb-src entries ($list.*)"
fi
apt_get update -qq
apt_install "${build_pkgs[@]}" "${runtime_pkgs[@]}"

work="$cache/build"
rm -rf "$work"
mkdir -p "$work"
(cd "$work" && apt-get source -qq "calculix-ccx=${VERSION}-1" >/dev/null 2>&1 \
  || apt-get source -qq calculix-ccx >/dev/null)
src=$(find "$work" -maxdepth 3 -type d -path "*/ccx_${VERSION}/src" | head -n 1)
[ -n "$src" ] || { echo "setup-calculix: no ccx_${VERSION}/src in the source package" >&2; exit 1; }

# Debian's flags (debian/rules: UPSTREAM_CFLAGS + dpkg-buildflags with hardening=+all) plus the
# one define. -g is dropped (it changes no generated code, only build time and size).
eval "$(DEB_BUILD_MAINT_OPTIONS=hardening=+all dpkg-buildflags --export=sh)"
strip_g() { sed -e 's/\(^\| \)-g\( \|$\)/ /g' -e 's/-ffile-prefix-map=[^ ]*//g' <<<"$1"; }
CFLAGS=$(strip_g "$CFLAGS")
FFLAGS=$(strip_g "$FFLAGS")
upstream_cflags='-Wall -I/usr/include/spooles -DARCH="Linux" -DSPOOLES -DARPACK -DMATRIXSTORAGE -DUSE_MT=1'
jobs=$(nproc 2>/dev/null || echo 2)
echo "setup-calculix: building ccx ${VERSION} with -DCALCULIX_EXTERNAL_BEHAVIOURS_SUPPORT ($jobs jobs; a few minutes)"
nice -n 10 make -s -C "$src" -j"$jobs" "ccx_${VERSION}" \
  CFLAGS="$upstream_cflags -DCALCULIX_EXTERNAL_BEHAVIOURS_SUPPORT $CFLAGS $CPPFLAGS $LDFLAGS" \
  FFLAGS="-fallow-argument-mismatch $FFLAGS" \
  LDFLAGS="$LDFLAGS" >"$work/build.log" 2>&1 \
  || { tail -n 30 "$work/build.log" >&2; echo "setup-calculix: build failed (log: $work/build.log)" >&2; exit 1; }

# The loader really is in: the binary references dlopen (Debian's does not).
nm -D "$src/ccx_${VERSION}" | grep -q " U dlopen" \
  || { echo "setup-calculix: the built ccx does not reference dlopen" >&2; exit 1; }
mkdir -p "$cache/bin"
install -m 755 "$src/ccx_${VERSION}" "$ccx.tmp"
mv -f "$ccx.tmp" "$ccx"
echo "$STAMP" >"$cache/stamp"
rm -rf "$work"
echo "setup-calculix: ccx ${VERSION} built in $(($(date +%s) - t0)) s: $ccx"
