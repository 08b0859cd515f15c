"""The locust detector's exception tree, free of torch so the command line can catch it
without loading the networks."""


class CnnError(ValueError):
    """Bad input to the locust classifier: an image, a weights file, a tile batch."""


class WeightsError(CnnError):
    """Missing, corrupt or mismatched weights."""


class ImageError(CnnError):
    """A file that is not a readable image, or an image of an unusable shape."""


class DetectionError(CnnError):
    """A frame or capture record that cannot be processed; the message names it."""
