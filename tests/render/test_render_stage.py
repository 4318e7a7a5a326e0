"""The render-dataset stage: schema, labels, attitude, determinism, mismatched inputs, augmentation."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from e2eplan.artifacts import describe_file
from e2eplan.errors import ArtifactError
from e2eplan.expert.io import read_experts
from e2eplan.frames import (
    cube_half_in_planning,
    flatness_quaternion,
    normalise_end_distance,
    planning_to_world,
    quaternion_to_rotation,
    world_to_planning,
)
from e2eplan.primitives.features import primitive_features
from e2eplan.primitives.io import read_primitives
from e2eplan.render.base import make_renderer
from e2eplan.render.camera import Camera
from e2eplan.render.dataset_io import (
    DATASET_SCHEMA,
    depth_to_mm,
    open_dataset,
    read_dataset,
)
from e2eplan.render.preview import preview_rows, save_depth_preview
from e2eplan.render.stage import augment_depth, main, plan_tasks
from e2eplan.world.io import read_worlds
from tests.support.pictures import colour, dark, read_png
from tests.support.render_synthetic import (
    make_primitives,
    make_worlds,
    params,
    save_experts,
    straight_experts,
)


def run(pipeline, out, *overrides, workers=1, **paths):
    p = {k: pipeline[k] for k in ("worlds", "experts", "primitives")}
    p.update(paths)
    return main(params(*overrides), p["worlds"], p["experts"], p["primitives"], out, workers=workers, quiet=True)


@pytest.fixture(scope="module")
def dataset(pipeline):
    return run(pipeline, pipeline["dir"] / "dataset.h5")


def test_schema_and_validation(dataset):
    info = describe_file(dataset)
    assert info["schema"] == DATASET_SCHEMA.name and info["valid"], info["problems"]
    assert info["datasets"]["depth"] == {"shape": [12, 96, 160], "dtype": "uint16"}
    assert info["datasets"]["label_points"]["shape"] == [12, 20, 3]
    assert info["datasets"]["label_box_half"]["shape"] == [12, 20]
    s = info["summary"]
    assert s["samples"] == 12 and s["renderer"] == "pybullet" and 0 < s["depth_bytes_per_image"] < 96 * 160 * 2
    with h5py.File(dataset) as f:
        assert f["depth"].attrs["depth_scale"] == 0.001
        assert f["depth"].chunks == (12, 96, 160) and f["depth"].compression == "gzip"
        cam = Camera()
        for key, value in cam.attrs().items():
            assert f.attrs[key] == pytest.approx(value)
        assert set(json.loads(f.attrs["inputs"])) == {"worlds", "experts", "primitives"}
        assert json.loads(f.attrs["config"])["render_dataset"]["renderer"] == "pybullet"


def test_labels_are_the_experts_in_the_planning_frame(pipeline, dataset):
    table, _ = read_experts(pipeline["experts"])
    lib = read_primitives(pipeline["primitives"])
    ds = read_dataset(dataset, depth=False)
    p0, yaw = table.start_state[:, 0], table.start_yaw
    np.testing.assert_array_equal(ds.expert, np.arange(len(table)))
    np.testing.assert_array_equal(ds.world, table.world)
    np.testing.assert_array_equal(ds.split, table.split)
    np.testing.assert_array_equal(ds.label_primitive, lib.assignment)
    np.testing.assert_array_equal(ds.label_points, world_to_planning(table.points, p0, yaw))
    np.testing.assert_array_equal(ds.label_box_center, world_to_planning(table.box_center, p0, yaw))
    np.testing.assert_array_equal(ds.label_box_half, cube_half_in_planning(table.box_half, yaw))
    # the same features build-primitives clustered: normalising the labels gives them back
    feats = primitive_features(table.points, p0, yaw, 8.0, min_end_distance=lib.min_end_distance)
    np.testing.assert_allclose(normalise_end_distance(ds.label_points, 8.0)[0], feats, atol=1e-12)
    # the labels go back to the world exactly
    np.testing.assert_allclose(planning_to_world(ds.label_points, ds.position, yaw), table.points, atol=1e-12)
    # straight experts along the heading: first point ahead, on the x axis of the planning frame
    assert np.all(ds.label_points[:, -1, 0] > 7.9) and np.all(np.abs(ds.label_points[:, :, 1]) < 1e-9)
    # v0 = 1.5 m/s along the heading
    np.testing.assert_allclose(ds.velocity, np.tile([1.5, 0, 0], (12, 1)), atol=1e-12)
    np.testing.assert_allclose(ds.goal, ds.label_points[:, -1], atol=1e-12)


def test_label_cube_lies_inside_the_world_box(pipeline, dataset):
    """The planning-aligned cube of half label_box_half at the box centre fits the world-axis box."""
    table, _ = read_experts(pipeline["experts"])
    ds = read_dataset(dataset, depth=False)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    for s in range(len(ds)):
        h = ds.label_box_half[s][:, None, None] * corners[None]  # (Nλ, 8, 3) planning frame offsets
        c_w = table.box_center[s][:, None, :]
        yaw = table.start_yaw[s]
        R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
        corner_w = c_w + h @ R.T
        assert np.all(np.abs(corner_w - c_w) <= table.box_half[s][:, None, :] + 1e-9)
        # and it is the largest: a 1 % larger cube pokes out of some box
        assert np.any(np.abs(c_w + 1.01 * h @ R.T - c_w) > table.box_half[s][:, None, :])


def test_camera_pose_is_the_flatness_attitude(pipeline, dataset):
    table, _ = read_experts(pipeline["experts"])
    ds = read_dataset(dataset)
    a0 = table.start_state[:, 2]
    np.testing.assert_allclose(ds.quaternion, flatness_quaternion(a0, table.start_yaw), atol=1e-12)
    thrust = a0 + [0, 0, 9.81]
    z_body = quaternion_to_rotation(ds.quaternion)[:, :, 2]
    np.testing.assert_allclose(z_body, thrust / np.linalg.norm(thrust, axis=1, keepdims=True), atol=1e-12)
    np.testing.assert_array_equal(ds.position, table.start_state[:, 0])
    # the stored image is that pose rendered and quantised to millimetres
    world = read_worlds(pipeline["worlds"])[int(ds.world[5])].world
    with make_renderer("pybullet", world, ds.camera) as r:
        expected = depth_to_mm(r.render(ds.position[5], ds.quaternion[5]), ds.camera)
    np.testing.assert_array_equal(ds.depth[5], expected)
    assert ds.depth.min() >= 100 and ds.depth.max() == 20000
    np.testing.assert_allclose(ds.depth_m(5), expected * 0.001, atol=1e-6)


@pytest.mark.slow  # a worker-count replay (two spawned workers)
def test_same_bytes_for_one_and_two_workers(pipeline, dataset):
    two = run(pipeline, pipeline["dir"] / "dataset-2w.h5", "render_dataset.shard_images=4", workers=2)
    with h5py.File(dataset) as a, h5py.File(two) as b:
        assert a.attrs["content_sha256"] == b.attrs["content_sha256"]
    # shard size is not part of the content but it is in the config: compare the images and labels
    three = run(pipeline, pipeline["dir"] / "dataset-1w.h5", "render_dataset.shard_images=4", workers=1)
    assert two.read_bytes() == three.read_bytes()


def test_open3d_dataset_matches_pybullet(pipeline, dataset):
    other = run(pipeline, pipeline["dir"] / "dataset-o3d.h5", "render_dataset.renderer=open3d")
    a, b = read_dataset(dataset), read_dataset(other)
    diff = np.abs(a.depth.astype(np.int32) - b.depth.astype(np.int32))
    assert np.median(diff) <= 1 and np.mean(diff > 50) < 0.03
    np.testing.assert_array_equal(a.label_points, b.label_points)


def test_mismatched_primitives_refused(pipeline, tmp_path):
    """Primitives built from another experts file are refused, naming the primitives file."""
    table = straight_experts(pipeline["worlds"], seed=7)
    other_experts = save_experts(tmp_path / "other-experts.h5", table, pipeline["worlds"])
    other_prims = make_primitives(other_experts, tmp_path / "other-prims.h5")
    with pytest.raises(ArtifactError, match=r"other-prims\.h5: built from another experts file"):
        run(pipeline, tmp_path / "x.h5", primitives=other_prims)
    assert not (tmp_path / "x.h5").exists()


def test_mismatched_worlds_refused(pipeline, tmp_path):
    other_worlds = make_worlds(tmp_path / "other-worlds.h5", seed=5)
    with pytest.raises(ArtifactError, match=r"experts\.h5: recorded from another worlds file.*other-worlds\.h5"):
        run(pipeline, tmp_path / "x.h5", worlds=other_worlds)


def test_other_n_lambda_refused(pipeline, tmp_path):
    with pytest.raises(ArtifactError, match=r"experts\.h5: incompatible Nλ"):
        run(pipeline, tmp_path / "x.h5", "common.lam=4")
    # experts and primitives with Nλ = 16 against params with Nλ = 20
    w = pipeline["worlds"]
    e16 = save_experts(tmp_path / "e16.h5", straight_experts(w, lam=4), w, lam=4)
    p16 = make_primitives(e16, tmp_path / "p16.h5", overrides=("common.lam=4",))
    with pytest.raises(ArtifactError, match=r"e16\.h5: incompatible Nλ.*expected 20, found 16"):
        run(pipeline, tmp_path / "x.h5", experts=e16, primitives=p16)
    with pytest.raises(ArtifactError, match=r"p16\.h5: built from another experts file"):
        run(pipeline, tmp_path / "x.h5", primitives=p16)


def test_missing_or_wrong_files_refused(pipeline, tmp_path):
    with pytest.raises(ArtifactError, match="no such file"):
        run(pipeline, tmp_path / "x.h5", primitives=tmp_path / "nope.h5")
    with pytest.raises(ArtifactError, match="wrong schema: expected e2eplan/primitives, found e2eplan/experts"):
        run(pipeline, tmp_path / "x.h5", primitives=pipeline["experts"])
    unrecorded = save_experts(tmp_path / "e0.h5", straight_experts(pipeline["worlds"]), None)
    with pytest.raises(ArtifactError, match="records no worlds input"):
        run(pipeline, tmp_path / "x.h5", experts=unrecorded)
    with pytest.raises(ArtifactError, match="wrong schema"):
        open_dataset(pipeline["worlds"])


def test_augmentation_is_seeded_and_recorded(pipeline, dataset, tmp_path):
    over = ("render_dataset.dropout=0.1", "render_dataset.depth_noise_std=0.01", "render_dataset.seed=3")
    a = run(pipeline, tmp_path / "aug-a.h5", *over)
    b = run(pipeline, tmp_path / "aug-b.h5", *over, "render_dataset.shard_images=5")
    clean, aug = read_dataset(dataset), read_dataset(a)
    np.testing.assert_array_equal(aug.depth, read_dataset(b).depth)  # per-sample seeds: any sharding
    dropped = (aug.depth == 20000) & (clean.depth < 20000)
    assert 0.07 < dropped.sum() / (clean.depth < 20000).sum() < 0.13
    kept = (aug.depth < 20000) & (clean.depth < 20000)
    assert np.any(aug.depth[kept] != clean.depth[kept])
    with h5py.File(a) as f:
        cfg = json.loads(f.attrs["config"])["render_dataset"]
        assert cfg["dropout"] == 0.1 and cfg["depth_noise_std"] == 0.01 and bool(f.attrs["augmented"])


def test_augment_depth_unit():
    cam = Camera(width=40, height=30)
    depth = np.full(cam.shape, 4.0, dtype=np.float32)
    depth[:, :5] = cam.far
    rng = np.random.default_rng(0)
    out = augment_depth(depth, cam, rng, noise_std=0.01, dropout=0.0)
    noise = out[:, 5:] - 4.0
    assert abs(noise.std() - 0.01 * 16) < 0.03  # std grows with depth²
    assert np.all(out[:, :5] == cam.far)  # no return stays no return
    out = augment_depth(depth, cam, np.random.default_rng(0), noise_std=0.0, dropout=1.0)
    assert np.all(out == cam.far)


def test_plan_tasks_by_world():
    world = np.array([1, 0, 1, 1, 0, 1])
    tasks = plan_tasks(np.arange(6), world, max_images=2)
    assert [(w, r.tolist()) for w, r in tasks] == [(0, [1, 4]), (1, [0, 2]), (1, [3, 5])]


def test_preview_png(pipeline, dataset, tmp_path):
    import matplotlib.image as mpimg

    png = save_depth_preview(dataset, None, tmp_path / "preview.png", n=3)
    img = mpimg.imread(png)
    assert img.ndim == 3 and img.shape[1] > img.shape[0] > 200
    img = read_png(png)  # three samples: depth images above, their worlds from above below
    for x0 in (0.05, 0.36, 0.68):
        assert colour(img, (x0, x0 + 0.2, 0.13, 0.38)) > 0.9  # the colour-mapped depth image fills its panel
        assert dark(img, (x0, x0 + 0.2, 0.48, 0.93)) > 0.005  # the world's obstacles, dark grey
    assert preview_rows(12, 4).tolist() == [0, 4, 7, 11] and preview_rows(2, 4).tolist() == [0, 1]
    with pytest.raises(ArtifactError, match="wrong schema"):
        save_depth_preview(dataset, pipeline["experts"], tmp_path / "bad.png")
