#!/usr/bin/env bash
# The MAVProxy module's tests (tests/integration/test_mavproxy_module.py, tests/unit/test_mavproxy_board.py) run a
# real MAVProxy. Its wheel asks for vtk, matplotlib and opencv (its 3-D map: hundreds of MB) that the module never
# uses, so it is installed here without its dependencies, with the few it imports on the way to a module: pynmeagps,
# defusedxml, and opencv's headless build (the map's objects import cv2). Usage: scripts/ensure_mavproxy.sh PYTHON
set -euo pipefail
PY="${1:-.venv/bin/python}"
"$PY" -c "import MAVProxy.mavproxy, MAVProxy.modules.mavproxy_map.mp_slipmap_util" >/dev/null 2>&1 && exit 0
"$PY" -m pip install --quiet --no-deps MAVProxy==1.8.75 pynmeagps==1.1.8 defusedxml==0.7.1 \
    opencv-python-headless==5.1.0.95
