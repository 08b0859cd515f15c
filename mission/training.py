"""Train the locust CNN the way thesis §5.5.4 does, reproducibly.

Thesis §5.5.2–5.5.4: 128×128 RGB, an 80:20 train/validation split, Adam at 1e-3,
cross-entropy, 10 epochs, a loss curve and a confusion matrix. Here every random choice
is seeded (split, initialisation, batch order, augmentation), torch runs deterministic
kernels on a fixed number of threads, and the data come from the SITL renderer (or any
arrays), so the same command rebuilds the same weights (on the same CPU kind). Unlike the
thesis we augment every tile, afresh each epoch: one of the eight flips/rotations of the
square (aerial tiles have no preferred orientation), a JPEG round trip (the survey camera
stores JPEGs), a lens blur and an exposure/white-balance gain, as the image augmentations
of Buslaev et al. (*Albumentations*, Information 2020); the learning rate follows a cosine
decay (Loshchilov and Hutter, *SGDR*, ICLR 2017), and the forward pass runs in bfloat16
autocast (oneDNN; fp32 master weights): 1.2–1.7× faster per training step on this CPU.
Networks with a score map (the FCN) are also told where the insects are: a per-cell loss
against the tiles' insect maps (``insect_map_loss``). The decision threshold is chosen on
the validation tiles raw and as the camera's JPEGs (``choose_threshold``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from matplotlib.figure import Figure
from torch import nn
from tqdm import tqdm

from mission.classifier import Classifier, WeightsMetadata, save_weights, tiles_to_tensor
from mission.cnn import INPUT_PX, build_model, square_symmetry
from mission.errors import CnnError

#: Quality of the survey camera's JPEGs, which keep full chroma (4:4:4): as
#: sitl.world.capture's, not imported (training on other data needs no simulator).
JPEG_QUALITY = 92
#: Side (px) of a score-map cell of the networks that have one (two 2×2 pools).
MAP_CELL_PX = 4
#: OpenCV's JPEG options that keep full chroma (4:4:4) instead of subsampling it 4:2:0.
FULL_CHROMA = (cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444)


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters; the defaults are the shipped weights' (thesis §5.5.4 where it says)."""

    architecture: str = "thesis_cnn"
    epochs: int = 10
    batch_size: int = 32
    learning_rate: float = 1e-3
    validation_fraction: float = 0.2
    torch_seed: int = 0
    split_seed: int = 0
    augment: bool = True
    threads: int = 2
    #: Share of training tiles passed through JPEG (quality 70–95), drawn again each epoch:
    #: the survey camera writes JPEGs (quality 92), whose 8×8 block edges a network trained
    #: on raw renders alone reads as insects (measured: most tiles of JPEG frames positive).
    jpeg_fraction: float = 0.5
    #: Share of training tiles blurred again (Gaussian, sigma 0.3–0.9 px) each epoch.
    blur_fraction: float = 0.2
    #: Sigma of the per-tile exposure gain (and a third of it per channel, white balance).
    gain_sigma: float = 0.08
    #: Final learning rate as a share of ``learning_rate`` (cosine decay over all steps).
    final_lr_fraction: float = 0.02
    #: AdamW's decoupled weight decay (Loshchilov and Hutter, ICLR 2019).
    weight_decay: float = 1e-4
    #: "bfloat16" (autocast of the forward pass) or "float32".
    precision: str = "bfloat16"
    #: Weight of the per-cell insect-map loss beside the tile loss (networks with a score
    #: map, given insect maps): the renderer knows where every insect is, so the score
    #: map is told which 4×4 px cells hold one, not only whether the tile does.
    map_weight: float = 1.0
    #: Weight of an insect cell against an empty one in that loss (insects are sparse) ...
    map_pos_weight: float = 4.0
    #: ... shared, in a tile of more insect cells than this, among them: a band's hundred
    #: insects do not outweigh the three or four of a solitarious group.
    map_cells_per_tile: int = 8
    #: Share of the JPEG round trips that keep full chroma (4:4:4, as the survey camera);
    #: the others subsample it 4:2:0, as most cameras do.
    jpeg_full_chroma_fraction: float = 0.5
    #: Draws per epoch of a solitarious positive tile (``train``'s ``repeats``, which the
    #: caller builds from the tile set's metadata; recorded here with the weights).
    solitary_repeat: int = 1

    def __post_init__(self) -> None:
        if min(self.epochs, self.batch_size, self.threads, self.solitary_repeat) < 1:
            raise CnnError("epochs, batch_size, threads and solitary_repeat must be >= 1")
        if self.precision not in ("bfloat16", "float32"):
            raise CnnError(f"precision must be bfloat16 or float32, got {self.precision!r}")
        for name in ("jpeg_fraction", "blur_fraction", "final_lr_fraction",
                     "jpeg_full_chroma_fraction"):  # fmt: skip
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise CnnError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if not 0.0 <= self.gain_sigma < 0.5 or self.weight_decay < 0.0:
            raise CnnError("gain_sigma must be in [0, 0.5) and weight_decay >= 0")
        if self.map_weight < 0.0 or self.map_pos_weight <= 0.0 or self.map_cells_per_tile < 1:
            raise CnnError("map_weight must be >= 0, map_pos_weight > 0, map_cells_per_tile >= 1")
        if not 0.0 < self.validation_fraction < 1.0:
            raise CnnError(f"validation_fraction must be in (0, 1), got {self.validation_fraction}")
        if not (math.isfinite(self.learning_rate) and self.learning_rate > 0.0):
            raise CnnError(f"learning_rate must be > 0, got {self.learning_rate}")


