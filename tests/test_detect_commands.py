"""`mission train`, `mission classify`, `mission detect`: outputs, JSON lines, bad input."""

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from flightstack.camera import DEFAULT_CAMERA
from flightstack.geodetic import ned_to_geodetic
from mission.__main__ import main
from sitl.world import CaptureRecord, PatchSpec, generate_world, render_frame, render_tiles
from sitl.world.capture import camera_dict, write_capture


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def tile_files(tmp_path_factory):
    tiles = render_tiles(5151, 8)
    folder = tmp_path_factory.mktemp("tiles")
    paths = []
    for k, (img, label) in enumerate(zip(tiles.images, tiles.labels, strict=True)):
        path = folder / f"tile_{k}_{label}.png"
        cv2.imwrite(str(path), img[:, :, ::-1])
        paths.append(path)
    return paths


def test_the_mission_command_line_loads_without_torch():
    # Every `mission` command builds the whole parser; torch loads only for a job that needs it.
    code = "import sys, mission.__main__; sys.exit('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], timeout=120).returncode == 0


def test_classify_json_lines(capsys, tile_files):
    code, out, err = run(capsys, "classify", *map(str, tile_files), "--json")
    assert code == 0, err
    lines = [json.loads(line) for line in out.strip().splitlines()]
    assert [line["path"] for line in lines] == [str(p) for p in tile_files]
    assert all(0.0 <= line["locust_prob"] <= 1.0 for line in lines)


def test_classify_with_symmetries(capsys, tile_files):
    code, out, err = run(capsys, "classify", str(tile_files[0]), "--symmetries", "8", "--json")
    assert code == 0, err
    assert 0.0 <= json.loads(out)["locust_prob"] <= 1.0
    with pytest.raises(SystemExit) as exc:
        run(capsys, "classify", str(tile_files[0]), "--symmetries", "3")
    assert exc.value.code == 2
    assert "--symmetries: invalid choice: 3" in capsys.readouterr().err


def test_classify_bad_files_are_reported_not_fatal(capsys, tile_files, tmp_path):
    bad = tmp_path / "not_an_image.jpg"
    bad.write_text("hello")
    code, out, err = run(capsys, "classify", str(bad), str(tile_files[0]), "--json")
    assert code == 1
    assert "not_an_image.jpg: not a readable image" in err and "Traceback" not in err
    assert json.loads(out.strip().splitlines()[-1])["path"] == str(tile_files[0])
    code, _, err = run(capsys, "classify", str(tile_files[0]), "--weights", str(tmp_path / "x.pt"))
    assert code == 1 and "weights file missing" in err


def test_train_writes_weights_plots_and_metadata(capsys, tmp_path):
    code, out, err = run(capsys, "train", "--count", "24", "--epochs", "1", "--seed", "77",
                         "--out", str(tmp_path), "--no-progress", "--json")  # fmt: skip
    assert code == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["train_tiles"] + summary["val_tiles"] == 24
    meta = json.loads((tmp_path / "thesis_cnn.json").read_text())
    assert meta["training"]["data"]["seed"] == 77
    for name in ("thesis_cnn.pt", "thesis_cnn_loss.png", "thesis_cnn_confusion.png"):
        assert (tmp_path / name).stat().st_size > 0
    code, _, err = run(capsys, "train", "--count", "3", "--out", str(tmp_path))
    assert code == 1 and "--count" in err
    # Weights already there are kept unless --overwrite says otherwise, and the refusal
    # comes before any training.
    before = (tmp_path / "thesis_cnn.pt").read_bytes()
    code, _, err = run(capsys, "train", "--count", "24", "--epochs", "1", "--seed", "79",
                       "--out", str(tmp_path), "--no-progress")  # fmt: skip
    assert code == 1 and "--overwrite" in err and "rendering" not in err
    assert (tmp_path / "thesis_cnn.pt").read_bytes() == before
    code, _, err = run(capsys, "train", "--count", "24", "--epochs", "1", "--seed", "79",
                       "--out", str(tmp_path), "--no-progress", "--overwrite")  # fmt: skip
    assert code == 0, err
    assert (tmp_path / "thesis_cnn.pt").read_bytes() != before


