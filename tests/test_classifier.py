"""Loading and checking weights, preprocessing images, batched inference, bad input."""

import json
import shutil

import cv2
import numpy as np
import pytest
import torch

from mission.classifier import Classifier, load_image, resize_to_input
from mission.cnn import ARCHITECTURES, ThesisCNN
from mission.errors import CnnError, ImageError, WeightsError
from mission.weights_catalog import (
    ARCHITECTURE_NAMES,
    DEFAULT_WEIGHTS,
    FCN_WEIGHTS,
    THESIS_WEIGHTS,
)
from sitl.world import render_tiles


@pytest.fixture(scope="module", params=["thesis_cnn", "locust_fcn", "locust_fcn_count"])
def shipped(request):
    return Classifier.load(THESIS_WEIGHTS.with_name(request.param + ".pt"))


@pytest.fixture(scope="module")
def held_out():
    # Tile seed 4242: disjoint from the training seed (1) and the benchmark's (9001).
    return render_tiles(4242, 96)


@pytest.mark.parametrize("weights", [THESIS_WEIGHTS, FCN_WEIGHTS, DEFAULT_WEIGHTS])
def test_shipped_weights_are_small_and_described(weights):
    assert weights.stat().st_size < 10e6
    meta = json.loads(weights.with_suffix(".json").read_text())
    assert meta["architecture"] == weights.stem and meta["input_px"] == 128
    assert meta["training"]["data"]["seed"] == 1
    assert meta["validation"]["accuracy"] > 0.7
    # The threshold keeps validation false positives at or under 1 % on the raw tiles and
    # on the camera's JPEGs, else it is the grid's top, 0.95 (training.choose_threshold).
    at = meta["validation"]["at_decision_threshold"]
    jpeg = meta["validation"]["jpeg_at_decision_threshold"]
    assert max(at["fp_rate"], jpeg["fp_rate"]) <= 0.01 or meta["decision_threshold"] == 0.95
    # fp16 storage was accepted only because it flipped no validation decision.
    if meta["storage_dtype"] == "float16":
        assert meta["validation"]["fp16_storage_effect"]["flipped_fraction"] == 0.0
    loaded = Classifier.load(weights)
    assert (
        type(loaded.model).__name__
        == {
            "thesis_cnn": "ThesisCNN",
            "locust_fcn": "LocustFCN",
            "locust_fcn_count": "LocustFCNCount",
        }[weights.stem]
    )


def test_shipped_weights_classify_held_out_tiles(shipped, held_out):
    probs = shipped.predict_tiles(held_out.images)
    assert probs.shape == (len(held_out),)
    assert np.all((probs >= 0) & (probs <= 1))
    detected = probs >= shipped.metadata.decision_threshold
    positive = held_out.labels == 1
    # Solitarious insects alone in a tile (2–8 px, camouflaged) are mostly missed by the
    # thesis network (docs/detection.md); bands and swarms, and empty ground, are not.
    gregarious = positive & (held_out.phase == "gregarious")
    assert np.mean(detected[gregarious]) >= 0.8
    assert np.mean(detected[~positive]) <= 0.05


def test_batching_does_not_change_results(shipped, held_out):
    one = shipped.predict_tiles(held_out.images, batch=1)
    many = shipped.predict_tiles(held_out.images, batch=32)
    assert np.allclose(one, many, atol=1e-5)


def test_symmetries_average_the_log_odds_of_the_turned_and_mirrored_tiles(shipped, held_out):
    tiles = held_out.images[:12]

    def log_odds(images):
        p = shipped.predict_tiles(np.ascontiguousarray(images))
        with np.errstate(divide="ignore"):
            return np.log(p / (1.0 - p))

    turned = [np.rot90(tiles, k, axes=(1, 2)) for k in (0, 2, 1, 3)]
    views = {1: turned[:1], 2: turned[:2], 4: turned, 8: turned + [v[:, :, ::-1] for v in turned]}
    expected = {n: np.mean([log_odds(v) for v in vs], axis=0) for n, vs in views.items()}
    try:
        for n, want in expected.items():
            shipped.symmetries = n
            # Compared as probabilities: a float32 probability saturates at 1 past ~17.
            assert np.allclose(shipped.predict_tiles(tiles), 1 / (1 + np.exp(-want)), atol=1e-4), n
        assert not np.allclose(expected[8], expected[1], atol=1e-2)  # the views do differ
        shipped.symmetries = 3
        with pytest.raises(CnnError, match="symmetries must be one of"):
            shipped.predict_tiles(tiles)
    finally:
        shipped.symmetries = 1