@dataclass
class EpochRecord:
    epoch: int
    train_loss: float
    val_loss: float
    val_accuracy: float


@dataclass
class TrainResult:
    model: nn.Module
    mean_rgb: tuple[float, float, float]
    std_rgb: tuple[float, float, float]
    history: list[EpochRecord] = field(default_factory=list)
    #: rows: true class (0 no locust, 1 locust); columns: predicted class.
    confusion: np.ndarray = field(default_factory=lambda: np.zeros((2, 2), dtype=np.int64))
    val_probs: np.ndarray = field(default_factory=lambda: np.empty(0))
    val_labels: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.int64))

    def metrics(self) -> dict[str, Any]:
        return confusion_metrics(self.confusion)


def confusion_metrics(confusion: np.ndarray) -> dict[str, Any]:
    """Accuracy, false-positive and false-negative rates of a 2×2 confusion matrix."""
    tn, fp, fn, tp = (int(v) for v in confusion.ravel())
    total = tn + fp + fn + tp
    return {
        "accuracy": (tn + tp) / total if total else float("nan"),
        "fp_rate": fp / (tn + fp) if tn + fp else float("nan"),
        "fn_rate": fn / (fn + tp) if fn + tp else float("nan"),
        "confusion": [[tn, fp], [fn, tp]],
        "count": total,
    }


def check_dataset(images: Any, labels: Any, what: str = "training") -> None:
    """Uint8 tiles (N, 128, 128, 3) with one label in {0, 1} each; both classes unless
    ``what`` names a set added to others (``train``'s ``extra``)."""
    if not isinstance(images, np.ndarray) or images.dtype != np.uint8:
        raise CnnError(f"{what} images: expected a uint8 numpy array")
    if images.ndim != 4 or images.shape[1:] != (INPUT_PX, INPUT_PX, 3):
        raise CnnError(
            f"{what} images: expected (N, {INPUT_PX}, {INPUT_PX}, 3), got {images.shape}"
        )
    labels = np.asarray(labels)
    if labels.shape != (len(images),) or not np.isin(labels, (0, 1)).all():
        raise CnnError(f"{what} labels: expected one label in {{0, 1}} per image")
    if what == "training" and len(np.unique(labels)) < 2:
        raise CnnError("training labels: both classes must be present")


