# rdc with the executables it drives (COLMAP, ffmpeg, pcl_util) and the evaluation toolkit, on
# Debian bookworm: install_dependencies.sh (system packages, pcl_util/build, rdc with pip, with
# the cluster and raw extras), then the toolkit with pip, as the README installs it. What CI
# (.ci/run) installs of the project, it installs too but the test extra (no tests in the image):
# tests/test_install.py checks it. `.ci/docker_check` builds the image and runs what it holds.
#
#   docker build -t rdc .
#   docker run --rm -v "$PWD/Input:/data/Input:ro" -v /ssd/Workspace:/data/Workspace \
#     -v /big/Output:/data/Output rdc \
#     --input_folder /data/Input --workspace /data/Workspace \
#     --raw_output_folder /data/Output/Raw --converted_output_folder /data/Output/Converted \
#     --colmap colmap --ffmpeg ffmpeg --pcl_util /opt/rdc/pcl_util/build
#
# BASE_IMAGE is a Debian bookworm Python image by default. For COLMAP's dense stereo (step 7)
# give a CUDA image whose system install_dependencies.sh accepts (Ubuntu 22.04 or later, with
# Python 3.11 or later: Ubuntu 24.04), e.g.
#   docker build --build-arg BASE_IMAGE=nvidia/cuda:12.4.1-runtime-ubuntu24.04 -t rdc-cuda .
# and run it with --gpus all and a CUDA build of COLMAP as --colmap (mounted): Debian's and
# Ubuntu's colmap packages are built without CUDA. See docs/pcl_util.md.
ARG BASE_IMAGE=python:3.11-bookworm
FROM ${BASE_IMAGE}

ENV DEBIAN_FRONTEND=noninteractive PIP_NO_CACHE_DIR=1
WORKDIR /opt/rdc
COPY pyproject.toml README.md install_dependencies.sh ./
COPY pcl_util/CMakeLists.txt pcl_util/
COPY pcl_util/src pcl_util/src/
COPY rdc rdc/
COPY evaluation_toolkit evaluation_toolkit/
COPY *.py ./
RUN ./install_dependencies.sh --venv /opt/venv --extras cluster,raw
RUN /opt/venv/bin/python -m pip install --quiet ./evaluation_toolkit
ENV PATH=/opt/venv/bin:$PATH

VOLUME ["/data/Input", "/data/Workspace", "/data/Output"]
ENTRYPOINT ["python", "/opt/rdc/main_pipeline.py"]
CMD ["--help"]