def test_train_builds_the_architecture_asked_for(capsys, tmp_path):
    code, _, err = run(capsys, "train", "--count", "16", "--epochs", "1", "--seed", "78",
                       "--architecture", "locust_fcn", "--out", str(tmp_path),
                       "--solitary-repeat", "2", "--no-progress")  # fmt: skip
    assert code == 0, err
    meta = json.loads((tmp_path / "locust_fcn.json").read_text())
    assert meta["architecture"] == meta["training"]["config"]["architecture"] == "locust_fcn"
    assert meta["training"]["config"]["solitary_repeat"] == 2
    assert (tmp_path / "locust_fcn.pt").stat().st_size < 200_000  # 14 k parameters


def test_train_adds_solitarious_tiles_to_the_training_split_only(capsys, tmp_path, monkeypatch):
    import sitl.world

    calls = []
    real = sitl.world.render_tiles

    def spy(*args, **kwargs):
        calls.append((args, kwargs))
        return real(*args, **kwargs)

    monkeypatch.setattr(sitl.world, "render_tiles", spy)
    code, out, err = run(capsys, "train", "--count", "16", "--epochs", "1", "--seed", "81",
                         "--architecture", "locust_fcn", "--solitary-count", "10",
                         "--out", str(tmp_path), "--no-progress", "--json")  # fmt: skip
    assert code == 0, err
    assert [c[1].get("aim_phase") for c in calls] == [None, "solitary"]
    assert calls[1][0][:2] == (81, 10) and calls[1][1]["positive_fraction"] == 1.0
    summary = json.loads(out.strip().splitlines()[-1])
    assert (summary["train_tiles"], summary["val_tiles"]) == (13 + 10, 3)
    meta = json.loads((tmp_path / "locust_fcn.json").read_text())
    extra = meta["training"]["data"]["solitary_tiles"]
    assert extra["count"] == 10 and extra["aim_phase"] == "solitary"
    assert extra["positive_fraction"] == 1.0 and extra["split"] == "training only"
    assert meta["validation"]["count"] == 3
    # Without the option the metadata are as the shipped weights' (no solitary_tiles).
    code, _, err = run(capsys, "train", "--count", "12", "--epochs", "1", "--seed", "81",
                       "--out", str(tmp_path), "--no-progress")  # fmt: skip
    assert code == 0, err
    assert (
        "solitary_tiles"
        not in json.loads((tmp_path / "thesis_cnn.json").read_text())["training"]["data"]
    )
    for bad in (["--solitary-count", "-1"], ["--solitary-positive-fraction", "1.5"]):
        code, _, err = run(capsys, "train", "--count", "12", *bad,
                           "--out", str(tmp_path / "other"), "--no-progress")  # fmt: skip
        assert code == 1 and bad[0] in err and "rendering" not in err


def test_each_shipped_fcn_records_its_training_recipe():
    """``mission train --architecture NAME`` with no other option trains as the shipped
    weights of NAME were (their metadata says how)."""
    from mission.detect_commands import TRAIN_RECIPES
    from mission.weights_catalog import WEIGHTS_DIR

    for name in ("locust_fcn", "locust_fcn_count"):
        training = json.loads((WEIGHTS_DIR / f"{name}.json").read_text())["training"]
        recipe, data = TRAIN_RECIPES[name], training["data"]
        assert (data["count"], training["config"]["epochs"]) == (recipe.count, recipe.epochs)
        assert training["config"].get("solitary_repeat", 1) == recipe.solitary_repeat
        extra = data.get("solitary_tiles", {"count": 0, "positive_fraction_asked": 1.0})
        assert extra["count"] == recipe.solitary_count
        assert extra["positive_fraction_asked"] == recipe.solitary_positive_fraction


