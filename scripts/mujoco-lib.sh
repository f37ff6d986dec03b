#!/bin/sh
# Make MuJoCo's C library available to slimdog-sim's `mujoco` feature: find the `mujoco` Python
# package (pip install mujoco==3.17.0, which ships libmujoco.so.3.17.0) and link its library as
# target/mujoco-lib/libmujoco.so, where .cargo/config.toml's MUJOCO_DYNAMIC_LINK_DIR points
# (mujoco-rs links it by that name). slimdog-sim's build.rs puts the library's own directory on
# the binaries' rpath, so they find it when they run.
#
#   scripts/mujoco-lib.sh && cargo test -p slimdog-sim --features mujoco
set -eu
cd "$(dirname "$0")/.."
python="${PYTHON:-python3}"
dir=$("$python" -c "import mujoco, os; assert mujoco.__version__ == '3.17.0', mujoco.__version__; print(os.path.dirname(mujoco.__file__))") || {
  echo "scripts/mujoco-lib.sh: the mujoco 3.17.0 Python package is not installed: pip install mujoco==3.17.0" >&2
  exit 1
}
lib="$dir/libmujoco.so.3.17.0"
[ -f "$lib" ] || { echo "scripts/mujoco-lib.sh: $lib is missing" >&2; exit 1; }
mkdir -p target/mujoco-lib
ln -sf "$lib" target/mujoco-lib/libmujoco.so
echo "target/mujoco-lib/libmujoco.so -> $lib"
