"""OpenCL likelihood against the NumPy reference (eq. 7-11), and the kernel loader.

Tolerance (docs/likelihood.md): per particle ``tolerance_nats(s) = 0.002 + 2e-5 s`` nats
for float32 arithmetic, plus ``discontinuity_slack``: 2.88 nats (alpha^2 / 2 sigma^2) for
each point within 3e-6 m of a z-range / area-of-interest edge, where float32 and float64
may put the point on different sides.
"""

from __future__ import annotations

import ast
from dataclasses import replace

import numpy as np
import pytest

from mdcad.errors import CLError
from mdcad.geometry import KINECT_V1, Camera, look_at
from mdcad.likelihood import kernels
from mdcad.likelihood.checking import discontinuity_slack, random_problem, tolerance_nats
from mdcad.likelihood.opencl import OpenCLLikelihood, Tuning, part_classes
from mdcad.likelihood.reference import LikelihoodParams, NumpyLikelihood, associate
from mdcad.likelihood.reference import part_costs as reference_part_costs
from mdcad.model.kinematics import DOF, PARTITION_PARTS, PARTS, forward_kinematics, rest_pose
from mdcad.model.shape import HEAD, ShapeModel
from mdcad.model.subject import BodyDimensions

pytestmark = pytest.mark.opencl

DIMS = BodyDimensions.standard()
SHAPE = ShapeModel.from_dimensions(DIMS)
PARAMS = LikelihoodParams()
ALL = tuple(range(len(PARTS)))
EPS = 3e-6  # metres: 10x the float32 error of local coordinates within ~1.5 m of the origin


@pytest.fixture(scope="module")
def device(opencl_device):
    return opencl_device


@pytest.fixture(scope="module")
def lik(device):
    return OpenCLLikelihood(SHAPE, PARAMS, device=device)


def check(lik, points, w2p, parts, index=None, base=None, shape=SHAPE):
    """Compare one evaluation with the reference; returns the largest unexplained error."""
    ref = NumpyLikelihood(shape, lik.params)
    lik.set_points(points)
    ref.set_points(points)
    W = np.ascontiguousarray(w2p)
    got = lik.evaluate(lik.prepare(index, base), W, parts)
    want = ref.evaluate(ref.prepare(index, base), W, parts)
    assert got.shape == want.shape and got.dtype == np.float64
    sel = ref.points if index is None else ref.points[np.asarray(index)]
    b = None if base is None else np.asarray(base, np.float32)
    slack = discontinuity_slack(sel, W, parts, shape, lik.params, b, eps=EPS)
    s = len(sel)
    err = np.abs(got - want) - slack
    assert np.all(err <= tolerance_nats(s)), (
        f"max error {np.max(err):.4g} nats > tolerance {tolerance_nats(s):.4g} for s={s}, parts={parts}"
    )
    return float(np.max(err)) if len(err) else 0.0


# ---------------------------------------------------------------- random inputs


@pytest.mark.parametrize(
    "parts", [ALL, *PARTITION_PARTS.values()], ids=lambda p: "parts" + "".join(map(str, p))
)
def test_random_problem_matches_reference(lik, parts):
    rng = np.random.default_rng(sum(parts) + 7 * len(parts))
    points, w2p = random_problem(rng, 203, 777, SHAPE)  # m = 203: not a multiple of the local size
    check(lik, points, w2p[:, list(parts)], parts)


def test_unordered_and_mixed_parts(lik):
    """Any distinct parts in any order (the program is keyed by the tuple)."""
    rng = np.random.default_rng(3)
    points, w2p = random_problem(rng, 40, 500, SHAPE)
    for parts in [(2, 1), (8, 0, 3), (4,), (7, 5, 6, 8)]:
        check(lik, points, w2p[:, list(parts)], parts)


def test_error_is_far_below_tolerance_and_not_zero(lik):
    """The errors are float32 rounding: nonzero, and well inside the stated tolerance."""
    rng = np.random.default_rng(11)
    points, w2p = random_problem(rng, 100, 3000, SHAPE)
    err = check(lik, points, w2p, ALL)
    assert 0.0 < err < 0.5 * tolerance_nats(3000)


def test_base_cost_subsets(lik):
    rng = np.random.default_rng(5)
    points, w2p = random_problem(rng, 64, 1200, SHAPE)
    idx = rng.choice(1200, 333, replace=False)
    base = rng.uniform(
        0.0, 1.5 * PARAMS.alpha**2, 333
    )  # values above alpha^2 are clipped, as in the reference
    for parts in [(1, 2), (0,), ALL]:
        check(lik, points, w2p[:, list(parts)], parts, idx, base)
    # base only (all points), and a subset with default base
    check(lik, points, w2p[:, [5, 7]], (5, 7), None, rng.uniform(0, 0.36, 1200))
    check(lik, points, w2p[:, [3, 4]], (3, 4), idx[:17], None)


def test_base_cost_is_a_floor(lik):
    """With base 0 every point costs 0; with base = alpha^2 and no part nearby, alpha^2."""
    rng = np.random.default_rng(2)
    points, w2p = random_problem(rng, 20, 300, SHAPE)
    lik.set_points(points)
    assert np.all(lik.evaluate(lik.prepare(None, np.zeros(300)), w2p, ALL) == 0.0)
    far = w2p.copy()
    far[:, :, :3, 3] += 100.0  # every part 100 m away from every point
    ll = lik.evaluate(lik.prepare(), far, ALL)
    np.testing.assert_allclose(ll, -300 * np.float32(PARAMS.alpha**2) / (2 * PARAMS.sigma**2), rtol=1e-6)


