"""The odometry tests' session fixtures (``loc_dataset``, ``loc_map``, ``robot``) live in
tests/helpers/localisation.py, shared with the localisation tests; OpenCV runs on one thread here
(the machine's cores are shared)."""

import cv2

cv2.setNumThreads(1)
