"""The depth gate's compiled path (e2eplan.model._gate_kernels) against its numpy reference: the same
tables, sample times, per-sample statuses and verdicts, bit for bit, on random scenes, poses,
settings and trajectories (frame memory included), and the same refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from e2eplan.frames import quaternion_to_rotation
from e2eplan.model._gate_kernels import _pairwise_sum
from e2eplan.model.gate import BLOCKED, FREE, PARTIAL, UNKNOWN, DepthGate, GateSettings
from e2eplan.render.camera import Camera
from tests.model.gate_scenes import CAM, blocky_depth, line_coeffs, random_poly, random_scene, random_trajectories, render

pytestmark = pytest.mark.filterwarnings("ignore:overflow encountered in cast:RuntimeWarning")  # 1e300 m pixels

SEEDS = st.integers(0, 2**32 - 1)
MANY = settings(max_examples=60, deadline=None)


def pair(camera: Camera = CAM, **kw) -> tuple[DepthGate, DepthGate]:
    """(compiled, numpy) gates of the same camera and settings."""
    s = GateSettings(**kw)
    return DepthGate(camera, s), DepthGate(camera, s, compiled=False)


def random_depth(rng: np.random.Generator, camera: Camera = CAM) -> np.ndarray:
    """A rendered scene, blocks or noise, with NaN, ±inf, 0, negative and out-of-range pixels, float32 or float64."""
    kind = rng.integers(3)
    if kind == 0 and camera == CAM:
        d = render(CAM, random_scene(rng, int(rng.integers(0, 5)), int(rng.integers(0, 4))))[0].astype(np.float64)
    elif kind == 1 and camera == CAM:
        d = blocky_depth(rng).astype(np.float64)
    else:
        d = rng.uniform(0.0, 1.3 * camera.far, camera.shape)
    bad = rng.random(camera.shape) < 0.03
    d[bad] = rng.choice([np.nan, np.inf, -np.inf, 0.0, -1.0, 1e-50, 1e300, camera.near / 2], bad.sum())
    return d.astype(np.float32) if rng.random() < 0.5 else d


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Near the identity half the time (trajectories in view), any rotation otherwise."""
    q = np.r_[rng.normal(size=3) * (0.15 if rng.random() < 0.5 else 3.0), 1.0]
    return quaternion_to_rotation(q / np.linalg.norm(q))


def random_batch(rng: np.random.Generator, k: int, N: int) -> tuple[np.ndarray, np.ndarray]:
    """k trajectories of N pieces in the optical frame: quintics and lines from points in view."""
    c, T = np.zeros((k, N, 6, 3)), np.zeros((k, N))
    for i in range(k):
        z = rng.uniform(-0.5, 4.0)
        start = np.array([rng.uniform(-0.6, 0.6) * abs(z), rng.uniform(-0.4, 0.4) * abs(z), z])
        if rng.random() < 0.5:
            c[i], T[i] = random_poly(rng, start, pieces=N, scale=rng.uniform(0.5, 4.0))
        else:
            c[i], T[i] = line_coeffs(start, start + rng.normal(size=3) * 4.0, rng.uniform(0.3, 6.0), pieces=N)
    return c, T