def test_any_image_size_is_resized_as_in_training(shipped, held_out, tmp_path):
    tile = held_out.images[int(np.argmax(held_out.labels))]
    big = cv2.resize(tile, (512, 512), interpolation=cv2.INTER_NEAREST)
    assert np.array_equal(resize_to_input(big), tile)  # area filter undoes a 4× blow-up
    path = tmp_path / "big.png"
    cv2.imwrite(str(path), big[:, :, ::-1])
    assert np.array_equal(load_image(path), big)  # RGB order survives the round trip
    p_big = shipped.predict_images([load_image(path)])[0]
    assert p_big == pytest.approx(shipped.predict_tiles(tile[None])[0], abs=1e-6)
    wide = shipped.predict_images([np.zeros((50, 300, 3), np.uint8)])
    assert wide.shape == (1,)


def test_bad_images_raise_clear_errors(tmp_path):
    (tmp_path / "notes.txt").write_text("not an image at all")
    (tmp_path / "empty.png").write_bytes(b"")
    _, png = cv2.imencode(".png", np.zeros((64, 64, 3), np.uint8))
    (tmp_path / "cut.png").write_bytes(png.tobytes()[:40])
    cv2.imwrite(str(tmp_path / "tiny.png"), np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(ImageError, match="no such image"):
        load_image(tmp_path / "missing.jpg")
    with pytest.raises(ImageError, match=r"notes\.txt: not a readable image"):
        load_image(tmp_path / "notes.txt")
    with pytest.raises(ImageError, match="empty file"):
        load_image(tmp_path / "empty.png")
    with pytest.raises(ImageError, match=r"cut\.png: not a readable image"):
        load_image(tmp_path / "cut.png")
    with pytest.raises(ImageError, match="at least 8 px"):
        load_image(tmp_path / "tiny.png")


def test_wrong_tile_batches_are_refused(shipped):
    with pytest.raises(CnnError, match=r"\(N, 128, 128, 3\)"):
        shipped.predict_tiles(np.zeros((2, 64, 64, 3), np.uint8))
    with pytest.raises(CnnError, match="uint8"):
        shipped.predict_tiles(np.zeros((2, 128, 128, 3), np.float32))
    with pytest.raises(ImageError, match="RGB"):
        shipped.predict_images([np.zeros((128, 128), np.uint8)])


def copy_weights(tmp_path):
    pt = tmp_path / "w.pt"
    shutil.copy(THESIS_WEIGHTS, pt)
    shutil.copy(THESIS_WEIGHTS.with_suffix(".json"), tmp_path / "w.json")
    return pt


def test_missing_weights_or_metadata(tmp_path):
    with pytest.raises(WeightsError, match="weights file missing"):
        Classifier.load(tmp_path / "none.pt")
    pt = copy_weights(tmp_path)
    (tmp_path / "w.json").unlink()
    with pytest.raises(WeightsError, match="metadata missing"):
        Classifier.load(pt)


def test_tampered_or_corrupt_weights(tmp_path):
    pt = copy_weights(tmp_path)
    data = bytearray(pt.read_bytes())
    data[len(data) // 2] ^= 0xFF
    pt.write_bytes(bytes(data))
    with pytest.raises(WeightsError, match="do not match their metadata"):
        Classifier.load(pt)
    pt.write_bytes(b"garbage")
    meta = json.loads((tmp_path / "w.json").read_text())
    import hashlib

    meta["weights_sha256"] = hashlib.sha256(b"garbage").hexdigest()
    (tmp_path / "w.json").write_text(json.dumps(meta))
    with pytest.raises(WeightsError, match="unreadable weights file"):
        Classifier.load(pt)
    (tmp_path / "w.json").write_text("{not json")
    with pytest.raises(WeightsError, match="unreadable weights metadata"):
        Classifier.load(pt)


def test_weights_of_another_shape_are_refused(tmp_path):
    import hashlib

    pt = copy_weights(tmp_path)
    state = ThesisCNN().state_dict()
    state["fc1.weight"] = torch.zeros(64, 32768)
    torch.save(state, pt)
    meta = json.loads((tmp_path / "w.json").read_text())
    meta["weights_sha256"] = hashlib.sha256(pt.read_bytes()).hexdigest()
    (tmp_path / "w.json").write_text(json.dumps(meta))
    with pytest.raises(WeightsError, match=r"'fc1.weight' has shape \(64, 32768\)"):
        Classifier.load(pt)
    meta["architecture"] = "locust_fcn"
    (tmp_path / "w.json").write_text(json.dumps(meta))
    with pytest.raises(WeightsError, match="does not match architecture 'locust_fcn'"):
        Classifier.load(pt)
    meta["architecture"] = "vgg16"
    (tmp_path / "w.json").write_text(json.dumps(meta))
    with pytest.raises(WeightsError, match="unknown architecture 'vgg16'"):
        Classifier.load(pt)
    meta["architecture"], meta["input_px"] = "thesis_cnn", 224
    (tmp_path / "w.json").write_text(json.dumps(meta))
    with pytest.raises(WeightsError, match="input_px 224"):
        Classifier.load(pt)


def test_the_torch_free_catalogue_names_the_networks_cnn_builds():
    assert sorted(ARCHITECTURE_NAMES) == sorted(ARCHITECTURES)
    assert DEFAULT_WEIGHTS.exists() and THESIS_WEIGHTS.exists()