def test_train_renders_through_the_camera_asked_for_and_records_it(capsys, tmp_path, monkeypatch):
    import sitl.world

    cameras = []
    real = sitl.world.render_tiles

    def spy(*args, **kwargs):
        cameras.append(kwargs.get("camera"))
        return real(*args, **kwargs)

    monkeypatch.setattr(sitl.world, "render_tiles", spy)
    code, _, err = run(capsys, "train", "--count", "12", "--epochs", "1", "--seed", "80",
                       "--architecture", "locust_fcn", "--camera", "sony ilce-qx1",
                       "--out", str(tmp_path), "--no-progress")  # fmt: skip
    assert code == 0, err
    assert [c.name for c in cameras] == ["Sony ILCE-QX1"]
    meta = json.loads((tmp_path / "locust_fcn.json").read_text())
    assert meta["training"]["data"]["camera"] == "Sony ILCE-QX1"
    # Without the option: the SITL's camera, and the metadata as the shipped weights' were.
    code, _, err = run(capsys, "train", "--count", "12", "--epochs", "1", "--seed", "80",
                       "--out", str(tmp_path), "--no-progress")  # fmt: skip
    assert code == 0, err
    assert cameras[-1] == DEFAULT_CAMERA
    assert (
        "camera" not in json.loads((tmp_path / "thesis_cnn.json").read_text())["training"]["data"]
    )
    code, _, err = run(capsys, "train", "--count", "12", "--camera", "Leica M3",
                       "--out", str(tmp_path / "other"), "--no-progress")  # fmt: skip
    assert code == 1 and "unknown camera 'Leica M3'" in err and "Sony ILCE-QX1" in err
    assert "rendering" not in err and len(cameras) == 2


def write_survey(frames_dir, world, poses):
    home = {"lat_deg": world.home.lat_deg, "lon_deg": world.home.lon_deg,
            "alt_m": world.home.alt_m}  # fmt: skip
    q = (1.0, 0.0, 0.0, 0.0)
    for i, pos in enumerate(poses):
        lat, lon, alt = ned_to_geodetic(np.array(pos), world.home)
        record = CaptureRecord(i, i * 2_000_000, f"frame_{i:05d}.jpg", lat, lon, alt, -pos[2],
                               pos, q, pos, q, camera_dict(DEFAULT_CAMERA),
                               1_767_225_600_000_000 + i * 2_000_000, home)  # fmt: skip
        img = render_frame(world, DEFAULT_CAMERA, np.array(pos), np.array(q))
        write_capture(frames_dir, record, img)


def test_detect_json_summary_and_products(capsys, tmp_path):
    area = np.array([[0.0, 0.0], [40.0, 0.0], [40.0, 40.0], [0.0, 40.0]])
    spec = PatchSpec("adult", "gregarious", 50.0, centre_ne_m=(20.0, 20.0), area_m2=12.0)
    world = generate_world(78, area, patches=[spec])
    frames = tmp_path / "frames"
    write_survey(frames, world, [(16.0, 20.0, -30.0), (24.0, 20.0, -30.0)])
    # A frame whose file was lost: the others' results must survive it.
    with (frames / "captures.jsonl").open("a") as f:
        rec = json.loads((frames / "captures.jsonl").read_text().splitlines()[0])
        rec.update(image_index=2, file_name="frame_00002.jpg")
        f.write(json.dumps(rec) + "\n")
    code, out, err = run(capsys, "detect", str(frames), "--json")
    assert code == 1 and "frame 2 failed" in err and "Traceback" not in err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["frames"] == 2 and summary["failed_frames"] == 1
    assert summary["patches"] >= 1 and summary["detections"] > 0 and summary["tiles_per_s"] > 0
    for key in ("geojson", "csv", "kml", "map", "log"):
        assert (frames / "detections").joinpath(summary["outputs"][key].split("/")[-1]).exists()
    doc = json.loads((frames / "detections" / "detections.geojson").read_text())
    areas = [f["properties"] for f in doc["features"] if f["properties"]["kind"] == "infested_area"]
    assert len(areas) == summary["patches"]
    # The swarm, seen by both frames, is one area at its true place.
    swarm = [a for a in areas if np.hypot(*(np.array(a["centroid_ne_m"]) - (20.0, 20.0))) < 1.5]
    assert len(swarm) == 1 and swarm[0]["frames"] == [0, 1]
    # Averaged over the tiles' four turns the swarm is still there, and as many tiles scored.
    code, out, err = run(capsys, "detect", str(frames), "--symmetries", "4",
                         "--out", str(tmp_path / "turned"), "--no-map", "--json")  # fmt: skip
    turned = json.loads(out.strip().splitlines()[-1])
    assert code == 1 and turned["patches"] >= 1 and turned["tiles"] == summary["tiles"]


def test_detect_bad_directory(capsys, tmp_path):
    code, _, err = run(capsys, "detect", str(tmp_path / "nowhere"))
    assert code == 1 and "no such frames directory" in err
    code, _, err = run(capsys, "detect", str(tmp_path))
    assert code == 1 and "captures.jsonl" in err and "Traceback" not in err