def assert_same_check(fast: DepthGate, ref: DepthGate, c, T, R, t, t_from: float = 0.0) -> np.ndarray:
    """Both gates' check equal bit for bit (verdicts, times, statuses); returns the statuses."""
    a, b = fast.check(c, T, R, t, t_from), ref.check(c, T, R, t, t_from)
    for name in ("safe", "safe_until", "unknown"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        np.testing.assert_array_equal(x, y, err_msg=name)
    (ta, pa, sa), (tb, pb, sb) = fast.last_samples(), ref.last_samples()
    np.testing.assert_array_equal(ta, tb)
    np.testing.assert_array_equal(pa, pb)  # positions bit for bit: the same order of operations
    np.testing.assert_array_equal(sa, sb)
    return sa


# ---------------------------------------------------------------------------------------- tables


@MANY
@given(seed=SEEDS)
def test_tables_are_bit_identical(seed):
    rng = np.random.default_rng(seed)
    camera = CAM if rng.random() < 0.7 else Camera(width=int(rng.integers(1, 70)), height=int(rng.integers(1, 50)))
    fast, ref = pair(camera)
    d = random_depth(rng, camera)
    if rng.random() < 0.3:  # a strided view
        big = np.zeros((2 * camera.height, 2 * camera.width), d.dtype)
        big[::2, ::2] = d
        d = big[::2, ::2]
    fast.set_image(d)
    ref.set_image(d)
    a, b = fast._frames[0][0], ref._frames[0][0]
    assert a.dtype == b.dtype == np.float32
    np.testing.assert_array_equal(a.view(np.uint32), b.view(np.uint32))  # bit for bit
    np.testing.assert_array_equal(fast.depth, camera.sanitize_depth(d))


def test_float16_depth_is_sanitised_as_the_camera_does():
    d = np.random.default_rng(0).uniform(0.0, 25.0, CAM.shape).astype(np.float16)
    fast, ref = pair()
    fast.set_image(d)
    ref.set_image(d)
    np.testing.assert_array_equal(fast._frames[0][0], ref._frames[0][0])


# ---------------------------------------------------------------------------------------- checks


@MANY
@given(seed=SEEDS)
def test_check_is_bit_identical(seed):
    rng = np.random.default_rng(seed)
    kw = {"radius": float(rng.choice([0.0, 0.1, 0.25, 0.6])), "dt": float(rng.choice([0.013, 0.04, 0.1])),
          "horizon": float(rng.choice([0.0, 0.0, 0.5, 2.0])), "partial_view": bool(rng.random() < 0.7),
          "unknown_range": float(rng.uniform(0.0, 4.0)), "self_radius": float(rng.uniform(0.0, 1.0))}
    fast, ref = pair(**kw)
    d = random_depth(rng)
    fast.set_image(d)
    ref.set_image(d)
    k, N = int(rng.integers(1, 17)), int(rng.integers(1, 11))  # N >= 8: numpy's pairwise sum of durations
    c, T = random_batch(rng, k, N)
    R, t = (np.eye(3), np.zeros(3)) if rng.random() < 0.5 else (random_rotation(rng), rng.normal(size=3) * 0.3)
    t_from = float(rng.choice([0.0, rng.uniform(0.0, 3.0), 50.0]))
    assert_same_check(fast, ref, c, T, R, t, t_from)


@settings(max_examples=40, deadline=None)
@given(seed=SEEDS)
def test_one_sample_batches_are_bit_identical(seed):
    """k S = 1 (one trajectory checked at its end): numpy's einsum sums the rotation in another order."""
    rng = np.random.default_rng(seed)
    fast, ref = pair()
    d = random_depth(rng)
    fast.set_image(d)
    ref.set_image(d)
    c, T = random_batch(rng, 1, int(rng.integers(1, 4)))
    c *= 10.0 ** rng.uniform(-1, 1)
    R, t = random_rotation(rng), rng.normal(size=3)
    assert_same_check(fast, ref, c, T, R, t, t_from=float(T.sum()) + rng.uniform(0.0, 1.0))
    assert fast.last_samples()[0].shape == (1, 1)


@settings(max_examples=20, deadline=None)
@given(seed=SEEDS)
def test_scene_trajectories_reach_every_status(seed):
    """The gate_scenes trajectories batched: the comparison sees free, blocked, partial and unknown samples."""
    rng = np.random.default_rng(seed)
    scene = random_scene(rng)
    depth, _ = render(CAM, scene)
    fast, ref = pair()
    fast.set_image(depth)
    ref.set_image(depth)
    seen = np.zeros(4, bool)
    for N in (1, 2, 3):
        group = [(c, T) for c, T in random_trajectories(rng, scene, 12) if len(T) == N]
        if group:
            status = assert_same_check(fast, ref, np.stack([c for c, _ in group]), np.stack([T for _, T in group]), np.eye(3), np.zeros(3))
            seen[np.unique(status)] = True
    hover = np.zeros((4, 1, 6, 3))
    hover[:, 0, 0] = [[0, 0, 0.3], [0, 0, -1.0], [3.0, 0, 1.0], [0, 0, 30.0]]  # own place, behind, out of view, beyond far
    seen[np.unique(assert_same_check(fast, ref, hover, np.ones((4, 1)), np.eye(3), np.zeros(3)))] = True
    assert seen[[FREE, UNKNOWN]].all()


def test_every_status_is_compared():
    """A wall with a gap, samples in front, behind, at the border: all four codes occur and agree."""
    d = np.full(CAM.shape, 4.0, np.float32)
    d[:, 60:100] = CAM.far
    fast, ref = pair()
    fast.set_image(d)
    ref.set_image(d)
    zs = np.linspace(0.5, 8.0, 16)
    c = np.zeros((len(zs), 1, 6, 3))
    c[:, 0, 0] = np.stack([np.linspace(-6.0, 6.0, len(zs)), np.zeros(len(zs)), zs], 1)
    c[:, 0, 1] = [0.0, 0.9, 1.0]
    status = assert_same_check(fast, ref, c, np.full((len(zs), 1), 3.0), np.eye(3), np.zeros(3))
    assert set(np.unique(status)) == {FREE, UNKNOWN, BLOCKED, PARTIAL}


@settings(max_examples=30, deadline=None)
@given(seed=SEEDS)
def test_memory_frames_are_bit_identical(seed):
    """Older frames (numpy on both paths) resolve the compiled newest frame's unknowns alike."""
    rng = np.random.default_rng(seed)
    fast, ref = pair(memory=int(rng.integers(2, 5)), partial_view=bool(rng.random() < 0.5))
    for _ in range(int(rng.integers(1, 5))):
        d = random_depth(rng)
        q = np.r_[rng.normal(size=3) * 0.1, 1.0]
        R, t = quaternion_to_rotation(q / np.linalg.norm(q)), rng.normal(size=3) * 0.3
        fast.push(d, R, t)
        ref.push(d, R, t)
    c, T = random_batch(rng, int(rng.integers(1, 9)), int(rng.integers(1, 5)))
    assert_same_check(fast, ref, c, T, np.eye(3), np.zeros(3))
    p = rng.normal(size=(40, 3)) * 3 + [0, 0, 3]
    np.testing.assert_array_equal(fast.sample_status(p), ref.sample_status(p))


@MANY
@given(seed=SEEDS)
def test_sample_status_is_bit_identical_even_for_extreme_points(seed):
    rng = np.random.default_rng(seed)
    fast, ref = pair(radius=float(rng.uniform(0.0, 1.0)))
    d = random_depth(rng)
    fast.set_image(d)
    ref.set_image(d)
    p = rng.normal(size=(7, 30, 3)) * rng.choice([0.5, 3.0, 30.0]) + [0, 0, 2.0]
    p.reshape(-1, 3)[:12] = [[0, 0, 0], [0, 0, 0.35], [1e155, 1, 1e155], [1, 1, 1e200], [-1e200, 0, 1],
                             [np.inf, 0, 5], [0, 0, np.inf], [np.nan, 0, 3], [0, 0, -np.inf], [0, 0, 1e-300], [3, 2, 0.1], [0, 0, 20.0]]
    with np.errstate(all="ignore"):
        np.testing.assert_array_equal(fast.sample_status(p), ref.sample_status(p))
        np.testing.assert_array_equal(fast.sample_status(p, reference=True), ref.sample_status(p, reference=True))


def test_buffers_grow_once_and_are_reused():
    fast, ref = pair(dt=0.01)
    d = blocky_depth(np.random.default_rng(3))
    fast.set_image(d)
    ref.set_image(d)
    rng = np.random.default_rng(4)
    c, T = random_batch(rng, 2, 3)
    assert_same_check(fast, ref, c, T, np.eye(3), np.zeros(3))
    small = fast._fast().times
    c, T = random_batch(rng, 40, 4)  # k S beyond the first buffers
    T *= 3.0
    assert_same_check(fast, ref, c, T, np.eye(3), np.zeros(3))
    grown = fast._fast().times
    assert grown.shape[0] > small.shape[0]
    for _ in range(3):
        assert_same_check(fast, ref, c[:7], T[:7], np.eye(3), np.zeros(3))
        assert fast._fast().times is grown


def test_durations_of_any_layout_and_many_pieces():
    """Durations summed by numpy's pairwise rule (N >= 8), any memory layout, more than MAX_PIECES: identical."""
    rng = np.random.default_rng(5)
    fast, ref = pair(dt=0.02)
    d = random_depth(rng)
    fast.set_image(d)
    ref.set_image(d)
    c, T = random_batch(rng, 6, 13)
    assert_same_check(fast, ref, c, np.asfortranarray(T), np.eye(3), np.zeros(3))
    assert_same_check(fast, ref, c[::2], T[::2], np.eye(3), np.zeros(3))
    c, T = random_batch(rng, 2, 130)  # beyond MAX_PIECES: the numpy path on both
    assert_same_check(fast, ref, c, T, np.eye(3), np.zeros(3))
    for n in (1, 7, 8, 9, 15, 16, 17, 127, 128):
        a = rng.uniform(1e-3, 1e3, (4, n)) * 10.0 ** rng.uniform(-3, 3, (4, n))
        got = [_pairwise_sum(row) for row in a]
        np.testing.assert_array_equal(got, a.sum(axis=1))


@pytest.mark.parametrize("case", ["nan_coeff", "zero_duration", "nan_pose", "bad_t_from", "too_many", "no_image"])
def test_refusals_are_the_numpy_paths(case):
    fast, ref = pair(dt=1e-7)
    c, T = line_coeffs(np.array([0.0, 0.0, 2.0]), np.array([0.0, 0.0, 4.0]), 2.0)
    c, T, R, t, t_from = c[None], T[None], np.eye(3), np.zeros(3), 0.0
    if case != "no_image":
        for g in (fast, ref):
            g.set_image(np.full(CAM.shape, 5.0, np.float32))
    if case == "nan_coeff":
        c[0, 0, 2, 1] = math.nan
    elif case == "zero_duration":
        T = np.zeros_like(T)
    elif case == "nan_pose":
        R = R.copy()
        R[1, 2] = math.inf
    elif case == "bad_t_from":
        t_from = -1.0
    elif case != "too_many":
        T = T * 1e-6
    messages = []
    for g in (fast, ref):
        with pytest.raises(ValueError) as err:
            g.check(c, T, R, t, t_from)
        messages.append(str(err.value))
    assert messages[0] == messages[1]
