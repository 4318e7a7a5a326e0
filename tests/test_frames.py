"""frames: rotation ↔ quaternion conversions are exact to rounding, 180° turns included."""

import numpy as np
from hypothesis import given, settings, strategies as st

from e2eplan.frames import quaternion_to_rotation, rotation_to_quaternion

unit = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(st.tuples(unit, unit, unit, unit).filter(lambda v: np.linalg.norm(v) > 1e-3))
def test_quaternion_round_trip_to_rounding(v):
    q = np.asarray(v) / np.linalg.norm(v)
    q = q if q[3] >= 0 else -q
    back = rotation_to_quaternion(quaternion_to_rotation(q))
    assert back[3] >= 0
    # w = 0 leaves the sign free: q and −q are the same rotation.
    assert min(np.abs(back - q).max(), np.abs(back + q).max()) < 1e-14


def test_half_turns_and_batches():
    half_turns = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0.6, 0.8, 0, 0], [0, 0, 0, 1.0]])
    R = quaternion_to_rotation(half_turns)
    back = rotation_to_quaternion(R)
    assert back.shape == (5, 4)
    assert np.abs(quaternion_to_rotation(back) - R).max() < 1e-15
    # the old copysign formula lost ~1e-8 near these; the new one keeps the rotation exactly
    tilt = rotation_to_quaternion(quaternion_to_rotation(np.array([1e-9, 0.0, 0.7071067811865476, 0.7071067811865476])))
    assert abs(tilt[0] - 1e-9 / np.linalg.norm([1e-9, 0.0, 0.7071067811865476, 0.7071067811865476])) < 1e-16