@pytest.mark.parametrize("s", [1, 2, 47, 48, 49, 95, 769])
def test_padding_adds_nothing(lik, s):
    """Point counts around the vector/block/chunk sizes: padded points must add exactly 0."""
    rng = np.random.default_rng(s)
    points, w2p = random_problem(rng, 17, s, SHAPE)
    check(lik, points, w2p[:, [1, 2]], (1, 2))
    check(lik, points, w2p, ALL)


def test_sum_is_additive_over_point_sets(lik):
    """ll(A u B) = ll(A) + ll(B): no padding or chunk boundary adds or loses anything."""
    rng = np.random.default_rng(8)
    points, w2p = random_problem(rng, 50, 1000, SHAPE)
    lik.set_points(points)
    idx = rng.permutation(1000)
    a, b = idx[:389], idx[389:]
    whole = lik.evaluate(lik.prepare(), w2p, ALL)
    parts = lik.evaluate(lik.prepare(a), w2p, ALL) + lik.evaluate(lik.prepare(b), w2p, ALL)
    np.testing.assert_allclose(whole, parts, atol=tolerance_nats(1000))


def test_empty_and_single(lik):
    rng = np.random.default_rng(4)
    points, w2p = random_problem(rng, 9, 10, SHAPE)
    lik.set_points(points)
    assert np.array_equal(lik.evaluate(lik.prepare(np.array([], dtype=int)), w2p, ALL), np.zeros(9))
    assert lik.evaluate(lik.prepare(), w2p[:0], ALL).shape == (0,)
    lik.set_points(np.zeros((0, 3), np.float32))
    assert np.array_equal(lik.evaluate(lik.prepare(), w2p[:, [0]], (0,)), np.zeros(9))
    labels, cost = lik.associate(w2p[0])
    assert labels.shape == (0,) and cost.shape == (0,)
    assert lik.part_costs(w2p[0]).shape == (9, 0)
    check(lik, points[:1], w2p, ALL)
    check(lik, points, w2p[:1], ALL)  # m = 1


def test_non_finite_points_count_their_base(lik):
    """A NaN or infinite point is associated with no part (as in the reference): it costs its base."""
    rng = np.random.default_rng(18)
    points, w2p = random_problem(rng, 25, 200, SHAPE)
    points[::17] = np.nan
    points[5] = (np.inf, 0.0, 1.0)
    check(lik, points, w2p, ALL)
    assert np.all(np.isfinite(lik.evaluate(lik.prepare(), w2p, ALL)))


def test_resetting_points_of_other_sizes_and_old_contexts(lik):
    rng = np.random.default_rng(6)
    big, w2p = random_problem(rng, 30, 5000, SHAPE)  # beyond the first buffer sizes
    small = big[:10] + 0.01
    check(lik, big, w2p, ALL)
    check(lik, small, w2p, ALL)
    check(lik, big[:2000], w2p[:, [0]], (0,))
    # a context keeps the points it was prepared from (snapshot), like the reference's
    lik.set_points(small)
    ctx = lik.prepare()
    before = lik.evaluate(ctx, w2p, ALL)
    lik.set_points(big)
    np.testing.assert_array_equal(lik.evaluate(ctx, w2p, ALL), before)


def test_more_particles_than_buffers(device):
    lik = OpenCLLikelihood(SHAPE, PARAMS, device=device, max_particles=8, max_points=16)
    rng = np.random.default_rng(9)
    points, w2p = random_problem(rng, 300, 200, SHAPE)
    check(lik, points, w2p, ALL)
    check(lik, points, w2p[:5, [1, 2]], (1, 2))


@pytest.mark.parametrize("tuning", [
    Tuning(vec=4, block=2, chunk_points=256, local_size=64),  # a small GPU's (for_compute_units)
    Tuning(vec=1, block=1, chunk_points=32, local_size=7),
    Tuning(vec=8, block=4, chunk_points=96, local_size=5),
    Tuning(vec=16, block=3, chunk_points=768, local_size=16, rsqrt_newton=3),  # plain-operator rsqrt
    Tuning(skip_empty=1),
    Tuning(zero_copy=False),  # the GPUs' path: a write, the launch and a read per call
    Tuning(vec=4, block=2, chunk_points=32, local_size=128, zero_copy=False, pinned=True),  # a discrete GPU's
], ids=["gpu-default", "scalar", "vec8", "newton", "skip-empty", "copies", "pinned"])  # fmt: skip
def test_other_launch_shapes(device, tuning):
    lik = OpenCLLikelihood(SHAPE, PARAMS, device=device, tuning=tuning)
    rng = np.random.default_rng(tuning.vec)
    points, w2p = random_problem(rng, 70, 613, SHAPE)
    check(lik, points, w2p, ALL)
    check(lik, points, w2p[:, [6, 8]], (6, 8), np.arange(0, 613, 2), None)
    labels, cost = lik.associate(w2p[0])
    want_l, want_c = associate(lik.points, w2p[0], SHAPE, PARAMS.alpha)
    assert np.mean(labels == want_l) > 0.999
    np.testing.assert_allclose(cost[labels == want_l], want_c[labels == want_l], atol=1e-5)


