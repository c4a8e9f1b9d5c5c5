#!/usr/bin/env sh
# The optional cross-check against machinevision-toolbox-python
# (tests/geometry/test_crosscheck_mvtb.py, scripts/crosscheck_mvtb.py), installed into the
# active Python environment without a second OpenCV.
#
# The toolbox's metadata requires opencv-python and opencv-contrib-python: installed beside
# this project's opencv-python-headless, they would write a second cv2 package over the
# first. So the `crosscheck` extra lists only what importing machinevisiontoolbox needs
# besides this project's own dependencies (spatialmath-python, ansitable, pgraph-python; its
# cv2 import is served by opencv-python-headless), and the toolbox itself is installed here
# with --no-deps, at the version whose expression the test corrects. `pip check` reports the
# toolbox's OpenCV and mvtb-data requirements as missing; nothing the cross-check imports
# needs them.
#
# Usage: sh scripts/install_crosscheck.sh   (from any folder, in the environment to use)
set -eu
cd "$(dirname "$0")/.."
python -m pip install --quiet -e ".[crosscheck]"
python -m pip install --quiet --no-deps "machinevision-toolbox-python==2.4.1"
python -c "import cv2; from machinevisiontoolbox import CentralCamera; \
print('machinevisiontoolbox imports; cv2', cv2.__version__, 'from', cv2.__file__)"
