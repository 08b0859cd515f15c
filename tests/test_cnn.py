"""The thesis CNN (§5.5.3) and its training loop (§5.5.4)."""

import json

import numpy as np
import pytest
import torch

from mission.classifier import Classifier, tiles_to_tensor
from mission.cnn import (
    FEATURE_CHUNK,
    INPUT_PX,
    ThesisCNN,
    build_model,
    max_pool2,
    multiply_adds_per_tile,
)
from mission.errors import CnnError, WeightsError
from mission.training import (
    TrainConfig,
    apply_dihedral,
    augment_tiles,
    choose_threshold,
    confusion_matrix,
    confusion_metrics,
    dihedral,
    dihedral_ops,
    insect_map_loss,
    plot_confusion,
    plot_loss_curve,
    save_result,
    split_indices,
    train,
)


def toy_tiles(count: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Sand-coloured noise; positives carry a few dark elongated 'insects'."""
    images, labels, _ = toy_tiles_and_maps(count, seed)
    return images, labels


def toy_tiles_and_maps(count: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``toy_tiles`` with insect maps (1 at each insect's centre cell, -1 around it)."""
    rng = np.random.default_rng(seed)
    images = rng.normal((200, 170, 120), 8, (count, INPUT_PX, INPUT_PX, 3))
    labels = np.arange(count) % 2
    maps = np.zeros((count, INPUT_PX // 4, INPUT_PX // 4), dtype=np.int8)
    for k in np.flatnonzero(labels):
        for _ in range(40):
            v, u = rng.integers(4, INPUT_PX - 12, 2)
            images[k, v : v + 3, u : u + 9] = (90, 40, 50)
            maps[k, v // 4 : (v + 3) // 4 + 1, u // 4 : (u + 9) // 4 + 1] = -1
            maps[k, (v + 1) // 4, (u + 4) // 4] = 1
    return np.clip(images, 0, 255).astype(np.uint8), labels, maps


def test_layers_are_the_thesis_ones():
    model = ThesisCNN()
    assert (model.conv1.in_channels, model.conv1.out_channels) == (3, 16)
    assert (model.conv2.in_channels, model.conv2.out_channels) == (16, 32)
    assert model.conv1.kernel_size == model.conv2.kernel_size == (3, 3)
    assert model.conv1.padding == model.conv2.padding == (1, 1)
    assert (model.fc1.in_features, model.fc1.out_features) == (32 * 32 * 32, 128)
    assert (model.fc2.in_features, model.fc2.out_features) == (128, 2)
    assert model(torch.zeros(3, 3, INPUT_PX, INPUT_PX)).shape == (3, 2)


def test_multiply_adds_match_the_brief():
    macs = multiply_adds_per_tile(ThesisCNN())
    # "about 26 M multiply-adds per tile" are the two convolutions; the dense layer adds 4.2 M.
    assert macs["conv1"] + macs["conv2"] == 128 * 128 * 16 * 27 + 64 * 64 * 32 * 144
    assert 25.5e6 < macs["conv1"] + macs["conv2"] < 26.5e6
    assert macs["fc1"] == 32768 * 128


def test_fcn_stem_runs_conv0_at_full_resolution_and_fuses():
    torch.manual_seed(2)
    model = build_model("locust_fcn_stem")
    macs = multiply_adds_per_tile(model)
    assert macs["conv0"] == 128 * 128 * 16 * 27 and macs["conv1"] == 128 * 128 * 24 * 144
    assert macs["total"] == 101_482_496
    model.train()(torch.randn(8, 3, INPUT_PX, INPUT_PX))  # batch-norm statistics not trivial
    model.eval()
    x = torch.randn(3, 3, INPUT_PX, INPUT_PX)
    with torch.no_grad():
        assert model.score_map(x).shape == (3, 1, INPUT_PX // 4, INPUT_PX // 4)
        assert torch.allclose(model.fused()(x), model(x), atol=1e-5)


def test_fcn_count_scores_a_tile_by_its_four_highest_cells():
    torch.manual_seed(4)
    model = build_model("locust_fcn_count").eval()
    x = torch.randn(3, 3, INPUT_PX, INPUT_PX)
    with torch.no_grad():
        cells = model.score_map(x).flatten(1)
        want = cells.sort(dim=1, descending=True).values[:, :4].mean(1)
        logits = model(x)
    assert torch.allclose(logits[:, 1], want, atol=1e-6) and torch.all(logits[:, 0] == 0)
    one = torch.full((1, 1, 32, 32), -5.0)
    one[0, 0, 3, 3] = 5.0  # one strong cell (a lone twig) against four
    four = one.clone()
    four[0, 0, 10:12, 10:12] = 5.0
    assert model.pool(one)[0, 1] < 0 < model.pool(four)[0, 1]


def test_pooling_before_relu_is_the_thesis_order():
    torch.manual_seed(3)
    model = ThesisCNN().eval()
    x = torch.randn(4, 3, INPUT_PX, INPUT_PX)
    with torch.no_grad():
        h = torch.max_pool2d(torch.relu(model.conv1(x)), 2)
        h = torch.max_pool2d(torch.relu(model.conv2(h)), 2)
        reference = model.fc2(torch.relu(model.fc1(h.flatten(1))))
        assert torch.allclose(model(x), reference, atol=1e-6)


def test_unknown_architecture_is_refused():
    with pytest.raises(WeightsError, match="unknown architecture 'resnet'"):
        build_model("resnet")


def test_split_is_seeded_disjoint_and_80_20():
    train_idx, val_idx = split_indices(100, 0.2, seed=4)
    assert len(val_idx) == 20 and len(train_idx) == 80
    assert not set(train_idx) & set(val_idx)
    assert np.array_equal(split_indices(100, 0.2, seed=4)[1], val_idx)
    assert not np.array_equal(split_indices(100, 0.2, seed=5)[1], val_idx)


def test_confusion_metrics():
    cm = confusion_matrix(np.array([0, 0, 0, 1, 1]), np.array([0, 1, 0, 1, 0]))
    assert cm.tolist() == [[2, 1], [1, 1]]
    m = confusion_metrics(cm)
    assert m["accuracy"] == pytest.approx(3 / 5)
    assert m["fp_rate"] == pytest.approx(1 / 3)
    assert m["fn_rate"] == pytest.approx(1 / 2)


def test_training_is_deterministic_and_learns():
    images, labels = toy_tiles(48)
    config = TrainConfig(epochs=2, batch_size=8, jpeg_fraction=0.5)
    a = train(images, labels, config, progress=False)
    b = train(images, labels, config, progress=False)
    for (name, ta), tb in zip(a.model.state_dict().items(), b.model.state_dict().values(),
                              strict=True):  # fmt: skip
        assert torch.equal(ta, tb), name
    assert [h.train_loss for h in a.history] == [h.train_loss for h in b.history]
    assert a.history[-1].train_loss < a.history[0].train_loss
    assert a.history[-1].val_accuracy >= 0.8
    assert a.confusion.sum() == round(0.2 * 48)


def test_bad_training_data_is_refused():
    images, labels = toy_tiles(8)
    with pytest.raises(CnnError, match="uint8"):
        train(images.astype(float), labels, progress=False)
    with pytest.raises(CnnError, match="expected"):
        train(images[:, :64], labels, progress=False)
    with pytest.raises(CnnError, match="both classes"):
        train(images, np.zeros(8, dtype=np.int64), progress=False)
    with pytest.raises(CnnError, match="one label"):
        train(images, labels[:5], progress=False)
    with pytest.raises(CnnError, match="validation_fraction"):
        TrainConfig(validation_fraction=1.0)


def test_saved_weights_carry_metadata_and_reload(tmp_path):
    images, labels = toy_tiles(24, seed=1)
    config = TrainConfig(epochs=1, batch_size=16)
    result = train(images, labels, config, progress=False)
    _, val_idx = split_indices(24, config.validation_fraction, config.split_seed)
    meta = save_result(result, tmp_path / "w.pt", config, {"seed": 77}, images[val_idx])
    raw = json.loads((tmp_path / "w.json").read_text())
    assert raw["architecture"] == "thesis_cnn" and raw["input_px"] == 128
    assert raw["training"]["data"]["seed"] == 77
    assert raw["training"]["config"]["learning_rate"] == 1e-3
    assert set(raw["validation"]) >= {"accuracy", "fp_rate", "confusion", "fp16_storage_effect"}
    loaded = Classifier.load(tmp_path / "w.pt")
    assert loaded.metadata.storage_dtype == meta.storage_dtype
    fresh = Classifier(result.model, loaded.metadata, "memory").predict_tiles(images)
    assert np.abs(loaded.predict_tiles(images) - fresh).max() < 5e-3
    plot_loss_curve(result.history, tmp_path / "loss.png")
    plot_confusion(result.confusion, tmp_path / "cm.png")
    for name in ("loss.png", "cm.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_channels_last_pool_is_max_pool2d():
    x = torch.randn(3, 16, 10, 12).contiguous(memory_format=torch.channels_last)
    pooled = max_pool2(x)
    assert torch.equal(pooled, torch.max_pool2d(x, 2))
    assert pooled.is_contiguous(memory_format=torch.channels_last)
    odd = torch.randn(2, 4, 7, 6)
    assert torch.equal(max_pool2(odd), torch.max_pool2d(odd, 2))


@pytest.mark.parametrize(
    "architecture", ["thesis_cnn", "locust_fcn", "locust_fcn_stem", "locust_fcn_count"]
)
def test_chunked_inference_gives_the_training_function(architecture):
    torch.manual_seed(5)
    model = build_model(architecture).eval().to(memory_format=torch.channels_last)
    x = torch.randn(FEATURE_CHUNK * 2 + 1, 3, INPUT_PX, INPUT_PX)
    x = x.contiguous(memory_format=torch.channels_last)
    with torch.no_grad():
        chunked = model(x)
    whole = model(x).detach()  # autograd on: one pass over the batch, no chunks
    assert torch.allclose(chunked, whole, atol=1e-5)


def test_augmentation_is_seeded_and_keeps_the_tiles():
    images, _ = toy_tiles(6)
    config = TrainConfig(jpeg_fraction=0.5, blur_fraction=0.5)
    a = augment_tiles(images, config, np.random.default_rng(3))
    b = augment_tiles(images, config, np.random.default_rng(3))
    assert a.dtype == np.uint8 and a.shape == images.shape and np.array_equal(a, b)
    assert not np.array_equal(a, images)
    plain = TrainConfig(jpeg_fraction=0.0, blur_fraction=0.0, gain_sigma=0.0)
    assert np.array_equal(augment_tiles(images, plain, np.random.default_rng(3)), images)
    x = torch.from_numpy(images).permute(0, 3, 1, 2).float()
    turned = dihedral(x, torch.Generator().manual_seed(1))
    assert torch.equal(turned.sum(dim=(1, 2, 3)), x.sum(dim=(1, 2, 3)))
    with pytest.raises(CnnError, match="precision"):
        TrainConfig(precision="float8")
    with pytest.raises(CnnError, match="jpeg_fraction"):
        TrainConfig(jpeg_fraction=1.5)


def test_training_on_insect_maps_is_deterministic_and_learns_where():
    images, labels, maps = toy_tiles_and_maps(48)
    config = TrainConfig(architecture="locust_fcn", epochs=3, batch_size=8)
    a = train(images, labels, config, progress=False, insect_maps=maps)
    b = train(images, labels, config, progress=False, insect_maps=maps)
    for (name, ta), tb in zip(a.model.state_dict().items(), b.model.state_dict().values(),
                              strict=True):  # fmt: skip
        assert torch.equal(ta, tb), name
    plain = train(images, labels, config, progress=False)
    assert not torch.equal(plain.model.score.weight, a.model.score.weight)
    # The score map is higher on the insects' cells than on empty ground.
    with torch.no_grad():
        x = tiles_to_tensor(images[labels == 1][:4], a.mean_rgb, a.std_rgb)
        s = a.model.score_map(x)[:, 0].numpy()
    m = maps[labels == 1][:4]
    assert np.median(s[m == 1]) > np.percentile(s[m == 0], 90)
    with pytest.raises(CnnError, match="insect maps"):
        train(images, labels, config, progress=False, insect_maps=maps[:, :16])


def test_insect_map_loss_counts_only_scored_cells():
    maps = torch.tensor([[[[1, 0], [-1, 0]]]], dtype=torch.int8)
    scores = torch.tensor([[[[0.0, 0.0], [50.0, 0.0]]]])
    log2 = float(np.log(2.0))
    # Three scored cells at logit 0 (the ignored one is wrong by 50): (4·ln2 + 2·ln2) / 3.
    assert float(insect_map_loss(scores, maps, 4.0)) == pytest.approx(2 * log2)
    assert float(insect_map_loss(scores, maps, 1.0)) == pytest.approx(log2)


def test_insect_maps_turn_with_their_tiles():
    x = torch.arange(2 * 1 * 8 * 8, dtype=torch.float32).view(2, 1, 8, 8)
    ops = dihedral_ops(2, torch.Generator().manual_seed(4))
    maps = x[:, :, ::4, ::4].clone()  # cell (i, j) holds pixel (4i, 4j): turns alike
    turned, turned_maps = apply_dihedral(x, ops), apply_dihedral(maps, ops)
    for k in range(2):
        for value in maps[k].flatten():
            i, j = (int(t) for t in torch.nonzero(turned[k, 0] == value)[0])
            ci, cj = (int(t) for t in torch.nonzero(turned_maps[k, 0] == value)[0])
            assert (i // 4, j // 4) == (ci, cj) or (i % 4, j % 4) != (0, 0)


def test_threshold_keeps_false_positives_on_raw_and_jpeg_tiles():
    labels = np.array([0] * 100 + [1] * 100)
    raw = np.concatenate([np.full(100, 0.05), np.linspace(0.2, 1.0, 100)])
    jpeg = raw.copy()
    jpeg[:5] = 0.42  # JPEG block edges fool the network on five empty tiles
    assert choose_threshold(raw, labels) == 0.2  # 0.10-0.20 tie at 100 %: the highest
    assert choose_threshold([raw, jpeg], labels) == 0.45
    assert choose_threshold([raw, np.ones(200)], labels) == 0.95  # nothing holds: the top


def test_repeats_draw_tiles_more_often_and_ones_change_nothing():
    images, labels = toy_tiles(24)
    config = TrainConfig(epochs=1, batch_size=8, augment=False)
    plain = train(images, labels, config, progress=False)
    ones = train(images, labels, config, progress=False, repeats=np.ones(24, dtype=np.int64))
    for ta, tb in zip(plain.model.state_dict().values(), ones.model.state_dict().values(),
                      strict=True):  # fmt: skip
        assert torch.equal(ta, tb)
    more = train(images, labels, config, progress=False, repeats=np.where(labels == 1, 3, 1))
    assert not torch.equal(more.model.fc2.weight, plain.model.fc2.weight)
    with pytest.raises(CnnError, match="repeats"):
        train(images, labels, config, progress=False, repeats=np.zeros(24, dtype=np.int64))
    with pytest.raises(CnnError, match="solitary_repeat"):
        TrainConfig(solitary_repeat=0)


def test_extra_tiles_join_the_training_split_only():
    images, labels = toy_tiles(24)
    more_images, more_labels = toy_tiles(8)
    config = TrainConfig(epochs=1, batch_size=8, augment=False)
    plain = train(images, labels, config, progress=False)
    extra = train(images, labels, config, progress=False, extra=(more_images, more_labels, None))
    assert np.array_equal(extra.val_labels, plain.val_labels)  # the same validation tiles
    assert extra.confusion.sum() == plain.confusion.sum() == 5
    assert not torch.equal(extra.model.fc2.weight, plain.model.fc2.weight)
    both = train(images, labels, config, progress=False, repeats=np.where(labels == 1, 2, 1),
                 extra=(more_images, more_labels, None))  # fmt: skip
    assert not torch.equal(both.model.fc2.weight, extra.model.fc2.weight)
    maps = np.zeros((8, 32, 32), dtype=np.int8)
    with pytest.raises(CnnError, match="insect maps"):
        train(images, labels, config, progress=False, extra=(more_images, more_labels, maps))
    with pytest.raises(CnnError, match="extra training labels"):
        train(images, labels, config, progress=False, extra=(more_images, more_labels[:3], None))
