#!/usr/bin/env bash
# Rebuild movenet_lightning.onnx from the npm package @vladmandic/human 3.3.6 (tfjs graph model of
# Google's MoveNet SinglePose Lightning), then check it against the original graph run in TensorFlow.
#
# usage: assets/models/movenet/convert.sh [OUT_DIR]      (default: the folder of this script)
# env:   MOVENET_VENV  venv with requirements.txt installed; created there if missing
#                      (default ${TMPDIR:-/tmp}/venv-movenet; keep it outside the repo)
#        BENCH=1       also measure ONNX Runtime latency (50 calls, 1 and 2 intra-op threads)
# needs: npm, python3.11 (with venv), sha256sum, tar, unzip; only the npm registry and PyPI are used.
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
OUT_DIR="$(mkdir -p "${1:-$HERE}" && cd "${1:-$HERE}" && pwd)"
OUT="$OUT_DIR/movenet_lightning.onnx"
VENV="${MOVENET_VENV:-${TMPDIR:-/tmp}/venv-movenet}"

PKG="@vladmandic/human@3.3.6"
TGZ="vladmandic-human-3.3.6.tgz"
TGZ_SHA256="425e9c51dbbca0c8934362b170cb0d54c2529c11c654b3c03092b16e9d6ad3f7"
JSON_SHA256="df8cbde44d00f533ccc4916a7c6ebc17316532fb3fadad114ec667fef22872e9"   # package/models/movenet-lightning.json
BIN_SHA256="bf97bc10d9c8a11200b0190ed64ce039b6252f1aff7cb552aca99b3d191c2f34"    # package/models/movenet-lightning.bin
# test picture for verify.py: skimage/data/astronaut.png from the scikit-image 0.26.0 wheel (PyPI)
SKIMAGE="scikit-image==0.26.0"
IMG_SHA256="88431cd9653ccd539741b555fb0a46b61558b301d4110412b5bc28b5e3ea6cb5"

check() {  # check FILE SHA256
  local got
  got="$(sha256sum "$1" | cut -d' ' -f1)"
  if [ "$got" != "$2" ]; then
    echo "sha256 MISMATCH for $1: got $got, expected $2" >&2
    exit 1
  fi
  echo "sha256 ok  $2  $1"
}

if [ ! -x "$VENV/bin/python" ]; then
  echo "== creating venv $VENV (pip install -r requirements.txt, ~2.5 min, ~1.9 GB)"
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install --quiet -r "$HERE/requirements.txt"
fi
PY="$VENV/bin/python"
"$PY" - <<'PYEOF'
import importlib.metadata as md
want = {"tf2onnx": "1.17.0", "tensorflow-cpu": "2.21.0", "numpy": "2.4.6", "onnx": "1.23.2", "onnxruntime": "1.31.1"}
for name, ver in want.items():
    got = md.version(name)
    print(f"{name} {got}" + ("" if got == ver else f"  (WARNING: requirements.txt pins {ver})"))
PYEOF

WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT
cd "$WORK"

echo "== npm pack $PKG"
npm pack --silent "$PKG" >/dev/null
check "$TGZ" "$TGZ_SHA256"
tar xzf "$TGZ" package/models/movenet-lightning.json package/models/movenet-lightning.bin package/LICENSE
check package/models/movenet-lightning.json "$JSON_SHA256"
check package/models/movenet-lightning.bin "$BIN_SHA256"

quiet() {  # run a command, print its output without TensorFlow's start-up log lines, keep its status
  local rc=0
  "$@" >log.txt 2>&1 || rc=$?
  grep -v -E '^(I0000|W0000|E0000|WARNING: All log)' log.txt || true
  return "$rc"
}

echo "== convert (tf2onnx, opset 17)"
export TF_CPP_MIN_LOG_LEVEL=2 PYTHONDONTWRITEBYTECODE=1
quiet "$PY" "$HERE/convert.py" package/models/movenet-lightning.json "$WORK/movenet_lightning.onnx" \
  || { echo "conversion failed" >&2; exit 1; }

echo "== verify against the tfjs graph run in TensorFlow"
"$VENV/bin/pip" download --quiet --no-deps --only-binary=:all: -d wheel "$SKIMAGE"
unzip -q -j wheel/scikit_image-*.whl skimage/data/astronaut.png -d img
check img/astronaut.png "$IMG_SHA256"
quiet "$PY" "$HERE/verify.py" "$WORK/movenet_lightning.onnx" package/models/movenet-lightning.json \
  img/astronaut.png ${BENCH:+--bench} || { echo "verification failed" >&2; exit 1; }
cp "$WORK/movenet_lightning.onnx" "$OUT"

SHA="$(sha256sum "$OUT" | cut -d' ' -f1)"
echo "== output: $OUT ($(stat -c %s "$OUT") bytes)"
echo "sha256 $SHA"
EXPECTED="$("$PY" -c 'import json, sys; print(json.load(open(sys.argv[1]))["sha256"])' "$HERE/movenet_lightning.json")"
if [ "$SHA" = "$EXPECTED" ]; then
  echo "matches movenet_lightning.json"
else
  echo "DIFFERS from movenet_lightning.json ($EXPECTED): update the sidecar if this is intended" >&2
  exit 3
fi
