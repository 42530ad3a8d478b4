#!/usr/bin/env bash
# Installs what rdc's optional executables need, builds pcl_util and installs rdc.
# Run ./install_dependencies.sh --help for what it does; docs/pcl_util.md for more.
set -euo pipefail

usage() {
  cat <<'EOF'
usage: ./install_dependencies.sh [--skip-system] [--skip-build] [--skip-pip]
                                 [--venv DIR] [--python PYTHON] [--extras LIST] [--jobs N]

Sets up rdc with the executables it can drive, on Debian 12 or Ubuntu 22.04 and later,
as root or with sudo. Three parts, each skipped when already done (run it again at will):

  1. system packages (apt-get): colmap, ffmpeg, libpcl-dev, cmake, g++, make,
     python3-venv, python3-pip; only the missing ones are installed;
  2. pcl_util (CloudSOR, CloudRegistrator, CreateVisFile, PointCloudSubsampler,
     MeshTriangulator, NormalsTransfer), built with CMake into pcl_util/build: give rdc
     --pcl_util pcl_util/build;
  3. rdc itself, with pip, from this folder.

options:
  --skip-system     do not install system packages (install them yourself, e.g. without root)
  --skip-build      do not build pcl_util
  --skip-pip        do not install rdc with pip
  --venv DIR        install rdc into a virtual environment at DIR (made if missing),
                    instead of the Python found as --python
  --python PYTHON   the Python to install rdc with (default: python3; 3.11 or newer)
  --extras LIST     pip extras to install, e.g. "test" or "test,raw" (default: none)
  --jobs N          parallel compile jobs for pcl_util (default: the number of cores)
  -h, --help        show this help and exit

Not installed here, since their sources are not packaged: ETH3D's dataset-pipeline
(https://github.com/ETH3D/dataset-pipeline, give rdc --eth3d <its build folder>) and
Parrot's PDrAW (https://developer.parrot.com/docs/pdraw/, give rdc --nw
<pdraw>/out/pdraw-linux/staging/native-wrapper.sh). Build them yourself; rdc does
their jobs with its own code when they are not given.
EOF
}

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
skip_system=0
skip_build=0
skip_pip=0
venv=""
python=python3
extras=""
jobs=$(nproc 2>/dev/null || echo 2)

while [ $# -gt 0 ]; do
  case "$1" in
    -h | --help) usage; exit 0 ;;
    --skip-system) skip_system=1 ;;
    --skip-build) skip_build=1 ;;
    --skip-pip) skip_pip=1 ;;
    --venv) venv=${2:?--venv needs a folder}; shift ;;
    --python) python=${2:?--python needs an executable}; shift ;;
    --extras) extras=${2:?--extras needs a list}; shift ;;
    --jobs) jobs=${2:?--jobs needs a number}; shift ;;
    *) echo "install_dependencies.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
  shift
done

say() { echo "== $*"; }
fail() { echo "install_dependencies.sh: $*" >&2; exit 1; }

# ----------------------------------------------------------------------------- 1. system
PACKAGES=(colmap ffmpeg libpcl-dev cmake g++ make python3-venv python3-pip)

system_packages() {
  if [ -r /etc/os-release ]; then
    # shellcheck disable=SC1091
    . /etc/os-release
  fi
  local id=${ID:-unknown} version=${VERSION_ID:-0}
  case "$id" in
    debian) [ "${version%%.*}" -ge 12 ] 2>/dev/null || fail "Debian $version: Debian 12 or later needed (or --skip-system)" ;;
    ubuntu) [ "${version%%.*}" -ge 22 ] 2>/dev/null || fail "Ubuntu $version: Ubuntu 22.04 or later needed (or --skip-system)" ;;
    *) fail "$id $version is neither Debian nor Ubuntu: install ${PACKAGES[*]} (or their equivalents) yourself and run with --skip-system" ;;
  esac
  command -v apt-get >/dev/null 2>&1 || fail "no apt-get: install ${PACKAGES[*]} yourself and run with --skip-system"
  local sudo=""
  if [ "$(id -u)" -ne 0 ]; then
    command -v sudo >/dev/null 2>&1 || fail "not root and no sudo: run as root, or install ${PACKAGES[*]} yourself and run with --skip-system"
    sudo=sudo
  fi
  local missing=()
  for package in "${PACKAGES[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$package" 2>/dev/null | grep -q "install ok installed"; then
      missing+=("$package")
    fi
  done
  if [ ${#missing[@]} -eq 0 ]; then
    say "system packages: all installed (${PACKAGES[*]})"
    return
  fi
  say "system packages: installing ${missing[*]} ($id $version)"
  $sudo apt-get update -qq
  $sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}"
}

# ----------------------------------------------------------------------------- 2. pcl_util
pcl_util_programs=(CloudSOR CloudRegistrator CreateVisFile PointCloudSubsampler MeshTriangulator
  NormalsTransfer)
build_pcl_util() {
  command -v cmake >/dev/null 2>&1 || fail "no cmake: install it (apt-get install cmake) or run with --skip-build"
  say "pcl_util: building ${pcl_util_programs[*]} in $here/pcl_util/build"
  cmake -S "$here/pcl_util" -B "$here/pcl_util/build" -DCMAKE_BUILD_TYPE=Release >/dev/null \
    || fail "pcl_util: cmake could not configure it (is libpcl-dev installed?)"
  cmake --build "$here/pcl_util/build" -j "$jobs"
  for program in "${pcl_util_programs[@]}"; do
    "$here/pcl_util/build/$program" --help >/dev/null || fail "pcl_util: $program does not run"
  done
  say "pcl_util: built; give rdc --pcl_util $here/pcl_util/build"
}

# ----------------------------------------------------------------------------- 3. rdc
install_rdc() {
  if [ -n "$venv" ]; then
    if [ ! -x "$venv/bin/python" ]; then
      say "rdc: making the virtual environment $venv"
      "$python" -m venv "$venv"
    fi
    python="$venv/bin/python"
  fi
  "$python" -c 'import sys; sys.exit(sys.version_info < (3, 11))' \
    || fail "$python is Python $("$python" -c 'import platform; print(platform.python_version())'): rdc needs 3.11 or newer (give --python or --venv)"
  local target="$here"
  [ -n "$extras" ] && target="$here[$extras]"
  say "rdc: pip install $target (with $python)"
  "$python" -m pip install --quiet "$target"
  say "rdc: installed; run python main_pipeline.py --help (or rdc-main-pipeline --help)"
}

if [ "$skip_system" -eq 1 ]; then say "system packages: skipped (--skip-system)"; else system_packages; fi
if [ "$skip_build" -eq 1 ]; then say "pcl_util: skipped (--skip-build)"; else build_pcl_util; fi
if [ "$skip_pip" -eq 1 ]; then say "rdc: skipped (--skip-pip)"; else install_rdc; fi

cat <<EOF
== done. Executables rdc can drive:
   --colmap $(command -v colmap || echo "(no colmap)")   --ffmpeg $(command -v ffmpeg || echo "(no ffmpeg)")
   --pcl_util $( [ -x "$here/pcl_util/build/CloudSOR" ] && echo "$here/pcl_util/build" || echo "(not built)")
   ETH3D's dataset-pipeline (--eth3d DIR) and PDrAW (--nw native-wrapper.sh) are not
   packaged: build them yourself (see --help) and point rdc to them.
EOF
