"""The shipped weights files, the architectures a weights file may name, and the ways a
classifier may average over a tile's symmetries.

Free of torch, so that the command line can name them without loading it
(``mission.cnn.ARCHITECTURES`` builds the networks; a test keeps the two in step).
"""

from __future__ import annotations

from pathlib import Path

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
#: The thesis CNN's shipped weights (§5.5.3), benchmarked side by side with the default.
THESIS_WEIGHTS = WEIGHTS_DIR / "thesis_cnn.pt"
#: The weights loaded when no path is given: the fully convolutional network with a
#: full-resolution stem and a counting tile score, trained with extra solitarious tiles
#: (better on every tile figure than the previous default; docs/detection.md).
DEFAULT_WEIGHTS = WEIGHTS_DIR / "locust_fcn_count.pt"
#: The previous default (a smooth maximum over its score map), kept for comparison.
FCN_WEIGHTS = WEIGHTS_DIR / "locust_fcn.pt"
#: Names of the networks ``mission.cnn`` builds.
ARCHITECTURE_NAMES = ("thesis_cnn", "locust_fcn", "locust_fcn_stem", "locust_fcn_count")
#: How many of the square's symmetries ``Classifier.predict_tiles`` may average over: the
#: identity; with the half turn; the four quarter turns; and their mirror images too.
SYMMETRIES = (1, 2, 4, 8)
