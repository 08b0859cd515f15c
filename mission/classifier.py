"""Load the locust CNN's weights, preprocess images as in training, classify in batches.

A weights file is a torch state dict (``NAME.pt``) beside a metadata file (``NAME.json``):
architecture, input size, normalisation, the training data's seed and the validation
metrics. The state dict may be stored in float16 (the dense layer is 4.2 M of the 4.2 M
parameters); it is widened to float32 on loading. Preprocessing follows thesis §5.5.2:
resize to 128×128 RGB, scale to [0, 1], normalise per channel.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch import nn

from mission.cnn import ARCHITECTURES, INPUT_PX, build_model, square_symmetry
from mission.errors import CnnError, ImageError, WeightsError
from mission.weights_catalog import DEFAULT_WEIGHTS, SYMMETRIES

#: Tiles per forward pass. The networks run their convolutions on ``FEATURE_CHUNK`` tiles
#: at a time (conv1's output in cache) and the thesis CNN's dense layer on the whole batch
#: (its 16 MB of weights read once per batch): 32 measured 1.5× the throughput of 8 on
#: this CPU (mission/cnn.py, tools/bench_detect.py).
DEFAULT_BATCH = 32
#: Smallest side (px) of an image ``classify`` accepts.
MIN_IMAGE_PX = 8
#: The order ``predict_tiles`` takes the square's symmetries in (``square_symmetry``'s ops):
#: the identity, the half turn, the other two quarter turns, then the four mirrored.
SYMMETRY_ORDER = (0, 2, 1, 3, 4, 6, 5, 7)


@dataclass(frozen=True)
class WeightsMetadata:
    """What a weights file says about itself (written beside it as JSON)."""

    architecture: str
    input_px: int
    mean_rgb: tuple[float, float, float]
    std_rgb: tuple[float, float, float]
    storage_dtype: str
    weights_sha256: str
    training: dict[str, Any] = field(default_factory=dict)
    validation: dict[str, Any] = field(default_factory=dict)
    #: Probability from which a tile counts as a detection: the lowest that kept validation
    #: false positives at or under 1 % (the benchmark's target), at least 0.5.
    decision_threshold: float = 0.5

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def metadata_path(weights_path: Path) -> Path:
    return weights_path.with_suffix(".json")


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def save_weights(
    model: nn.Module,
    weights_path: str | os.PathLike[str],
    *,
    architecture: str,
    mean_rgb: Sequence[float],
    std_rgb: Sequence[float],
    training: dict[str, Any],
    validation: dict[str, Any],
    storage_dtype: str = "float16",
    decision_threshold: float = 0.5,
) -> WeightsMetadata:
    """Write ``model``'s state dict (in ``storage_dtype``) and its metadata JSON."""
    path = Path(weights_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    dtype = {"float16": torch.float16, "float32": torch.float32}[storage_dtype]
    state = {k: v.detach().to(dtype).clone() for k, v in model.state_dict().items()}
    tmp = path.with_suffix(".pt.tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)
    meta = WeightsMetadata(
        architecture=architecture,
        input_px=INPUT_PX,
        mean_rgb=(float(mean_rgb[0]), float(mean_rgb[1]), float(mean_rgb[2])),
        std_rgb=(float(std_rgb[0]), float(std_rgb[1]), float(std_rgb[2])),
        storage_dtype=storage_dtype,
        weights_sha256=_sha256(path),
        training=training,
        validation=validation,
        decision_threshold=float(decision_threshold),
    )
    metadata_path(path).write_text(json.dumps(meta.to_json(), indent=2) + "\n")
    return meta


def _read_metadata(path: Path) -> WeightsMetadata:
    meta_file = metadata_path(path)
    if not meta_file.is_file():
        raise WeightsError(f"{meta_file}: weights metadata missing (expected beside {path.name})")
    try:
        raw = json.loads(meta_file.read_text())
        meta = WeightsMetadata(
            architecture=str(raw["architecture"]),
            input_px=int(raw["input_px"]),
            mean_rgb=tuple(float(v) for v in raw["mean_rgb"]),  # type: ignore[arg-type]
            std_rgb=tuple(float(v) for v in raw["std_rgb"]),  # type: ignore[arg-type]
            storage_dtype=str(raw["storage_dtype"]),
            weights_sha256=str(raw["weights_sha256"]),
            training=dict(raw.get("training", {})),
            validation=dict(raw.get("validation", {})),
            decision_threshold=float(raw.get("decision_threshold", 0.5)),
        )
    except (ValueError, KeyError, TypeError) as exc:
        raise WeightsError(f"{meta_file}: unreadable weights metadata ({exc!r})") from None
    if meta.architecture not in ARCHITECTURES:
        known = ", ".join(sorted(ARCHITECTURES))
        raise WeightsError(
            f"{meta_file}: unknown architecture {meta.architecture!r}; known: {known}"
        )
    if meta.input_px != INPUT_PX:
        raise WeightsError(f"{meta_file}: input_px {meta.input_px}, the network takes {INPUT_PX}")
    if not 0.0 < meta.decision_threshold < 1.0:
        raise WeightsError(f"{meta_file}: decision_threshold must be in (0, 1)")
    if len(meta.mean_rgb) != 3 or len(meta.std_rgb) != 3 or min(meta.std_rgb) <= 0:
        raise WeightsError(f"{meta_file}: mean_rgb/std_rgb must be 3 values, std > 0")
    return meta


def _check_state(model: nn.Module, state: Any, path: Path, architecture: str) -> None:
    """Raise ``WeightsError`` naming the first tensor that does not fit ``model``."""
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise WeightsError(f"{path}: not a state dict of tensors")
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    extra = sorted(set(state) - set(expected))
    if missing or extra:
        raise WeightsError(
            f"{path}: does not match architecture {architecture!r} "
            f"(missing {missing or 'none'}, unexpected {extra or 'none'})"
        )
    for name, tensor in expected.items():
        if tuple(state[name].shape) != tuple(tensor.shape):
            raise WeightsError(
                f"{path}: tensor {name!r} has shape {tuple(state[name].shape)}, "
                f"architecture {architecture!r} needs {tuple(tensor.shape)}"
            )
        if not torch.isfinite(state[name].float()).all():
            raise WeightsError(f"{path}: tensor {name!r} holds non-finite values")


def load_image(path: str | os.PathLike[str]) -> np.ndarray:
    """An image file as an (H, W, 3) uint8 RGB array; ``ImageError`` names the problem."""
    file = Path(path)
    if not file.is_file():
        raise ImageError(f"{file}: no such image file")
    data = np.fromfile(file, dtype=np.uint8)
    if data.size == 0:
        raise ImageError(f"{file}: empty file")
    bgr = cv2.imdecode(data, cv2.IMREAD_COLOR)
    if bgr is None:
        raise ImageError(f"{file}: not a readable image (corrupt or unsupported format)")
    if min(bgr.shape[:2]) < MIN_IMAGE_PX:
        raise ImageError(
            f"{file}: image is {bgr.shape[1]}×{bgr.shape[0]} px, need at least "
            f"{MIN_IMAGE_PX} px a side"
        )
    return np.ascontiguousarray(bgr[:, :, ::-1])


def resize_to_input(image: np.ndarray, input_px: int = INPUT_PX) -> np.ndarray:
    """An RGB uint8 image resized to the network's input, as training data are (area filter)."""
    check_rgb(image, "image")
    if image.shape[0] == input_px and image.shape[1] == input_px:
        return image
    interpolation = cv2.INTER_AREA if min(image.shape[:2]) >= input_px else cv2.INTER_LINEAR
    return cv2.resize(image, (input_px, input_px), interpolation=interpolation)


def check_rgb(image: Any, what: str) -> None:
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        raise ImageError(f"{what}: expected a uint8 numpy array, got {type(image).__name__}")
    if image.ndim != 3 or image.shape[2] != 3:
        raise ImageError(f"{what}: expected shape (H, W, 3) RGB, got {image.shape}")
    if min(image.shape[:2]) < MIN_IMAGE_PX:
        raise ImageError(f"{what}: {image.shape[1]}×{image.shape[0]} px is too small")


def tiles_to_tensor(
    tiles: np.ndarray, mean_rgb: Sequence[float], std_rgb: Sequence[float]
) -> torch.Tensor:
    """uint8 tiles (N, H, W, 3) to a normalised float batch (N, 3, H, W), channels-last."""
    # NHWC memory permuted to NCHW *is* the channels-last layout: no copy before the cast,
    # and the cast and the affine map are one pass (addcmul promotes uint8 to float32).
    x = torch.from_numpy(np.ascontiguousarray(tiles)).permute(0, 3, 1, 2)
    std = torch.tensor(std_rgb, dtype=torch.float64).view(1, 3, 1, 1) * 255.0
    mean = torch.tensor(mean_rgb, dtype=torch.float64).view(1, 3, 1, 1) * 255.0
    return torch.addcmul((-mean / std).float(), x, (1.0 / std).float())


class Classifier:
    """A loaded, checked network ready for batched inference on 128×128 tiles."""

    def __init__(self, model: nn.Module, metadata: WeightsMetadata, source: str) -> None:
        model = model.eval()
        fused = getattr(model, "fused", None)
        if callable(fused):
            model = fused()  # batch norms folded into their convs: same function, fewer passes
        self.model = model.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        self.metadata = metadata
        self.source = source
        self.workers = 1
        self.symmetries = 1  # see ``predict_tiles``
        self._pool: ThreadPoolExecutor | None = None
        self._pool_size = 0

    @classmethod
    def load(cls, weights_path: str | os.PathLike[str] | None = None) -> Classifier:
        """Load and check a weights file (default: ``DEFAULT_WEIGHTS``)."""
        path = Path(weights_path) if weights_path is not None else DEFAULT_WEIGHTS
        if not path.is_file():
            raise WeightsError(f"{path}: weights file missing")
        meta = _read_metadata(path)
        if _sha256(path) != meta.weights_sha256:
            raise WeightsError(
                f"{path}: weights do not match their metadata "
                f"({metadata_path(path).name} records a different sha256)"
            )
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:  # torch raises many types for a bad archive
            raise WeightsError(f"{path}: unreadable weights file ({type(exc).__name__})") from None
        model = build_model(meta.architecture)
        _check_state(model, state, path, meta.architecture)
        model.load_state_dict({k: v.float() for k, v in state.items()})
        return cls(model, meta, str(path))

    def predict_tiles(
        self, tiles: np.ndarray, batch: int = DEFAULT_BATCH, workers: int | None = None
    ) -> np.ndarray:
        """Locust probability (N,) of uint8 RGB tiles (N, 128, 128, 3).

        ``workers`` > 1 runs that many batches at once on Python threads (torch releases
        the GIL). With torch's own pool at one thread this uses the cores without
        OpenMP barriers, which collapse when other processes share the CPU (measured:
        tools/bench_detect.py). Default: ``self.workers``.

        ``self.symmetries`` > 1 classifies each tile also turned (and mirrored: an aerial tile
        has no up) and averages the log-odds, test-time augmentation at that many times the
        cost (docs/detection.md: fewer false positives, a little more recall).
        """
        if not isinstance(tiles, np.ndarray) or tiles.dtype != np.uint8:
            raise CnnError(f"tiles: expected a uint8 numpy array, got {type(tiles).__name__}")
        side = self.metadata.input_px
        if tiles.ndim != 4 or tiles.shape[1:] != (side, side, 3):
            raise CnnError(f"tiles: expected shape (N, {side}, {side}, 3), got {tiles.shape}")
        symmetries = self.symmetries
        if symmetries not in SYMMETRIES:
            raise CnnError(f"symmetries must be one of {SYMMETRIES}, got {symmetries!r}")
        out = np.empty(len(tiles), dtype=np.float64)

        def run(start: int) -> None:
            with torch.inference_mode():
                x = tiles_to_tensor(
                    tiles[start : start + batch], self.metadata.mean_rgb, self.metadata.std_rgb
                )
                if symmetries == 1:
                    probs = torch.softmax(self.model(x), dim=1)[:, 1]
                else:  # the mean of the views' log-odds, logit 1 minus logit 0
                    views = [
                        square_symmetry(x, op).contiguous(memory_format=torch.channels_last)
                        for op in SYMMETRY_ORDER[:symmetries]
                    ]
                    log_odds = torch.cat([torch.diff(self.model(v), dim=1) for v in views], 1)
                    probs = torch.sigmoid(log_odds.mean(1))
                out[start : start + len(x)] = probs.double().numpy()

        starts = range(0, len(tiles), batch)
        n_workers = self.workers if workers is None else workers
        if n_workers > 1 and len(starts) > 1:
            if self._pool is None or self._pool_size != n_workers:
                self._pool = ThreadPoolExecutor(n_workers, thread_name_prefix="classifier")
                self._pool_size = n_workers
            list(self._pool.map(run, starts))
        else:
            for start in starts:
                run(start)
        return out

    def predict_images(
        self, images: Sequence[np.ndarray], batch: int = DEFAULT_BATCH
    ) -> np.ndarray:
        """Locust probability of RGB uint8 images of any size, each resized as in training."""
        if len(images) == 0:
            return np.empty(0)
        tiles = np.stack(
            [resize_to_input(img, self.metadata.input_px) for img in images]  # checks each
        )
        return self.predict_tiles(tiles, batch)