def split_indices(
    count: int, validation_fraction: float, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """A seeded random (train, validation) split of ``range(count)`` (thesis §5.5.2: 80:20)."""
    order = np.random.default_rng(seed).permutation(count)
    n_val = max(1, round(count * validation_fraction))
    return np.sort(order[n_val:]), np.sort(order[:n_val])


def jpeg_round_trip(
    images: np.ndarray,
    fraction: float,
    rng: np.random.Generator,
    quality: tuple[int, int] = (75, 95),
    full_chroma: bool = False,
) -> np.ndarray:
    """A copy of ``images`` with ``fraction`` of them JPEG-encoded and decoded (seeded);
    chroma subsampled 4:2:0 (OpenCV's default), or kept whole (4:4:4) if ``full_chroma``."""
    out = images.copy()
    for k in np.flatnonzero(rng.uniform(size=len(images)) < fraction):
        q = int(rng.integers(quality[0], quality[1] + 1))
        params = [cv2.IMWRITE_JPEG_QUALITY, q, *(FULL_CHROMA if full_chroma else ())]
        ok, buf = cv2.imencode(".jpg", images[k][:, :, ::-1], params)
        decoded = cv2.imdecode(buf, cv2.IMREAD_COLOR) if ok else None
        if decoded is not None:
            out[k] = decoded[:, :, ::-1]
    return out


def augment_tiles(tiles: np.ndarray, config: TrainConfig, rng: np.random.Generator) -> np.ndarray:
    """Copies of uint8 tiles as another camera might have taken them (seeded).

    In the camera's order: lens blur, exposure and white-balance gain, JPEG round trip.
    Every random number is drawn whether used or not, so each tile's draw is fixed.
    """
    n = len(tiles)
    blur = rng.uniform(size=n) < config.blur_fraction
    sigma = rng.uniform(0.3, 0.9, n)
    gain = rng.normal(1.0, config.gain_sigma, (n, 1)) * rng.normal(
        1.0, config.gain_sigma / 3.0, (n, 3)
    )
    jpeg = rng.uniform(size=n) < config.jpeg_fraction
    quality = rng.integers(70, 96, n)
    full_chroma = rng.uniform(size=n) < config.jpeg_full_chroma_fraction
    out = tiles.copy()
    for k in np.flatnonzero(blur):
        out[k] = cv2.GaussianBlur(out[k], (0, 0), float(sigma[k]))
    out = np.clip(out * gain[:, None, None, :].astype(np.float32) + 0.5, 0, 255).astype(np.uint8)
    for k in np.flatnonzero(jpeg):
        params = [cv2.IMWRITE_JPEG_QUALITY, int(quality[k])]
        if full_chroma[k]:
            params += FULL_CHROMA
        ok, buf = cv2.imencode(".jpg", out[k][:, :, ::-1], params)
        decoded = cv2.imdecode(buf, cv2.IMREAD_COLOR) if ok else None
        if decoded is not None:
            out[k] = decoded[:, :, ::-1]
    return out


def dihedral(x: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """Each tile of a batch (N, C, H, W) under one of the eight symmetries of the square."""
    return apply_dihedral(x, dihedral_ops(len(x), generator))


def dihedral_ops(count: int, generator: torch.Generator) -> torch.Tensor:
    """One of the eight symmetries of the square (0–7) per tile, drawn from ``generator``."""
    return torch.randint(0, 8, (count,), generator=generator)


def apply_dihedral(x: torch.Tensor, ops: torch.Tensor) -> torch.Tensor:
    """Tile k of (N, C, H, W) under symmetry ``ops[k]``: ``op % 4`` quarter turns, then a
    mirror if ``op >= 4``; tiles and their insect maps take the same ``ops``."""
    out = torch.empty_like(x)
    for op in range(8):
        mask = ops == op
        if bool(mask.any()):
            out[mask] = square_symmetry(x[mask], op)
    return out


def _evaluate(
    model: nn.Module, x_all: np.ndarray, y_all: np.ndarray, mean: Any, std: Any, batch: int
) -> tuple[float, np.ndarray]:
    model.eval()
    losses = []
    probs = []
    with torch.inference_mode():
        for start in range(0, len(x_all), batch):
            x = tiles_to_tensor(x_all[start : start + batch], mean, std)
            y = torch.from_numpy(y_all[start : start + batch])
            logits = model(x)
            losses.append(float(nn.functional.cross_entropy(logits, y, reduction="sum")))
            probs.append(torch.softmax(logits, 1)[:, 1].double().numpy())
    return sum(losses) / len(x_all), np.concatenate(probs)


def check_insect_maps(maps: Any, count: int) -> None:
    """Insect maps (N, 32, 32) int8 of ``sitl.world.tiles.insect_map``: 1, 0 or -1."""
    side = INPUT_PX // MAP_CELL_PX
    if not isinstance(maps, np.ndarray) or maps.shape != (count, side, side):
        shape = getattr(maps, "shape", None)
        raise CnnError(f"insect maps: expected ({count}, {side}, {side}), got {shape}")
    if not np.isin(maps, (-1, 0, 1)).all():
        raise CnnError("insect maps: values must be 1 (insect), 0 (none) or -1 (not scored)")


def insect_map_loss(
    score_map: torch.Tensor, maps: torch.Tensor, pos_weight: float, cells_per_tile: int = 10**9
) -> torch.Tensor:
    """Mean weighted binary cross-entropy of score logits (N, 1, h, w) against insect maps
    (N, 1, h, w; 1 insect, 0 none, -1 not scored) over the scored cells: an empty cell
    weighs 1, an insect cell ``pos_weight``, shared among a tile's insect cells beyond
    ``cells_per_tile`` of them."""
    scored = (maps >= 0).float()
    target = (maps > 0).float()
    per_tile = target.sum(dim=(1, 2, 3), keepdim=True)
    share = (cells_per_tile / per_tile.clamp(min=1.0)).clamp(max=1.0)
    weight = scored * (1.0 - target) + target * pos_weight * share
    loss = nn.functional.binary_cross_entropy_with_logits(
        score_map.float(), target, weight=weight, reduction="sum"
    )
    return loss / scored.sum().clamp(min=1.0)


def train(
    images: np.ndarray,
    labels: np.ndarray,
    config: TrainConfig = TrainConfig(),
    progress: bool = True,
    on_epoch: Callable[[EpochRecord], None] | None = None,
    insect_maps: np.ndarray | None = None,
    repeats: np.ndarray | None = None,
    extra: tuple[np.ndarray, np.ndarray, np.ndarray | None] | None = None,
) -> TrainResult:
    """Train a fresh network on uint8 tiles (N, 128, 128, 3) and labels (N,) in {0, 1};
    ``insect_maps`` (the tile set's) add the per-cell loss to networks with a score map;
    ``repeats`` (N,) ints >= 1: how many times each tile is drawn per epoch (a training
    tile's sampling weight; validation tiles count once); ``extra`` (images, labels,
    insect maps or None): more tiles for the training split only (drawn once an epoch;
    the validation split and so the threshold come from ``images`` alone)."""
    check_dataset(images, labels)
    labels = np.asarray(labels, dtype=np.int64)
    if insect_maps is not None:
        check_insect_maps(insect_maps, len(images))
    train_idx, val_idx = split_indices(len(images), config.validation_fraction, config.split_seed)
    x_train, y_train = images[train_idx], labels[train_idx]
    m_train = insect_maps[train_idx] if insect_maps is not None else None
    n_extra = 0
    if extra is not None:
        x_extra, y_extra, m_extra = extra
        check_dataset(x_extra, y_extra, "extra training")
        y_extra = np.asarray(y_extra, dtype=np.int64)
        if (m_extra is None) != (m_train is None):
            raise CnnError("extra training tiles: insect maps for both sets or for neither")
        if m_extra is not None:
            check_insect_maps(m_extra, len(x_extra))
            m_train = np.concatenate([m_train, m_extra])  # type: ignore[list-item]
        x_train = np.concatenate([x_train, x_extra])
        y_train = np.concatenate([y_train, y_extra])
        n_extra = len(x_extra)
    draws = None
    if repeats is not None:
        repeats = np.asarray(repeats)
        if repeats.shape != (len(images),) or (repeats < 1).any():
            raise CnnError("repeats: expected one integer >= 1 per image")
        per_tile = np.concatenate([repeats[train_idx], np.ones(n_extra, dtype=np.int64)])
        draws = np.repeat(np.arange(len(x_train)), per_tile.astype(np.int64))
    rng = np.random.default_rng([config.torch_seed, config.split_seed, 0x1BE6])
    x_val, y_val = images[val_idx], labels[val_idx]
    mean = tuple(float(v) for v in x_train.reshape(-1, 3).mean(0) / 255.0)
    std = tuple(float(v) for v in x_train.reshape(-1, 3).std(0) / 255.0 + 1e-3)

    previous_threads = torch.get_num_threads()
    previous_deterministic = torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(config.threads)
    torch.use_deterministic_algorithms(True, warn_only=True)
    try:
        torch.manual_seed(config.torch_seed)
        generator = torch.Generator().manual_seed(config.torch_seed)
        model = build_model(config.architecture).to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        optimiser = torch.optim.AdamW(
            model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay
        )
        per_epoch = len(x_train) if draws is None else len(draws)
        steps = config.epochs * math.ceil(per_epoch / config.batch_size)
        floor = config.final_lr_fraction
        schedule = torch.optim.lr_scheduler.LambdaLR(
            optimiser,
            lambda step: floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * step / steps)),
        )
        bf16 = config.precision == "bfloat16"
        score_map = getattr(model, "score_map", None)
        pool = getattr(model, "pool", None)
        use_maps = m_train is not None and config.map_weight > 0 and callable(score_map)
        result = TrainResult(model, mean, std)  # type: ignore[arg-type]
        for epoch in range(1, config.epochs + 1):
            model.train()
            order = torch.randperm(per_epoch, generator=generator).numpy()
            if draws is not None:
                order = draws[order]
            total, seen = 0.0, 0
            batches = range(0, len(order), config.batch_size)
            bar = tqdm(
                batches,
                desc=f"epoch {epoch}/{config.epochs}",
                disable=not progress,
                unit="batch",
                leave=False,
            )
            for start in bar:
                idx = order[start : start + config.batch_size]
                batch = augment_tiles(x_train[idx], config, rng) if config.augment else x_train[idx]
                x = tiles_to_tensor(batch, mean, std)
                maps = torch.from_numpy(m_train[idx])[:, None] if use_maps else None  # type: ignore[index]
                if config.augment:
                    ops = dihedral_ops(len(x), generator)
                    x = apply_dihedral(x, ops)
                    maps = apply_dihedral(maps, ops) if maps is not None else None
                y = torch.from_numpy(y_train[idx])
                optimiser.zero_grad()
                with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                    if maps is not None:
                        scores = score_map(x)  # type: ignore[misc]
                        logits = pool(scores)  # type: ignore[misc]
                    else:
                        logits = model(x)
                tile_loss = nn.functional.cross_entropy(logits.float(), y)
                loss = tile_loss
                if maps is not None:
                    loss = loss + config.map_weight * insect_map_loss(
                        scores, maps, config.map_pos_weight, config.map_cells_per_tile
                    )
                loss.backward()
                optimiser.step()
                schedule.step()
                # The tile loss alone, comparable with the validation loss.
                total += float(tile_loss.detach()) * len(idx)
                seen += len(idx)
                bar.set_postfix(loss=f"{total / seen:.4f}")
            val_loss, val_probs = _evaluate(model, x_val, y_val, mean, std, 64)
            record = EpochRecord(
                epoch, total / seen, val_loss, float(((val_probs >= 0.5) == y_val).mean())
            )
            result.history.append(record)
            if on_epoch is not None:
                on_epoch(record)
        result.val_probs = val_probs
        result.val_labels = y_val
        result.confusion = confusion_matrix(y_val, val_probs >= 0.5)
    finally:
        torch.set_num_threads(previous_threads)
        torch.use_deterministic_algorithms(previous_deterministic)
    model.eval()
    return result


