#!/usr/bin/env bash
# Cross build for aarch64 boards, and a check of it under qemu user emulation.
#
#   launch/cross/aarch64.sh [all]   install, build and check (the default)
#   launch/cross/aarch64.sh install the Debian packages and the Rust target (needs root)
#   launch/cross/aarch64.sh build   every binary of the workspace, release, aarch64
#   launch/cross/aarch64.sh check   run the aarch64 build under qemu-aarch64 against the
#                                   native one: `dimu simulate` and a lockstep `dimu run`
#                                   must give the same estimate fingerprint
#   launch/cross/aarch64.sh sizes   sizes of the release executables, both architectures
#
# Written for Debian 12 (bookworm) on x86_64, run as root (CI is); every step is
# idempotent. The linker, the C compiler and the runner are set here through environment
# variables, not a .cargo/config.toml, so native builds are unaffected.
#
# Environment: CARGO_TARGET_DIR as for cargo (default: target/ in the workspace);
# DIMU_CROSS_SIM_SECONDS (default: the scenario's 50 s), DIMU_CROSS_RUN_SECONDS (default
# 5): scenario seconds of the check's simulate and pipeline run.
set -euo pipefail

readonly TARGET=aarch64-unknown-linux-gnu
readonly SYSROOT=/usr/aarch64-linux-gnu
# gcc-aarch64-linux-gnu: the linker (and C compiler for any build script using cc);
# libc6-dev-arm64-cross: the target's libc, crt files and headers (the sysroot);
# qemu-user: qemu-aarch64, which runs the aarch64 binaries in the check.
# python3 (when there is none on PATH): the check reads the runs' JSON with it.
# No libclang-dev: iceoryx2 0.10 runs bindgen only for QNX (nto), on Linux it binds
# through libc, so no build script of this workspace calls clang (BINDGEN_EXTRA_CLANG_ARGS
# is set below all the same, for when one does).
PACKAGES=(gcc-aarch64-linux-gnu libc6-dev-arm64-cross qemu-user)
command -v python3 >/dev/null 2>&1 || PACKAGES+=(python3)
readonly PACKAGES

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
readonly ROOT
cd "$ROOT"
export CARGO_TERM_COLOR="${CARGO_TERM_COLOR:-never}"
TARGET_DIR="${CARGO_TARGET_DIR:-$ROOT/target}"
readonly TARGET_DIR

die() {
  echo "aarch64.sh: error: $*" >&2
  exit 1
}

say() {
  echo "== aarch64.sh: $*"
}

# The cross toolchain for cargo and for build scripts (cc crate, bindgen), and qemu as
# cargo's runner (for `cargo run`/`cargo test --target`).
cross_env() {
  export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
  export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="qemu-aarch64 -L $SYSROOT"
  export CC_aarch64_unknown_linux_gnu=aarch64-linux-gnu-gcc
  export CXX_aarch64_unknown_linux_gnu=aarch64-linux-gnu-g++
  export AR_aarch64_unknown_linux_gnu=aarch64-linux-gnu-ar
  export BINDGEN_EXTRA_CLANG_ARGS_aarch64_unknown_linux_gnu="--sysroot=$SYSROOT"
}

missing_packages() {
  local p
  for p in "${PACKAGES[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
      echo "$p"
    fi
  done
}

