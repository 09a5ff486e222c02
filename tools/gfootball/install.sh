#!/usr/bin/env bash
# Build Google Research Football 2.10.2 (the real C++ engine) into a separate venv, as a
# TEST-ONLY reference for envs/football.py, and install the IRAT half-court scenario.
#
# Usage: tools/gfootball/install.sh [VENV_DIR]        (default VENV_DIR=/work/grf-venv)
#   env: PYTHON=python3.11 (boost-python on Debian 12 is built for 3.11), SKIP_APT=1 to skip apt.
# Never point VENV_DIR at the project's .venv. The build takes ~7 min on 2 cores.
set -euo pipefail
VENV="${1:-/work/grf-venv}"
PYTHON="${PYTHON:-python3.11}"
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"

case "$(realpath -m "$VENV")" in
  "$(realpath -m "$HERE/../..")"*) echo "refusing: venv must be outside the repository" >&2; exit 2;;
esac

if [[ "${SKIP_APT:-0}" != 1 ]]; then
  SUDO=""; [[ $(id -u) -ne 0 ]] && SUDO=sudo
  $SUDO apt-get update
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y --no-install-recommends \
    cmake build-essential libgl1-mesa-dev libsdl2-dev libsdl2-image-dev libsdl2-ttf-dev \
    libsdl2-gfx-dev libboost-python-dev libboost-system-dev libboost-filesystem-dev \
    libboost-thread-dev libdirectfb-dev libst-dev mesa-utils xvfb
fi

if [[ ! -x "$VENV/bin/python" ]]; then
  "$PYTHON" -m venv "$VENV"
fi
# shellcheck disable=SC1091
. "$VENV/bin/activate"
pip install --upgrade pip setuptools wheel psutil
# --no-build-isolation: the sdist's CMake build needs the venv's setuptools/psutil.
nice -n 10 pip install --no-build-isolation gfootball==2.10.2
pip install six "gym==0.25.2" numpy

SCEN_DIR="$(python -c 'import os, gfootball.scenarios as s; print(os.path.dirname(s.__file__))')"
cp "$HERE/irat_halfcourt.py" "$SCEN_DIR/irat_halfcourt.py"
echo "installed scenario into $SCEN_DIR"

python - <<'PY'
import gfootball.env as football_env
env = football_env.create_environment(env_name="irat_halfcourt", representation="raw",
                                      number_of_left_players_agent_controls=4, render=False)
obs = env.reset()
print("smoke test ok: ball", obs[0]["ball"], "owner", obs[0]["ball_owned_team"])
env.close()
PY