def confusion_matrix(labels: np.ndarray, predicted: np.ndarray) -> np.ndarray:
    """2×2 counts, rows true class, columns predicted class."""
    out = np.zeros((2, 2), dtype=np.int64)
    np.add.at(out, (np.asarray(labels, dtype=np.int64), np.asarray(predicted, dtype=np.int64)), 1)
    return out


def fp16_effect(result: TrainResult, x_val: np.ndarray) -> dict[str, float]:
    """How much float16 storage changes validation predictions (max |Δp|, flipped share)."""
    half = build_model_like(result.model)
    half.load_state_dict({k: v.half().float() for k, v in result.model.state_dict().items()})
    meta = WeightsMetadata("", INPUT_PX, result.mean_rgb, result.std_rgb, "float16", "")
    full = Classifier(result.model, meta, "<float32>").predict_tiles(x_val)
    rounded = Classifier(half, meta, "<float16>").predict_tiles(x_val)
    return {
        "max_abs_prob_change": float(np.max(np.abs(full - rounded))) if len(full) else 0.0,
        "flipped_fraction": float(np.mean((full >= 0.5) != (rounded >= 0.5))) if len(full) else 0.0,
    }


def build_model_like(model: nn.Module) -> nn.Module:
    clone = type(model)()
    clone.eval()
    return clone