install() {
  command -v dpkg-query >/dev/null 2>&1 ||
    die "dpkg-query not found: this script installs Debian packages (Debian 12 expected)"
  local missing
  mapfile -t missing < <(missing_packages)
  if ((${#missing[@]} > 0)); then
    say "installing ${missing[*]}"
    if [[ $(id -u) -ne 0 ]]; then
      die "packages missing: ${missing[*]}; run as root (or: apt-get install ${missing[*]})"
    fi
    command -v apt-get >/dev/null 2>&1 || die "apt-get not found, needed for: ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq || die "apt-get update failed"
    apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null ||
      die "apt-get install ${missing[*]} failed"
  else
    say "packages present: ${PACKAGES[*]}"
  fi
  command -v rustup >/dev/null 2>&1 ||
    die "rustup not found: it adds the Rust standard library for $TARGET"
  if rustup target list --installed | grep -qx "$TARGET"; then
    say "Rust target $TARGET present"
  else
    say "adding Rust target $TARGET"
    rustup target add "$TARGET" || die "rustup target add $TARGET failed"
  fi
}

require_toolchain() {
  local missing=()
  command -v aarch64-linux-gnu-gcc >/dev/null 2>&1 || missing+=("aarch64-linux-gnu-gcc (gcc-aarch64-linux-gnu)")
  [[ -e $SYSROOT/lib/libc.so.6 ]] || missing+=("$SYSROOT/lib/libc.so.6 (libc6-dev-arm64-cross)")
  command -v rustup >/dev/null 2>&1 && ! rustup target list --installed | grep -qx "$TARGET" &&
    missing+=("the Rust target $TARGET (rustup target add $TARGET)")
  ((${#missing[@]} == 0)) || die "missing: ${missing[*]}; run: $0 install"
}

build() {
  require_toolchain
  cross_env
  say "building the workspace's binaries for $TARGET (release)"
  cargo build --workspace --release --bins --target "$TARGET" ||
    die "cargo build for $TARGET failed (see above)"
  local bin
  for bin in "$TARGET_DIR/$TARGET/release/dimu" "$TARGET_DIR/$TARGET/release/dimu-"*; do
    if [[ -f $bin && -x $bin ]]; then
      file_kind "$bin"
    fi
  done
}

file_kind() {
  # An ELF's machine field: 0xb7 is aarch64 (as `file` would say, without needing it).
  local machine
  machine=$(od -An -tx1 -j18 -N2 "$1" | tr -d ' \n')
  if [[ $machine != b700 ]]; then
    die "$1 is not an aarch64 ELF (e_machine bytes $machine)"
  fi
  printf '   %-18s %10d bytes, aarch64\n' "$(basename "$1")" "$(stat -c %s "$1")"
}

readonly QEMU=(qemu-aarch64 -L "$SYSROOT")
CHECK_DIR="$TARGET_DIR/aarch64-check"
readonly CHECK_DIR

# Under qemu the simulate takes about 25 times the native time (the default's 50 s of
# scenario: 0.3 s native, 8 to 11 s here); the full default unless told otherwise.
SIM_SECONDS="${DIMU_CROSS_SIM_SECONDS:-}"
# A lockstep pipeline run at half real time: six processes under qemu on two shared cores
# keep up with 1 kHz at real time with a margin (about one core busy), half gives more.
RUN_SECONDS="${DIMU_CROSS_RUN_SECONDS:-5}"
RUN_SETTINGS=(--set pipeline.lockstep=true --set pipeline.time_scale=0.5 --set "run.duration_s=$RUN_SECONDS")

# The value of the line "Estimate fingerprint: <hex>." in a simulate's output.
sim_fingerprint() {
  sed -n 's/^Estimate fingerprint: \([0-9a-f]\{16\}\)\.$/\1/p' "$1"
}

# One field of a run's summary.json, as Python prints it.
summary_field() {
  python3 -c '
import json, sys
value = json.load(open(sys.argv[1]))
for key in sys.argv[2].split("."):
    value = value[key]
print(value)' "$1" "$2"
}

# `dimu simulate` natively and under qemu: same fingerprint, or a difference explained
# value by value and within the tolerance of compare_estimates.py.
check_simulate() {
  local native=$1 cross=$2 settings=() started
  [[ -n $SIM_SECONDS ]] && settings=(--set "run.duration_s=$SIM_SECONDS")
  local dir="$CHECK_DIR/simulate"
  mkdir -p "$dir"
  say "simulate, native x86_64 ${settings[*]:-(embedded default scenario)}"
  "$native" simulate "${settings[@]}" --out "$dir/x86_64" >"$dir/x86_64.txt" 2>&1 ||
    { cat "$dir/x86_64.txt" >&2; die "native dimu simulate failed"; }
  started=$SECONDS
  say "simulate, aarch64 under qemu-aarch64"
  "${QEMU[@]}" "$cross" simulate "${settings[@]}" --out "$dir/aarch64" >"$dir/aarch64.txt" 2>&1 ||
    { cat "$dir/aarch64.txt" >&2; die "aarch64 dimu simulate under qemu failed (output above)"; }
  echo "   under qemu: $((SECONDS - started)) s wall; $(grep -o 'Run took [0-9.]* s' "$dir/aarch64.txt") (native: $(grep -o 'Run took [0-9.]* s' "$dir/x86_64.txt"))"
  local fa fb
  fa=$(sim_fingerprint "$dir/x86_64.txt")
  fb=$(sim_fingerprint "$dir/aarch64.txt")
  [[ -n $fa ]] || die "no 'Estimate fingerprint:' line in $dir/x86_64.txt"
  [[ -n $fb ]] || die "no 'Estimate fingerprint:' line in $dir/aarch64.txt"
  echo "   estimate fingerprint: x86_64 $fa, aarch64 $fb"
  if [[ $fa == "$fb" ]]; then
    echo "   identical: every estimate of every sample is bit for bit the same"
    if command -v python3 >/dev/null 2>&1; then
      echo -n "   estimates.csv: "
      python3 launch/cross/compare_estimates.py "$dir/x86_64/estimates.csv" "$dir/aarch64/estimates.csv" ||
        die "same fingerprint, yet the two estimates.csv differ (table above)"
    fi
    return
  fi
  echo "   the fingerprints DIFFER: some estimate's bits differ; value by value:"
  command -v python3 >/dev/null 2>&1 ||
    die "python3 is needed to compare the two estimates.csv files (apt-get install python3)"
  if python3 launch/cross/compare_estimates.py "$dir/x86_64/estimates.csv" "$dir/aarch64/estimates.csv" | sed 's/^/   /'; then
    echo "   the aarch64 estimates differ from the native ones by rounding only (within the tolerance above); passed"
  else
    die "the aarch64 estimates differ from the native ones beyond the tolerance (table above)"
  fi
}

# One lockstep pipeline run into $1 ($2 names it) of the launcher command "${@:3}"; up to
# three tries when a run is spoilt by this shared machine (a sample dropped or late, after
# which the estimates cannot be compared), as the pipeline tests do.
lockstep_run() {
  local out=$1 label=$2
  shift 2
  local attempt
  for attempt in 1 2 3; do
    rm -rf "$out"
    if ! "$@" run "${RUN_SETTINGS[@]}" --out "$out" >"$out.txt" 2>&1; then
      tail -n 25 "$out.txt" >&2
      [[ -d $out/logs ]] && tail -n 5 "$out"/logs/*.log >&2
      die "$label dimu run failed (its output above; the processes' logs in $out/logs)"
    fi
    [[ -f $out/summary.json ]] || die "$label dimu run wrote no $out/summary.json"
    if [[ $(summary_field "$out/summary.json" any_sample_dropped) == False ]]; then
      return
    fi
    echo "   $label run $attempt: a sample was dropped or late ($(summary_field "$out/summary.json" late_motor_commands) late motor commands); again"
  done
  die "$label dimu run: three runs in a row dropped a sample (see $out.txt)"
}

check_run() {
  local native=$1 cross=$2 started
  local dir="$CHECK_DIR/run"
  mkdir -p "$dir"
  say "dimu run, native x86_64, ${RUN_SETTINGS[*]}"
  lockstep_run "$dir/x86_64" "native" "$native"
  say "dimu run, aarch64 under qemu-aarch64, its processes through DIMU_PROCESS_RUNNER=\"${QEMU[*]}\""
  started=$SECONDS
  DIMU_PROCESS_RUNNER="${QEMU[*]}" lockstep_run "$dir/aarch64" "aarch64" "${QEMU[@]}" "$cross"
  echo "   under qemu: $((SECONDS - started)) s wall for $RUN_SECONDS s of scenario at half real time"
  local arch field fa fb
  for arch in x86_64 aarch64; do
    local summary="$dir/$arch/summary.json"
    [[ $(summary_field "$summary" ending) == completed ]] ||
      die "$arch run did not complete: ending $(summary_field "$summary" ending) (see $dir/$arch.txt)"
    [[ $(summary_field "$summary" identical_to_offline) == True ]] ||
      die "$arch run: the pipeline's estimates differ from its own offline run (see $dir/$arch.txt)"
    echo "   $arch: completed, $(summary_field "$summary" recorder.estimates) estimates, fingerprint $(summary_field "$summary" recorder.estimate_fingerprint_hex) (= its offline run), $(summary_field "$summary" filter_deadline_misses) filter deadline misses"
  done
  for field in recorder.estimate_fingerprint_hex recorder.estimates; do
    fa=$(summary_field "$dir/x86_64/summary.json" "$field")
    fb=$(summary_field "$dir/aarch64/summary.json" "$field")
    [[ $fa == "$fb" ]] || die "the pipeline's $field differs: x86_64 $fa, aarch64 $fb"
  done
  echo "   identical: the aarch64 pipeline's estimates are bit for bit the native one's"
}

check() {
  require_toolchain
  command -v qemu-aarch64 >/dev/null 2>&1 || die "qemu-aarch64 not found (qemu-user); run: $0 install"
  command -v python3 >/dev/null 2>&1 || die "python3 not found: the check reads the runs' summary.json with it; run: $0 install"
  local cross="$TARGET_DIR/$TARGET/release/dimu" native="$TARGET_DIR/release/dimu"
  say "building dimu, native and for $TARGET (nothing to do when up to date)"
  cargo build --release -p dimu-launch --bin dimu --quiet || die "native cargo build of dimu failed"
  (cross_env && cargo build --release -p dimu-launch --bin dimu --target "$TARGET" --quiet) ||
    die "cargo build of dimu for $TARGET failed"
  if [[ -e /proc/sys/fs/binfmt_misc/qemu-aarch64 ]]; then
    echo "   binfmt_misc has qemu-aarch64: the kernel would run aarch64 executables itself"
  else
    echo "   binfmt_misc has no qemu-aarch64: aarch64 executables run only through qemu-aarch64"
  fi
  rm -rf "$CHECK_DIR"
  mkdir -p "$CHECK_DIR"
  check_simulate "$native" "$cross"
  check_run "$native" "$cross"
  say "check passed (files in $CHECK_DIR)"
}

# Sizes of the release executables, as built and stripped (of their line tables: the
# release profile keeps them for backtraces).
sizes() {
  local dir strip arch bin
  printf '%-8s %-18s %12s %12s\n' arch binary bytes stripped
  for arch in x86_64 aarch64; do
    if [[ $arch == x86_64 ]]; then dir="$TARGET_DIR/release" strip=strip; else dir="$TARGET_DIR/$TARGET/release" strip=aarch64-linux-gnu-strip; fi
    for bin in "$dir"/dimu "$dir"/dimu-*; do
      [[ -f $bin && -x $bin ]] || continue
      "$strip" -o "$CHECK_DIR.strip" "$bin" || die "$strip $bin failed"
      printf '%-8s %-18s %12d %12d\n' "$arch" "$(basename "$bin")" "$(stat -c %s "$bin")" "$(stat -c %s "$CHECK_DIR.strip")"
    done
  done
  rm -f "$CHECK_DIR.strip"
}

timed() {
  local started=$SECONDS
  "$@"
  echo "== aarch64.sh: $1 took $((SECONDS - started)) s"
}

case "${1:-all}" in
  install) timed install ;;
  build) timed build ;;
  check) timed check ;;
  sizes) sizes ;;
  all)
    timed install
    timed build
    timed check
    ;;
  -h | --help | help) awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0" ;;
  *) die "unknown step '$1' (install, build, check, sizes or all)" ;;
esac