def test_gpu_launch_shapes_fill_the_device_and_respect_its_limits():
    """For_compute_units (the non-CPU devices' shape): a typical call (the torso's 500 points,
    2000 particles) makes >= 4 work-groups per compute unit where 32-point chunks allow it."""
    for units, max_group in ((132, 1024), (80, 1024), (30, 256), (8, 256), (1, 64), (16, 32)):
        t = Tuning.for_compute_units(units, max_group, max_group)
        assert 32 <= t.chunk_points <= 256 and t.chunk_points % (t.vec * t.block) == 0
        assert t.local_size == min(128, max_group) and t.zero_copy is False
        groups = -(-500 // t.chunk_points) * -(-2000 // t.local_size)
        assert groups >= min(4 * units, -(-500 // 32) * -(-2000 // t.local_size)), (units, t, groups)
    h100 = Tuning.for_compute_units(132, 1024, 1024)
    assert (h100.chunk_points, h100.local_size) == (32, 128)  # 16 chunks x 16 groups = 256 groups
    assert Tuning.for_compute_units(8, 1024, 1024).chunk_points == 248  # 2 chunks x 16 groups = 32


def test_local_size_is_capped_at_the_kernels_own_limit(device, monkeypatch):
    import pyopencl as cl

    real = cl.Kernel.get_work_group_info

    def limited(self, param, dev):
        v = real(self, param, dev)
        return min(v, 24) if param == cl.kernel_work_group_info.WORK_GROUP_SIZE else v

    try:
        monkeypatch.setattr(cl.Kernel, "get_work_group_info", limited)
    except (AttributeError, TypeError):
        pytest.skip("pyopencl.Kernel.get_work_group_info cannot be replaced here")
    lik = OpenCLLikelihood(SHAPE, PARAMS, device=device, tuning=Tuning(local_size=64))
    rng = np.random.default_rng(12)
    points, w2p = random_problem(rng, 90, 300, SHAPE)
    check(lik, points, w2p, ALL)
    assert lik.tuning.local_size == 24


def test_zero_copy_is_refused_where_it_is_not_real(device):
    import pyopencl as cl

    lik = OpenCLLikelihood(SHAPE, PARAMS, device=device)
    if lik.zero_copy:
        pytest.skip("zero copy is real on this device")
    with pytest.raises(CLError, match="zero copy asked for"):
        OpenCLLikelihood(SHAPE, PARAMS, device=device, tuning=replace(lik.tuning, zero_copy=True))
    assert not (lik.device.type & cl.device_type.CPU and lik.device.host_unified_memory)


def test_point_buffers_are_reused_frame_after_frame(lik):
    """The per-partition uploads come from a pool: a frame's buffers serve the next frames
    once its contexts are gone, so no buffer is made per frame in steady state."""
    rng = np.random.default_rng(13)
    made = []
    import pyopencl as cl

    for _ in range(6):
        points, w2p = random_problem(rng, 40, 400, SHAPE)
        lik.set_points(points)
        ctxs = [lik.prepare(np.arange(0, 400, k)) for k in (1, 2, 3)]
        made.append({c.buffer.int_ptr for c in ctxs} | {lik.prepare().buffer.int_ptr})
        for c in ctxs:
            lik.evaluate(c, w2p, ALL)
        del ctxs
    assert made[-1] <= made[-2] | made[-3]  # steady state: the same buffers again
    assert len(set().union(*made)) <= 12
    assert all(isinstance(b, int) for b in made[-1]) and cl is not None


def test_zero_copy_gives_the_copying_paths_numbers(device):
    """Buffers over host memory (one launch and one finish per call) and device buffers with
    explicit copies give bit-identical results for every kind of call, calls in a row
    included (each must see its own inputs, not the last call's); on a CPU device sharing
    the host's memory the probe finds zero copy usable."""
    import pyopencl as cl

    fast = OpenCLLikelihood(SHAPE, PARAMS, device=device)
    dev = fast.device
    if dev.type & cl.device_type.CPU and dev.host_unified_memory:
        assert fast.zero_copy is True
    if not fast.zero_copy:
        # buffers over host memory without map/unmap are only coherent where the device really
        # works in the host's memory (the start-up probe): a discrete GPU keeps its own copy
        pytest.skip(f"zero copy is not real on {dev.name.strip()} (the probe says no)")
    slow = OpenCLLikelihood(SHAPE, PARAMS, device=device, tuning=replace(fast.tuning, zero_copy=False))
    forced = OpenCLLikelihood(SHAPE, PARAMS, device=device, tuning=replace(fast.tuning, zero_copy=True))
    assert slow.zero_copy is False and forced.zero_copy is True
    rng = np.random.default_rng(31)
    points, w2p = random_problem(rng, 300, 700, SHAPE)
    R_t, root, angles, _ = _limb_problem(rng, "rarm", 300, 10)
    torso = rng.normal(0.0, 0.05, (300, 6)) + [0.4, -0.3, 0.95, 0.7, 0.0, 0.0]
    results = []
    for lik in (fast, slow, forced):
        lik.set_points(points)
        ctx = lik.prepare(np.arange(0, 700, 3), np.linspace(0.0, 1.0, 234))
        out = [lik.evaluate(ctx, w2p, ALL), lik.evaluate(ctx, w2p[:7, [1, 2]], (1, 2)),
               lik.evaluate_limb(ctx, "rarm", R_t, root, angles, DIMS),
               lik.evaluate_limbs([ctx, lik.prepare(np.arange(5, 400), None)], ["rarm", "larm"], R_t,
                                  np.stack([root, root + [0.0, 0.3, 0.0]]), np.stack([angles, angles[::-1]]),
                                  DIMS),
               lik.evaluate_torso(ctx, torso, None, (0,)), lik.part_costs(w2p[0]), *lik.associate(w2p[1])]
        results.append(out)
    for other in results[1:]:
        for a, b in zip(results[0], other, strict=True):
            np.testing.assert_array_equal(a, b)
    assert not np.array_equal(results[0][0][:7], results[0][1])  # the calls differ: no stale inputs


# ---------------------------------------------------------------- limb partitions (transforms on the device)


def _limb_problem(rng, name, m, n):
    """A torso pose, ``(n, 3)`` points around the body and ``(m, 4)`` limb angles across the limits."""
    from mdcad.model.kinematics import LOWER, PARTITIONS, limb_root, torso_frame

    x = rest_pose(position=(0.4, -0.3, 0.95), yaw=0.7)
    x[4], x[5] = 0.15, -0.1
    R, pelvis = torso_frame(x[None, 0:6])
    root = limb_root(name, R, pelvis, DIMS)[0]
    dof = list(PARTITIONS[name])
    angles = rng.uniform(LOWER[dof], np.minimum(LOWER[dof] + 2.5, np.pi), size=(m, 4))
    centre = np.array([0.4, -0.3, 0.9])
    points = (centre + rng.normal(size=(n, 3)) * [0.35, 0.35, 0.5]).astype(np.float32)
    return R[0], root, angles, points


@pytest.mark.parametrize("name", ["rarm", "larm", "rleg", "lleg"])
@pytest.mark.parametrize("k", [1, 2])
def test_limb_transforms_on_the_device_match_the_reference(lik, name, k):
    """``evaluate_limb`` (M_q built in the kernel from the angles) = the reference on
    ``limb_world_to_part``'s transforms, within the same tolerance, on a subset with base costs."""
    from mdcad.model.kinematics import limb_world_to_part

    rng = np.random.default_rng(len(name) + 10 * k + ord(name[0]))
    R_t, root, angles, points = _limb_problem(rng, name, 333, 900)
    index = np.sort(rng.choice(900, 611, replace=False))
    base = rng.uniform(0.0, 1.2, 611)  # some above alpha^2: clipped, as in prepare()
    ref = NumpyLikelihood(SHAPE, PARAMS)
    lik.set_points(points)
    ref.set_points(points)
    ctx = lik.prepare(index, base)
    got = lik.evaluate_limb(ctx, name, R_t, root, angles, DIMS, k)
    want = ref.evaluate_limb(ref.prepare(index, base), name, R_t, root, angles, DIMS, k)
    W = limb_world_to_part(name, R_t, root, angles, DIMS, k)
    parts = PARTITION_PARTS[name][:k]
    floor = np.minimum(base, 1.0).astype(np.float32)
    slack = discontinuity_slack(points[index], W, parts, SHAPE, PARAMS, floor, eps=EPS)
    assert got.shape == (333,) and np.ptp(want) > 5.0  # the angles really move the limb
    assert np.all(np.abs(got - want) - slack <= tolerance_nats(611))
    # and the same numbers as the host-built transforms on the device
    assert np.all(np.abs(got - lik.evaluate(ctx, W, parts)) - slack <= tolerance_nats(611))


def test_limbs_side_by_side_match_each_limb_alone(lik):
    """``evaluate_limbs`` (the limbs in one launch, each on its own points and base costs,
    arms and legs with their own part classes) gives row by row the numbers of
    ``evaluate_limb``, and the reference's within tolerance;
    the order of the limbs, a limb with no points and a second call on the same contexts
    (the kept shared buffer) change nothing."""
    rng = np.random.default_rng(77)
    names = ["rarm", "larm", "rleg", "lleg"]
    R_t, _, _, points = _limb_problem(rng, "rarm", 1, 1500)
    roots, angles = [], []
    for name in names:
        _, root, a, _ = _limb_problem(rng, name, 301, 1)
        roots.append(root)
        angles.append(a)
    roots, angles = np.stack(roots), np.stack(angles)
    ref = NumpyLikelihood(SHAPE, PARAMS)
    lik.set_points(points)
    ref.set_points(points)
    sizes = [40, 700, 333, 0]
    subsets = [(np.sort(rng.choice(1500, s, replace=False)), rng.uniform(0.0, 1.0, s)) for s in sizes]
    ctxs = [lik.prepare(i, b) for i, b in subsets]
    alone = np.stack([lik.evaluate_limb(c, n, R_t, r, a, DIMS)
                      for c, n, r, a in zip(ctxs, names, roots, angles, strict=True)])  # fmt: skip
    got = lik.evaluate_limbs(ctxs, names, R_t, roots, angles, DIMS)
    assert got.shape == (4, 301) and np.array_equal(got, alone)
    assert np.array_equal(lik.evaluate_limbs(ctxs, names, R_t, roots, angles, DIMS), got)
    rev = lik.evaluate_limbs(ctxs[::-1], names[::-1], R_t, roots[::-1], angles[::-1], DIMS)
    assert np.array_equal(rev[::-1], got)
    # an arm and a leg (two kinds, one launch of limbs2_cost_sums), and the kinds interleaved
    pair = lik.evaluate_limbs([ctxs[0], ctxs[2]], ["rarm", "rleg"], R_t, roots[[0, 2]], angles[[0, 2]], DIMS)
    assert np.array_equal(pair, alone[[0, 2]])
    order = [2, 0, 3, 1]
    mixed = lik.evaluate_limbs([ctxs[i] for i in order], [names[i] for i in order], R_t, roots[order],
                               angles[order], DIMS)  # fmt: skip
    assert np.array_equal(mixed, alone[order])
    assert np.all(got[3] == 0.0)  # no points: every particle scores 0
    want = ref.evaluate_limbs([ref.prepare(i, b) for i, b in subsets], names, R_t, roots, angles, DIMS)
    from mdcad.model.kinematics import limb_world_to_part

    for row, (name, (idx, base)) in enumerate(zip(names, subsets, strict=True)):
        if len(idx) == 0:
            continue
        W = limb_world_to_part(name, R_t, roots[row], angles[row], DIMS)
        slack = discontinuity_slack(points[idx], W, PARTITION_PARTS[name], SHAPE, PARAMS,
                                    base.astype(np.float32), eps=EPS)  # fmt: skip
        assert np.ptp(want[row]) > 1.0
        assert np.all(np.abs(got[row] - want[row]) - slack <= tolerance_nats(len(idx)))
    with pytest.raises(ValueError, match="distinct limb names"):
        lik.evaluate_limbs(ctxs[:2], ["rarm", "rarm"], R_t, roots[:2], angles[:2], DIMS)
    with pytest.raises(ValueError, match=r"\(2, m, 4\)"):
        lik.evaluate_limbs(ctxs[:2], names[:2], R_t, roots[:2], angles[:2, :, :3], DIMS)


@pytest.mark.parametrize("riders", [(), (1, 3, 5, 6), (2, 8), (1, 3, 5, 6, HEAD)],
                         ids=["alone", "limb-roots", "others", "limb-roots-head"])  # fmt: skip
def test_torso_transforms_on_the_device_match_the_reference(lik, riders):
    """``evaluate_torso`` (M_q built in the kernel from the six torso DOF, riders composed with
    their fixed transforms) = the reference on ``torso_world_to_part``'s transforms."""
    from mdcad.model.kinematics import rigid_inverse, torso_world_to_part

    rng = np.random.default_rng(31 + len(riders))
    x = rest_pose(position=(0.4, -0.3, 0.95), yaw=0.7)
    x[6:22] = rng.uniform(0.0, 1.0, 16)
    T = forward_kinematics(x, DIMS).transforms[0]
    # part -> torso; the head's shape frame is the torso's
    rel = None
    if riders:
        rel = np.stack([np.eye(4) if q == HEAD else rigid_inverse(T[0]) @ T[q] for q in riders])
    parts = (0, *riders)
    torso = x[0:6] + rng.normal(size=(257, 6)) * [0.08, 0.08, 0.05, 1.0, 0.3, 0.3]
    points = (np.array([0.4, -0.3, 1.0]) + rng.normal(size=(1200, 3)) * [0.35, 0.35, 0.5]).astype(np.float32)
    index = np.sort(rng.choice(1200, 801, replace=False))
    base = rng.uniform(0.0, 1.0, 801).astype(np.float32)
    ref = NumpyLikelihood(SHAPE, PARAMS)
    lik.set_points(points)
    ref.set_points(points)
    got = lik.evaluate_torso(lik.prepare(index, base), torso, rel, parts)
    want = ref.evaluate_torso(ref.prepare(index, base), torso, rel, parts)
    W = torso_world_to_part(torso, rel)
    slack = discontinuity_slack(points[index], W, parts, SHAPE, PARAMS, base, eps=EPS)
    assert got.shape == (257,) and np.ptp(want) > 20.0
    assert np.all(np.abs(got - want) - slack <= tolerance_nats(801))


def test_torso_bad_arguments(lik):
    lik.set_points(np.zeros((10, 3), np.float32))
    ctx = lik.prepare()
    torso = np.zeros((3, 6))
    with pytest.raises(ValueError, match="must be 0"):
        lik.evaluate_torso(ctx, torso, None, (1,))
    with pytest.raises(ValueError, match=r"rel must have shape \(2, 4, 4\)"):
        lik.evaluate_torso(ctx, torso, np.tile(np.eye(4), (1, 1, 1)), (0, 1, 2))
    with pytest.raises(ValueError, match=r"\(m, 6\)"):
        lik.evaluate_torso(ctx, torso[:, :5], None, (0,))


def test_limb_bad_arguments(lik):
    rng = np.random.default_rng(5)
    R_t, root, angles, points = _limb_problem(rng, "rarm", 4, 50)
    lik.set_points(points)
    ctx = lik.prepare()
    with pytest.raises(ValueError, match="unknown limb"):
        lik.evaluate_limb(ctx, "tail", R_t, root, angles, DIMS)
    with pytest.raises(ValueError, match="k=3"):
        lik.evaluate_limb(ctx, "rarm", R_t, root, angles, DIMS, 3)
    with pytest.raises(ValueError, match=r"\(m, 4\)"):
        lik.evaluate_limb(ctx, "rarm", R_t, root, angles[:, :3], DIMS)
    assert lik.evaluate_limb(ctx, "rarm", R_t, root, angles[:0], DIMS).shape == (0,)


def test_points_on_area_of_interest_edges(lik):
    """Points exactly on z-range edges: any disagreement is covered by the stated slack."""
    rng = np.random.default_rng(12)
    x0 = rest_pose(position=(0.3, -0.2, 0.95), yaw=0.4)
    fk = forward_kinematics(x0, DIMS)
    pts = []
    for q, p in enumerate(SHAPE.parts):
        for zs in (max(0.0, p.aoi_lo), min(p.length, p.aoi_hi)):
            ang = rng.uniform(0, 2 * np.pi, 20)
            r = p.a_front * rng.uniform(0.6, 1.4, 20)
            local = np.stack([r * np.cos(ang), r * np.sin(ang), np.full(20, zs + p.z0)], -1)
            pts.append(local @ fk.transforms[0, q, :3, :3].T + fk.transforms[0, q, :3, 3])
    points = np.concatenate(pts).astype(np.float32)
    poses = np.repeat(x0[None], 8, axis=0)
    poses[1:, :3] += rng.normal(0, 1e-7, (7, 3))  # sub-micrometre shifts: points stay on the edges
    w2p = forward_kinematics(poses, DIMS).world_to_part()
    check(lik, points, w2p, ALL)
    slack = discontinuity_slack(points, w2p, ALL, SHAPE, PARAMS, eps=EPS)
    assert np.all(slack > 0)  # the test really puts points on edges


def test_other_shapes_and_classes(device):
    """A taller subject, then set_shape with radii scaled; a cylinder made general by an unequal radius."""
    dims = BodyDimensions.standard(1.95)
    shape = ShapeModel.from_dimensions(dims)
    lik = OpenCLLikelihood(shape, LikelihoodParams(alpha=0.5, sigma=0.2), device=device)
    rng = np.random.default_rng(13)
    points, w2p = random_problem(rng, 33, 400, shape, dims=dims)
    check(lik, points, w2p, ALL, shape=shape)
    wider = shape.scaled(1.2)
    lik.set_shape(wider)
    check(lik, points, w2p, ALL, shape=wider)

    parts = list(shape.parts)
    parts[2] = replace(parts[2], b_left=parts[2].b_left * 1.3)
    odd = ShapeModel(tuple(parts))
    assert part_classes(shape.packed())[2] == 0 and part_classes(odd.packed())[2] == 1
    lik.set_shape(odd)
    check(lik, points, w2p[:, [1, 2]], (1, 2), shape=odd)


#: The torso partition's parts: torso, upper arms and legs, and the head (torso frame).
TORSO_HEAD = (0, 1, 3, 5, 6, HEAD)


def _with_head(w2p, parts):
    """``(m, k, 4, 4)`` transforms of ``parts`` from ``(m, 9, 4, 4)``: the head's is the torso's."""
    return np.ascontiguousarray(w2p[:, [0 if q == HEAD else q for q in parts]])


def _head_points(rng, w2p, s):
    """``(s, 3)`` world points in a box around the head of the first pose (inside, on and
    outside its surface, across the ends of its band)."""
    h = SHAPE.head
    local = np.stack([rng.uniform(-1.8, 1.8, s) * h.a_front, rng.uniform(-1.8, 1.8, s) * h.b_left,
                      h.z0 + rng.uniform(-0.2, 1.2, s) * h.length, np.ones(s)], -1)  # fmt: skip
    return (local @ np.linalg.inv(w2p[0, 0]).T)[:, :3]


def test_head_matches_reference(lik):
    """The head (index HEAD, in the torso's frame) scored alone, with the torso, and in the
    torso partition, with base costs: kernel and reference agree, and the head counts."""
    rng = np.random.default_rng(19)
    points, w2p = random_problem(rng, 150, 700, SHAPE)
    points = np.concatenate([points, _head_points(rng, w2p, 300)]).astype(np.float32)
    for parts in [(HEAD,), (HEAD, 0), TORSO_HEAD]:
        check(lik, points, _with_head(w2p, parts), parts)
    idx = rng.choice(len(points), 400, replace=False)
    check(lik, points, _with_head(w2p, TORSO_HEAD), TORSO_HEAD, idx, rng.uniform(0, 1.2, 400))
    lik.set_points(points)
    ctx = lik.prepare()
    with_head = lik.evaluate(ctx, _with_head(w2p, TORSO_HEAD), TORSO_HEAD)
    without = lik.evaluate(ctx, _with_head(w2p, TORSO_HEAD[:-1]), TORSO_HEAD[:-1])
    assert np.all(with_head >= without - 1e-9) and np.mean(with_head > without + 1.0) > 0.9


def test_associate_matches_reference(lik):
    rng = np.random.default_rng(14)
    points, w2p = random_problem(rng, 3, 3000, SHAPE)
    lik.set_points(points)
    for i in range(3):
        labels, cost = lik.associate(w2p[i])
        want_l, want_c = associate(lik.points, w2p[i], SHAPE, PARAMS.alpha)
        assert labels.dtype == np.int64 and labels.shape == (3000,) and cost.shape == (3000,)
        assert (want_l >= 0).mean() > 0.1  # a meaningful share is associated
        # labels may differ only at ties between parts or at AOI edges (float32 vs float64)
        same = labels == want_l
        assert same.mean() > 0.999
        np.testing.assert_allclose(cost[same], want_c[same], atol=1e-5)
        assert np.all(np.abs(cost[~same] - want_c[~same]) < PARAMS.alpha**2)
        # every part's cost of every point, and its consistency with associate
        C = lik.part_costs(w2p[i])
        assert C.shape == (9, 3000) and C.dtype == np.float64
        np.testing.assert_allclose(C.min(axis=0), cost, atol=1e-7)
        ref_costs = reference_part_costs(lik.points, w2p[i], SHAPE, PARAMS.alpha)
        for q in range(9):
            close = np.abs(C[q] - ref_costs[q]) < 1e-5
            assert close.mean() > 0.999, f"part {q}"


# ---------------------------------------------------------------- real and simulated inputs


def _kinect_cloud(path, rng) -> np.ndarray:
    depth = np.fromfile(path, dtype="<u2").reshape(480, 640).astype(np.float64) * 0.001
    cam = Camera("k", **KINECT_V1, T_world_camera=look_at((0.4, -2.2, 1.3), (0.4, 0.0, 1.1)))
    pts, _ = cam.depth_to_points(depth, step=5)
    return cam.to_world(pts.astype(np.float64)).astype(np.float32)


def _poses_near(points, rng, m):
    c = points.mean(axis=0)
    poses = np.repeat(rest_pose(position=(c[0], c[1], c[2] - 0.35), yaw=np.pi / 2)[None], m, axis=0)
    poses[:, :3] += rng.normal(0, 0.05, (m, 3))
    poses[:, 3:] += rng.normal(0, 0.15, (m, DOF - 3))
    return forward_kinematics(poses, DIMS).world_to_part()


def test_real_kinect_frames(lik, shared_data):
    files = sorted((shared_data / "kinect").glob("skeltrack-depth-data-*.u16"))
    assert files, "no skeltrack frames in shared data"
    rng = np.random.default_rng(15)
    for path in files[:2]:
        points = _kinect_cloud(path, rng)
        assert len(points) > 500
        w2p = _poses_near(points, rng, 40)
        check(lik, points, w2p, ALL)
        check(lik, points, w2p[:, [3, 4]], (3, 4))
        labels, _ = lik.associate(w2p[0])
        want, _ = associate(lik.points, w2p[0], SHAPE, PARAMS.alpha)
        assert np.mean(labels == want) > 0.999


def test_simulated_recording_frame(lik):
    sim = pytest.importorskip("mdcad.sim")
    if not hasattr(sim, "SimulatedRig"):
        pytest.skip("mdcad.sim has no SimulatedRig")
    rig = sim.SimulatedRig(cameras=2, seed=0)
    clouds = []
    for cam in rig.cameras:
        depth, _ = rig.render(cam.name, 1.0)
        pts, _ = cam.depth_to_points(depth, step=4)
        clouds.append(cam.to_world(pts.astype(np.float64)))
    points = np.concatenate(clouds).astype(np.float32)
    person = rig.joints_at(1.0).reshape(-1, 3).mean(axis=0)
    # the person and what surrounds it (floor, a wall within reach), not the whole room
    points = points[np.linalg.norm(points[:, :2] - person[:2], axis=1) < 1.2]
    assert 1000 < len(points) < 20000
    rng = np.random.default_rng(16)
    w2p = _poses_near(points[points[:, 2] > 0.05], rng, 30)
    check(lik, points, w2p, ALL)
    check(lik, points, w2p[:, [0]], (0,))
    check(lik, points, _with_head(w2p, TORSO_HEAD), TORSO_HEAD)


def test_bad_arguments(lik, device):
    rng = np.random.default_rng(17)
    points, w2p = random_problem(rng, 4, 20, SHAPE)
    lik.set_points(points)
    ctx = lik.prepare()
    with pytest.raises(ValueError, match=r"\(m, 2, 4, 4\)"):
        lik.evaluate(ctx, w2p, (1, 2))
    with pytest.raises(ValueError, match="distinct"):
        lik.evaluate(ctx, w2p[:, [1, 1]], (1, 1))
    with pytest.raises(ValueError, match="distinct"):
        lik.evaluate(ctx, w2p[:, [0]], (HEAD + 1,))
    headless = OpenCLLikelihood(ShapeModel(SHAPE.parts), PARAMS, device=device)
    headless.set_points(points)
    with pytest.raises(ValueError, match="distinct"):
        headless.evaluate(headless.prepare(), w2p[:, [0]], (HEAD,))
    with pytest.raises(IndexError, match="out of range"):
        lik.prepare(np.array([0, 20]))
    with pytest.raises(ValueError, match="base_cost has 3 values for 2 points"):
        lik.prepare(np.array([0, 1]), np.zeros(3))
    with pytest.raises(ValueError, match=r"shape \(n, 3\)"):
        lik.set_points(np.zeros((5, 2)))
    with pytest.raises(ValueError, match=r"\(9, 4, 4\)"):
        lik.associate(w2p[:, :2])
    with pytest.raises(ValueError, match=r"\(9, 4, 4\)"):
        lik.part_costs(w2p[0, :3])
    other = OpenCLLikelihood(SHAPE, PARAMS, device=device)
    other.set_points(points)
    with pytest.raises(ValueError, match="this likelihood's prepare"):
        lik.evaluate(other.prepare(), w2p, ALL)
    with pytest.raises(CLError, match="invalid OpenCL tuning"):
        OpenCLLikelihood(SHAPE, PARAMS, device=device, tuning=Tuning(vec=3))


def test_build_error_names_file_options_device_and_keeps_log(lik):
    with pytest.raises(CLError) as info:
        kernels.build_program(lik.context, "likelihood.cl", {"VEC": 16, "BLOCK": 7})  # no NPARTS, bad BLOCK
    msg = str(info.value)
    assert "likelihood.cl" in msg and "-DBLOCK=7" in msg and lik.device.name.strip() in msg
    assert "NPARTS must be defined" in info.value.build_log
    assert info.value.options[0] == "-I"


def test_a_thread_in_a_build_is_named_until_the_build_ends(lik, monkeypatch):
    """kernels.building_threads() names the threads inside a build (the daemon's exit names a
    thread it could not stop because of one), for a build that succeeds and one that fails."""
    import threading

    seen = []

    def build(cl, context, source, options):
        seen.append(kernels.building_threads())
        if "-DFAIL=1" in options:
            raise cl.Error("failed on purpose")
        return "program"

    monkeypatch.setattr(kernels, "_build_retrying", build)
    th = threading.Thread(target=kernels.build_program, args=(lik.context, "likelihood.cl", {"X": 1}),
                          name="track")  # fmt: skip
    th.start()
    th.join()
    with pytest.raises(CLError):
        kernels.build_program(lik.context, "likelihood.cl", {"FAIL": 1})
    assert seen == [{"track"}, {threading.current_thread().name}]
    assert kernels.building_threads() == set()
    kernels.clear_cache()


def test_loader_finds_sources_and_reports_missing():
    d = kernels.cl_dir()
    assert (d / "likelihood.cl").is_file() and (d / "shape.h").is_file()
    assert '#include "shape.h"' in kernels.read_source("likelihood.cl")
    with pytest.raises(CLError, match="cannot read OpenCL source .*nonexistent.cl"):
        kernels.read_source("nonexistent.cl")
    assert kernels.build_options({"A": 1.5, "B": True, "C": 3})[2:] == ["-DA=1.5f", "-DB=1", "-DC=3"]


def test_loader_prefers_the_installed_copy(tmp_path, monkeypatch):
    """A wheel carries cl/ as mdcad/cl (pyproject force-include); the source tree is the fallback."""
    import shutil

    src = kernels.cl_dir()
    shutil.copytree(src, tmp_path / "cl")
    monkeypatch.setattr(kernels.importlib.resources, "files", lambda name: tmp_path)
    assert kernels.cl_dir() == tmp_path / "cl"
    shutil.rmtree(tmp_path / "cl")
    assert kernels.cl_dir() == kernels._SOURCE_TREE_CL


def test_a_kernel_cache_race_is_retried_and_a_compile_error_is_not():
    """PoCL's kernel cache can lose a temporary file to another process building the same
    program: that build is retried; a real compile error is raised at once."""

    class Error(Exception):
        pass

    class FakeCL:
        def __init__(self, failures):
            self.Error, self.failures, self.builds = Error, list(failures), 0

        def Program(self, context, source):  # noqa: N802 - pyopencl's name
            fake = self

            class P:
                def build(self, options=()):
                    fake.builds += 1
                    if fake.failures:
                        raise Error(fake.failures.pop(0))
                    return "built"

            return P()

    race = "error: <invalid loc>: unable to rename temporary '/x.tmp' to output file '/x.cl'"
    cl = FakeCL([race, race])
    assert kernels._build_retrying(cl, None, "src", []) == "built" and cl.builds == 3
    cl = FakeCL(["error: use of undeclared identifier 'x'"])
    with pytest.raises(Error, match="undeclared"):
        kernels._build_retrying(cl, None, "src", [])
    assert cl.builds == 1
    cl = FakeCL([race] * 5)
    with pytest.raises(Error, match="rename temporary"):
        kernels._build_retrying(cl, None, "src", [])
    assert cl.builds == kernels.BUILD_RETRIES


_BUILD_ONCE = """
import pyopencl as cl
from mdcad.likelihood import kernels
from mdcad.likelihood.device import choose_device
ctx = cl.Context([choose_device().device])
prg = kernels.build_program(ctx, "likelihood.cl", {"NPARTS": 3, "VEC": 16})
print("built")
print(prg.get_build_info(ctx.devices[0], cl.program_build_info.OPTIONS).split())
"""


@pytest.mark.parametrize("verbose", ["", "1"])
def test_a_fresh_kernel_build_prints_nothing_unless_asked(device, tmp_path, verbose):
    """PoCL's compiler writes "N warnings generated." to the process's stderr on every build it
    does not find in its cache; a first `mdcad track` or `mdcad run` printed eight such lines.
    The build passes the OpenCL option -w unless MDCAD_CL_VERBOSE asks for the compiler's output,
    which then still shows (so this checks the build that printed them). Where the compiler
    has nothing to say (an AVX-512 CPU passes the 16-wide vectors in registers: no -Wpsabi
    note) the verbose build is told by its options alone."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "POCL_CACHE_DIR": str(tmp_path / f"cache{verbose}"), "MDCAD_CL_VERBOSE": verbose}
    out = subprocess.run([sys.executable, "-c", _BUILD_ONCE], capture_output=True, text=True, env=env,
                         timeout=600, check=True)  # fmt: skip
    lines = out.stdout.strip().splitlines()
    assert lines[0] == "built"
    options = ast.literal_eval(lines[1])
    if verbose:
        assert "-w" not in options  # the compiler's warnings, if it has any, reach stderr
    else:
        assert "-w" in options and out.stderr == ""
