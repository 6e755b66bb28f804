#!/usr/bin/env bash
# Installs diffeoflow's build and test dependencies from Debian 12's packages.
# Run as root. Nothing else is downloaded, at install or build time.
set -euo pipefail
export DEBIAN_FRONTEND=noninteractive
apt-get update
apt-get install -y --no-install-recommends \
  build-essential cmake pkg-config git ca-certificates \
  libeigen3-dev libceres-dev libsuitesparse-dev libsundials-dev \
  libmatio-dev libgtest-dev libgmock-dev libbenchmark-dev \
  nlohmann-json3-dev libcli11-dev libtomlplusplus-dev python3 \
  libblas-dev liblapack-dev libopenblas0-pthread \
  pybind11-dev python3-dev python3-numpy python3-pytest python3-matplotlib \
  slurm-wlm munge
