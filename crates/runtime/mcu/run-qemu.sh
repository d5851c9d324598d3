#!/usr/bin/env bash
# dt-runtime on a Cortex-M4F under QEMU: builds the bare-metal program of this folder for
# thumbv7em-none-eabihf, runs MODEL.tdt's forward pass on CONTEXT.json (the format of `tinydt
# predict --context`; default: a full context) in QEMU's mps2-an386
# machine (instructions counted with -icount shift=0: one per nanosecond of virtual time), runs
# the same context through `tinydt predict --portable`, and prints one JSON line:
#   target, machine, instructions_per_action, scratch_bytes, policy_instructions_per_action (a
#   step of a policy that carries block 0's projections, its window full), policy_memory_bytes,
#   action, host_action, max_abs_diff.
#
#   crates/runtime/mcu/run-qemu.sh MODEL.tdt [CONTEXT.json]
#
# Needs: rustup's thumbv7em-none-eabihf target, qemu-system-arm (Debian: apt-get install
# qemu-system-arm), python3, and the tinydt binary ($TINYDT, else target/release/tinydt, else
# built with cargo). Without CONTEXT.json the context is the one `tinydt bench runtime` times
# (K steps, the steady state of an episode).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../../.." && pwd)"
if [ $# -lt 1 ] || [ $# -gt 2 ]; then
  echo "usage: $0 MODEL.tdt [CONTEXT.json]" >&2
  exit 2
fi
model="$(cd "$(dirname "$1")" && pwd)/$(basename "$1")"
[ -f "$model" ] || { echo "error: $1: no such file" >&2; exit 1; }
command -v qemu-system-arm >/dev/null || {
  echo "error: qemu-system-arm is not installed (Debian: apt-get install qemu-system-arm)" >&2
  exit 1
}
command -v python3 >/dev/null || { echo "error: python3 is not installed" >&2; exit 1; }
tinydt="${TINYDT:-$root/target/release/tinydt}"
if [ ! -x "$tinydt" ]; then
  env -u CARGO_TARGET_DIR cargo build --release --locked -q -p dt-cli --manifest-path "$root/Cargo.toml"
  tinydt="$root/target/release/tinydt"
fi
target_dir="${CARGO_TARGET_DIR:-$here/target}"
(cd "$here" && env -u RUSTFLAGS cargo build --release --locked -q --target-dir "$target_dir")
firmware="$target_dir/thumbv7em-none-eabihf/release/dt-runtime-mcu"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
cp "$model" "$work/model.tdt"
if [ $# -eq 2 ]; then
  # The context as the board reads it: u32 n, u32 action rows, f32 states, actions and
  # returns-to-go, u32 timesteps, little-endian.
  python3 - "$2" "$work/context.bin" <<'PY' || exit 1
import json, struct, sys
try:
    c = json.load(open(sys.argv[1]))
    states, actions = c["states"], c["actions"]
    rtg, ts = c["returns_to_go"], c["timesteps"]
except (OSError, ValueError, KeyError) as e:
    sys.exit(f"error: {sys.argv[1]}: not a context file ({e})")
flat = [v for row in states for v in row] + [v for row in actions for v in row] + list(rtg)
data = struct.pack("<2I", len(states), len(actions)) + struct.pack(f"<{len(flat)}f", *flat)
data += struct.pack(f"<{len(ts)}I", *ts)
open(sys.argv[2], "wb").write(data)
PY
fi
(cd "$work" && timeout 600 qemu-system-arm -machine mps2-an386 -cpu cortex-m4 -nographic \
  -monitor none -serial none -semihosting-config enable=on,target=native \
  -icount shift=0,align=off,sleep=off -kernel "$firmware" < /dev/null > board.json) || {
  echo "error: $1: the board program failed (its message is above)" >&2
  exit 1
}
python3 - "$work/board.json" "$work/context.json" <<'PY'
import json, sys
board = json.load(open(sys.argv[1]))
json.dump(board["context"], open(sys.argv[2], "w"))
PY
"$tinydt" predict --model "$model" --context "$work/context.json" --portable --json > "$work/host.json"
python3 - "$work/board.json" "$work/host.json" <<'PY'
import json, sys
board = json.load(open(sys.argv[1]))
host = json.load(open(sys.argv[2]))["action"]
keys = ["target", "machine", "instructions_per_action", "scratch_bytes",
        "policy_instructions_per_action", "policy_memory_bytes", "action"]
out = {k: board[k] for k in keys}
out["host_action"] = host
out["max_abs_diff"] = max(abs(a - b) for a, b in zip(board["action"], host))
print(json.dumps(out))
PY
