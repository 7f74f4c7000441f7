import numpy as np
import pytest
from synth import surface_points

from mdcad.model import PARTS, BodyDimensions, ShapeModel, signed_distance
from mdcad.model.shape import HEAD, _profile


@pytest.mark.parametrize("name", PARTS)
def test_eq7_zero_on_surface_negative_inside_positive_outside(name):
    rng = np.random.default_rng(3)
    shape = ShapeModel.from_dimensions(BodyDimensions.standard(1.8))
    part = shape.parts[PARTS.index(name)]
    p = surface_points(part, 2000, rng)
    d, _ = signed_distance(p, part)
    np.testing.assert_allclose(d, 0.0, atol=1e-9)
    axis = p.copy()
    inside = axis.copy()
    inside[:, :2] *= 0.6
    outside = axis.copy()
    outside[:, :2] *= 1.5
    d_in, _ = signed_distance(inside, part)
    d_out, _ = signed_distance(outside, part)
    assert np.all(d_in < 0)
    assert np.all(d_out > 0)
    # on the axis the scaled distance is -1 (its minimum)
    on_axis = p.copy()
    on_axis[:, :2] = 0
    np.testing.assert_allclose(signed_distance(on_axis, part)[0], -1.0)


def test_eq3_torso_tapers_above_c():
    shape = ShapeModel.from_dimensions(BodyDimensions.standard())
    t = shape.parts[0]
    zs = np.array([0.1, t.c_front - 0.01, t.c_front + 0.05, t.length - 0.01])
    f = _profile(zs, t.length, t.c_front, 0.0)
    assert f[0] == 1 and f[1] == 1
    np.testing.assert_allclose(f[2], np.sqrt((t.length - zs[2]) / (t.length - t.c_front)))
    assert f[3] < f[2] < 1


def test_area_of_interest_excludes_joints_and_outside_length():
    shape = ShapeModel.from_dimensions(BodyDimensions.standard())
    ua = shape.parts[PARTS.index("rua")]
    pts = np.array([[ua.a_front, 0, 0.01], [ua.a_front, 0, ua.length / 2], [ua.a_front, 0, ua.length * 1.2]])
    _, valid = signed_distance(pts, ua)
    assert valid.tolist() == [False, True, False]
    t = shape.parts[0]
    z = t.shoulder_z + 0.02 + t.z0
    _, valid = signed_distance(np.array([[0, t.shoulder_y + 0.02, z], [0, 0.0, z]]), t)
    assert valid.tolist() == [False, True]


def test_packed_table_layout():
    shape = ShapeModel.from_dimensions(BodyDimensions.standard())
    tab = shape.packed()
    assert tab.shape == (9, 16) and tab.dtype == np.float32
    assert tab[0, 4] == pytest.approx(shape.parts[0].length)


def test_head_rides_above_the_neck_in_the_torso_frame():
    """The head is an upright elliptic cylinder (eq. 7, no taper) in the torso's frame,
    its band above the neck joint; packed(head=True) appends its row as index HEAD."""
    dims = BodyDimensions.standard(1.8)
    shape = ShapeModel.from_dimensions(dims)
    head = shape.part(HEAD)
    assert head is shape.head and shape.part(0) is shape.parts[0]
    assert dims.torso + 0.05 < head.z0 < head.z0 + head.length < dims.height - dims.upper_leg - dims.lower_leg
    rng = np.random.default_rng(4)
    p = surface_points(head, 500, rng)
    d, valid = signed_distance(p, head)
    np.testing.assert_allclose(d, 0.0, atol=1e-9)
    assert valid.all()
    # below the band (the neck, the top of the torso) and above it: not the head's
    outside = np.array([[head.a_front, 0, head.z0 - 0.01], [0, head.b_left, head.z0 + head.length + 0.01]])
    _, valid = signed_distance(outside, head)
    assert not valid.any()
    tab = shape.packed(head=True)
    assert tab.shape == (10, 16) and np.array_equal(tab[:9], shape.packed())
    assert tab[HEAD, 5] == pytest.approx(head.z0)
    wider = shape.scaled(1.2)
    assert wider.head.b_left == pytest.approx(1.2 * head.b_left) and wider.head.z0 == head.z0
    headless = ShapeModel(shape.parts)
    assert headless.packed(head=True).shape == (9, 16)
    with pytest.raises(IndexError, match="no part 9"):
        headless.part(HEAD)
