#!/usr/bin/env bash
# Wheels for bench/gpu.sh on a GPU machine that has no package index: the packages mmnet's run and
# its CUDA checks need that the GPU image lacks (its image holds torch, torchaudio, lightning,
# tensorboard, scikit-learn, opencv, numba, pytest, ...), at the versions of the local environment, for
# CPython 3.12 on x86-64 Linux, into .whl/ (git-ignored). A package published only as sources (pure
# Python) is built into a wheel here. Run from the repository root where the environment is installed:
#
#     bash bench/gpu_wheels.sh            # VENV=... or PY=... picks the environment (default .venv)
set -euo pipefail
PY="${PY:-${VENV:-.venv}/bin/python}"
NAMES="hydra-core omegaconf antlr4-python3-runtime hydra-joblib-launcher hydra-submitit-launcher submitit
hydra-optuna-sweeper optuna sqlalchemy greenlet alembic mako cliff cmd2 prompt-toolkit wcwidth pyperclip
rich-argparse autopage prettytable stevedore cmaes colorlog librosa audioread pooch platformdirs soxr
decorator soundfile cffi pycparser simplejpeg hmmlearn pomegranate apricot-select nose"
PLATFORMS="--platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64
--platform manylinux2014_x86_64 --platform manylinux1_x86_64"
mkdir -p .whl
for name in $NAMES; do
  version=$("$PY" -m pip show "$name" 2>/dev/null | sed -n 's/^Version: //p')
  if [ -z "$version" ]; then
    echo "bench/gpu_wheels.sh: $name is not installed in $PY's environment (run make install first)" >&2
    exit 1
  fi
  # shellcheck disable=SC2086  # PLATFORMS is a list of options
  "$PY" -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
    $PLATFORMS -d .whl "$name==$version" 2>/dev/null \
    || "$PY" -m pip wheel -q --no-deps -w .whl "$name==$version"
done
echo "$(ls .whl/*.whl | wc -l) wheels, $(du -sh .whl | cut -f1), in .whl/"