#: The decision thresholds ``choose_threshold`` considers.
THRESHOLDS = tuple(round(0.05 * k, 2) for k in range(2, 20))


def choose_threshold(
    probs: np.ndarray | list[np.ndarray], labels: np.ndarray, max_fp_rate: float = 0.01
) -> float:
    """The threshold of ``THRESHOLDS`` (0.10 … 0.95) with the best mean accuracy over the
    probability sets ``probs`` (e.g. raw and JPEG-round-tripped validation tiles) among
    those whose false-positive rate is at most ``max_fp_rate`` on every set (else 0.95);
    ties go to the higher threshold."""
    sets = [probs] if isinstance(probs, np.ndarray) else list(probs)
    y = np.asarray(labels) == 1
    best, best_accuracy = 0.95, -1.0
    for threshold in THRESHOLDS:
        fp = [float(np.mean(p[~y] >= threshold)) if (~y).any() else 0.0 for p in sets]
        accuracy = float(np.mean([np.mean((p >= threshold) == y) for p in sets]))
        if max(fp) <= max_fp_rate and accuracy >= best_accuracy:
            best, best_accuracy = threshold, accuracy
    return best


def save_result(
    result: TrainResult,
    weights_path: Path,
    config: TrainConfig,
    data: dict[str, Any],
    x_val: np.ndarray,
) -> WeightsMetadata:
    """Weights (float16 if that flips no validation decision) with metadata."""
    effect = fp16_effect(result, x_val)
    storage = "float16" if effect["flipped_fraction"] == 0.0 else "float32"
    validation = result.metrics()
    validation["fp16_storage_effect"] = effect
    validation["history"] = [asdict(h) for h in result.history]
    # The survey camera stores JPEGs: the threshold must hold on them too (a threshold
    # chosen on raw tiles alone gave the thesis CNN 5.9 % false positives on JPEG tiles).
    meta = WeightsMetadata("", INPUT_PX, result.mean_rgb, result.std_rgb, "float32", "")
    quality = (JPEG_QUALITY, JPEG_QUALITY)
    jpeg = jpeg_round_trip(x_val, 1.0, np.random.default_rng(0), quality, full_chroma=True)
    jpeg_probs = Classifier(result.model, meta, "<jpeg>").predict_tiles(jpeg)
    threshold = choose_threshold([result.val_probs, jpeg_probs], result.val_labels)
    validation["at_decision_threshold"] = confusion_metrics(
        confusion_matrix(result.val_labels, result.val_probs >= threshold)
    )
    validation["jpeg_at_decision_threshold"] = confusion_metrics(
        confusion_matrix(result.val_labels, jpeg_probs >= threshold)
    )
    training = {"config": asdict(config), "data": data, "torch_version": torch.__version__}
    return save_weights(
        result.model,
        weights_path,
        architecture=config.architecture,
        mean_rgb=result.mean_rgb,
        std_rgb=result.std_rgb,
        training=training,
        validation=validation,
        storage_dtype=storage,
        decision_threshold=threshold,
    )


