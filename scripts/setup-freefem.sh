#!/usr/bin/env bash
# FreeFEM host set-up (called by scripts/setup.sh): Debian's FreeFEM when missing, then the
# grainmat FreeFEM plugin (bindings/freefem/grainmat.cpp) built with ff-c++ into
# target/freefem/grainmat.so, linked to target/release/libgrainmat.so with an rpath.
# Idempotent: installs nothing that is there and rebuilds the plugin only when its source, the
# header or the ff-c++ command line changed.
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"

need=()
command -v FreeFem++ >/dev/null 2>&1 || need+=(freefem++)
command -v ff-c++ >/dev/null 2>&1 || need+=(libfreefem++-dev)
command -v g++ >/dev/null 2>&1 || need+=(g++)
if [ ${#need[@]} -gt 0 ]; then
  echo "setup-freefem: apt-get install --no-install-recommends ${need[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi

lib="$repo/target/release"
[ -f "$lib/libgrainmat.so" ] || (cd "$repo" && cargo build --release --lib --quiet)
dest="$repo/target/freefem"
mkdir -p "$dest"
src="$repo/bindings/freefem/grainmat.cpp"
cmd="ff-c++ grainmat.cpp -I$repo/include -L$lib -lgrainmat -Wl,-rpath,$lib"
stamp="$(cat "$src" "$repo/include/grainmat.h" | sha256sum | cut -c1-16) $cmd"
if [ -f "$dest/grainmat.so" ] && [ "$(cat "$dest/stamp" 2>/dev/null)" = "$stamp" ]; then
  echo "setup-freefem: plugin up to date ($dest/grainmat.so)"
  exit 0
fi
echo "setup-freefem: building the FreeFEM plugin in $dest"
cp "$src" "$dest/grainmat.cpp"
( cd "$dest" && $cmd >build.log 2>&1 ) || { tail -30 "$dest/build.log" >&2; echo "setup-freefem: plugin build failed" >&2; exit 1; }
rm -f "$dest/grainmat.o"
echo "$stamp" > "$dest/stamp"
# smoke test: the plugin loads and reports the library's ABI version
export FF_LOADPATH="$dest;/usr/lib/freefem++;/usr/lib/x86_64-linux-gnu/freefem++"
printf 'load "grainmat"\nif (gmAbiVersion() != gmHeaderAbiVersion()) exit(1);\ncout << "grainmat plugin ok, ABI " << gmAbiVersion() << endl;\n' > "$dest/smoke.edp"
smoke="$(cd "$dest" && FreeFem++ -nw -ns -v 0 smoke.edp 2>&1)" || true
echo "$smoke" | tail -1
if ! grep -q "grainmat plugin ok" <<<"$smoke"; then
  # e.g. a libgrainmat.so older than the header the plugin was built against
  rm -f "$dest/stamp"
  echo "setup-freefem: the plugin does not load with $lib/libgrainmat.so (smoke test above)" >&2
  exit 1
fi