def plot_loss_curve(history: list[EpochRecord], path: Path) -> None:
    """Training and validation loss per epoch (thesis Figure 5.20)."""
    fig = Figure(figsize=(6, 4), dpi=100)
    ax = fig.add_subplot()
    epochs = [h.epoch for h in history]
    ax.plot(epochs, [h.train_loss for h in history], "o-", label="training")
    ax.plot(epochs, [h.val_loss for h in history], "s-", label="validation")
    ax.set_xlabel("epoch")
    ax.set_ylabel("cross-entropy loss")
    ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title("Locust CNN training loss")
    fig.tight_layout()
    fig.savefig(path)


def plot_confusion(confusion: np.ndarray, path: Path) -> None:
    """The validation confusion matrix (thesis Figure 5.21)."""
    fig = Figure(figsize=(4.5, 4), dpi=100)
    ax = fig.add_subplot()
    ax.imshow(confusion, cmap="Blues")
    names = ["no locust", "locust"]
    ax.set_xticks([0, 1], names)
    ax.set_yticks([0, 1], names)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    peak = confusion.max() if confusion.size else 0
    for (i, j), value in np.ndenumerate(confusion):
        colour = "white" if value > peak / 2 else "black"
        ax.text(j, i, str(value), ha="center", va="center", color=colour, fontsize=14)
    metrics = confusion_metrics(confusion)
    ax.set_title(f"Validation: accuracy {100 * metrics['accuracy']:.1f} %")
    fig.tight_layout()
    fig.savefig(path)
