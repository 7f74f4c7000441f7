"""The simulated person: seeded proportions, exact bone lengths, soles on the floor, ray casting,
and a rendered body that agrees with its ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from mdcad.errors import ConfigError
from mdcad.geometry import KINECT_V1, Camera, look_at
from mdcad.model.kinematics import JOINTS
from mdcad.sim import SimulatedRig
from mdcad.sim.body import Actor, Body, Surface
from mdcad.sim.motion import load_motion
from mdcad.sim.render import Rays, render_surface
from mdcad.sim.skeleton import SIM_INDEX, SIM_JOINTS, SIM_PARENT


def test_seeds_change_proportions_and_the_same_seed_repeats():
    bodies = [Body.random(np.random.default_rng(s)) for s in range(40)]
    heights = np.array([b.dims.height for b in bodies])
    assert heights.min() >= 1.55 and heights.max() <= 1.95 and heights.std() > 0.05
    ratios = np.array([b.dims.upper_arm / b.dims.height for b in bodies])
    assert ratios.std() > 0.003  # limb ratios vary, not only the overall size
    girths = np.array([b.girth for b in bodies])
    assert girths.std() > 0.05
    assert Body.random(np.random.default_rng(7)) == Body.random(np.random.default_rng(7))
    assert SimulatedRig(seed=3).subject == SimulatedRig(seed=3).subject
    assert SimulatedRig(seed=3).subject != SimulatedRig(seed=4).subject


def test_given_sizes_replace_the_drawn_ones_and_keep_the_rest_of_the_seed():
    drawn = Body.random(np.random.default_rng(5))
    given = Body.random(np.random.default_rng(5), height=1.30, girth=1.4, limb_girth=0.8)
    assert given.dims.height == 1.30 and given.girth == 1.4 and given.limb_girth == 0.8
    k = 1.30 / drawn.dims.height
    for f in ("upper_arm", "lower_leg", "shoulder_width", "torso"):  # the seed's proportions, new height
        assert getattr(given.dims, f) == pytest.approx(getattr(drawn.dims, f) * k, rel=1e-9)
    assert given.belly == drawn.belly  # the numbers after the overridden draws are the seed's
    assert Body.random(np.random.default_rng(5), girth=drawn.girth) == drawn
    top = given.ankle_height + given.dims.lower_leg + given.dims.upper_leg + given.dims.torso
    assert top + given.head_offset + given.head_radii[2] == pytest.approx(1.30, abs=1e-9)
    for bad in ({"height": 0.5}, {"height": 2.5}, {"girth": 0.3}, {"limb_girth": 2.0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            Body.random(np.random.default_rng(5), **bad)
    assert SimulatedRig(seed=3, body={"height": 2.0}).subject.height == 2.0
    with pytest.raises(ConfigError, match="unknown key.*weight"):
        SimulatedRig(seed=3, body={"weight": 90})
    with pytest.raises(ConfigError, match="outside"):
        SimulatedRig(seed=3, body={"girth": 5})


def test_standing_height_adds_up():
    for s in range(10):
        b = Body.random(np.random.default_rng(s))
        d = b.dims
        top = b.ankle_height + d.lower_leg + d.upper_leg + d.torso + b.head_offset + b.head_radii[2]
        assert top == pytest.approx(d.height, abs=1e-9)


@pytest.mark.parametrize("motion", ["procedural-walk", "procedural-wave", "stand", "procedural-squat",
                                    "procedural-kick"])
def test_skeleton_bones_have_the_subject_dimensions_at_any_time(motion):
    body = Body.random(np.random.default_rng(5))
    actor = Actor(body, load_motion(motion))
    t = np.random.default_rng(0).uniform(0, 30, 50)  # between frames and over many loops
    sk = actor.skeleton(t)
    d = body.dims

    def dist(a, b):
        return np.linalg.norm(sk[:, SIM_INDEX[a]] - sk[:, SIM_INDEX[b]], axis=-1)

    for a, b, L in [("rshoulder", "relbow", d.upper_arm), ("lelbow", "lwrist", d.lower_arm),
                    ("rhip", "rknee", d.upper_leg), ("lknee", "lankle", d.lower_leg),
                    ("rshoulder", "lshoulder", d.shoulder_width), ("rhip", "lhip", d.hip_width),
                    ("pelvis", "neck", d.torso)]:  # fmt: skip
        assert np.allclose(dist(a, b), L, atol=1e-9), (a, b)
    # the ground truth markers are the skeleton's own wrists and ankles
    gt = actor.markers(t)
    for k, j in enumerate(("rwrist", "lwrist", "rankle", "lankle")):
        assert np.array_equal(gt[:, k], sk[:, SIM_INDEX[j]])


def test_soles_stand_on_the_floor():
    body = Body.random(np.random.default_rng(2))
    actor = Actor(body, load_motion("stand"))
    sole = body.sole_height(actor.skeleton(np.linspace(0, 12, 60)))
    assert np.abs(sole).max() < 0.01


def test_right_and_left_are_the_subjects_own():
    rig = SimulatedRig(motion="procedural-walk", seed=0)
    sk = rig.skeleton_at(1.3)
    z = sk[SIM_INDEX["neck"]] - sk[SIM_INDEX["pelvis"]]
    left = sk[SIM_INDEX["lhip"]] - sk[SIM_INDEX["rhip"]]
    fwd = np.cross(left, z)
    vel = rig.skeleton_at(1.4)[0] - rig.skeleton_at(1.2)[0]
    assert fwd @ vel > 0  # walking forwards, so 'l' joints are on the subject's left
    j14 = rig.joints_at(1.3)
    assert j14.shape == (len(JOINTS), 3)
    assert np.array_equal(j14[JOINTS.index("rwrist")], rig.groundtruth_at(1.3)[0])


def test_sphere_and_ellipsoid_ray_casting_is_exact():
    cam = Camera("c", **KINECT_V1)  # at the origin, looking along +z (camera = world here)
    rays = Rays(cam)
    sph = Surface(np.array([[0.1, -0.05, 2.0, 0.2]]), np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3)))
    z, box = render_surface(rays, sph)
    u, v = cam.project(np.array([[0.1, -0.05, 2.0]]))[0]
    assert z[int(round(v)), int(round(u))] == pytest.approx(2.0 - 0.2, abs=2e-3)
    pts, _ = cam.depth_to_points(np.where(np.isfinite(z), z, 0).astype(np.float32))
    r = np.linalg.norm(pts - [0.1, -0.05, 2.0], axis=1)
    assert np.allclose(r, 0.2, atol=1e-4)
    assert box[0] <= np.nonzero(np.isfinite(z))[1].min()
    # ellipsoid with semi-axes 0.3 (x), 0.1 (y), 0.2 (z): its nearest point is 0.2 in front
    A = np.eye(3)
    ell = Surface(np.zeros((0, 4)), np.array([[0.0, 0.0, 3.0]]), A[None], np.array([[0.3, 0.1, 0.2]]))
    z, _ = render_surface(rays, ell)
    assert z[240, 320] == pytest.approx(2.8, abs=2e-3)
    pts, _ = cam.depth_to_points(np.where(np.isfinite(z), z, 0).astype(np.float32))
    q = (pts - [0, 0, 3.0]) / [0.3, 0.1, 0.2]
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=2e-3)
    wide = np.ptp(pts[:, 0]) / np.ptp(pts[:, 1])
    assert 2.5 < wide < 3.5


def test_tapered_capsules_are_the_hull_of_their_end_spheres():
    """The analytic cone-and-spheres intersection equals a very dense chain of spheres
    (whose union converges to the same convex hull) within a millimetre."""
    cam = Camera("c", **KINECT_V1)
    rays = Rays(cam)
    caps = np.array([
        [-0.3, -0.2, 2.5, 0.25, 0.15, 2.9, 0.09, 0.04],  # tapered, oblique
        [0.1, 0.2, 2.0, 0.1, -0.3, 2.0, 0.05, 0.05],  # a cylinder across the view
        [0.0, 0.0, 3.0, 0.0, 0.0, 2.6, 0.03, 0.08],  # along the line of sight, widening
    ])  # fmt: skip
    empty = (np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3)))
    z, box = render_surface(rays, Surface(np.zeros((0, 4)), *empty, capsules=caps))
    chain = []
    for c in caps:
        a, b, ra, rb = c[:3], c[3:6], c[6], c[7]
        w = np.linspace(0, 1, 400)[:, None]
        chain.append(np.concatenate([a + w * (b - a), ra + w * (rb - ra)], axis=1))
    z2, _ = render_surface(rays, Surface(np.concatenate(chain), *empty))
    both = np.isfinite(z) & np.isfinite(z2)
    assert both.sum() > 3000
    assert (np.isfinite(z) ^ np.isfinite(z2)).sum() <= 0.01 * both.sum()  # silhouette pixels only
    diff = z2[both] - z[both]
    assert np.percentile(np.abs(diff), 99.5) < 1e-3
    assert diff.min() > -1e-6  # the chain is inside the hull, never in front
    u0, u1, v0, v1 = box
    assert np.isfinite(z[v0:v1, u0:u1]).sum() == np.isfinite(z).sum()


def _segment_distance(p, a, b):
    ab = b - a
    w = np.clip(((p[:, None, :] - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0, 1)
    return np.linalg.norm(p[:, None, :] - (a + w[..., None] * ab), axis=-1).min(axis=1)


def test_rendered_person_lies_on_its_skeleton():
    rig = SimulatedRig(cameras=2, motion="procedural-walk", seed=1)
    for t in (0.4, 3.1):
        sk = rig.skeleton_at(t)
        bones = [(k, p) for k, p in enumerate(SIM_PARENT) if p >= 0]
        a = np.array([sk[p] for _, p in bones])
        b = np.array([sk[k] for k, _ in bones])
        near_wrist = False
        for cam in rig.cameras:
            depth, labels = rig.render(cam.name, t)
            assert labels.sum() > 3000  # the person is in view of every camera
            d = np.where(labels > 0, depth, 0)
            pts, _ = cam.depth_to_points(d)
            w = cam.to_world(pts.astype(np.float64))
            dist = _segment_distance(w, a, b)
            assert np.median(dist) < 0.12
            assert np.percentile(dist, 99) < 0.30  # the torso surface is the farthest from a bone
            gt = rig.groundtruth_at(t)
            near_wrist |= bool((np.linalg.norm(w - gt[0], axis=1) < 0.08).sum() > 10)
            # background pixels are not the person: nothing labelled 0 is on the body
            bg = np.where((labels == 0) & (depth > 0), depth, 0)
            pb, _ = cam.depth_to_points(bg)
            wb = cam.to_world(pb.astype(np.float64))
            assert (_segment_distance(wb[::7], a, b) < 0.03).mean() < 0.01
        assert near_wrist  # the right hand is seen next to the ground-truth right wrist
    assert len(SIM_JOINTS) == 17


def test_body_surface_is_not_the_trackers_shape_model():
    rig = SimulatedRig(cameras=1, motion="stand", seed=0)
    cam = Camera("front", T_world_camera=look_at((3.0, 0.0, 1.0), (0.0, 0.0, 0.9)), **KINECT_V1)
    rays = Rays(cam)
    z, _ = render_surface(rays, rig.actor.surface(0.0))
    pts, _ = cam.depth_to_points(np.where(np.isfinite(z), z, 0).astype(np.float32))
    w = cam.to_world(pts.astype(np.float64))
    # head, hands and feet exist on the simulated body, beyond the tracker's 9 parts
    sk = rig.skeleton_at(0.0)
    assert w[:, 2].max() > sk[SIM_INDEX["neck"], 2] + 0.2
    assert w[:, 2].min() < 0.03
    # the forearm is a tapered capsule: thinner at the wrist than at the elbow (the tracker's arms
    # are straight cylinders)
    chains = {(a, b): (r0, r1) for a, b, r0, r1 in rig.body._chains()}
    r0, r1 = chains[("relbow", "rwrist")]
    assert r1 < 0.8 * r0
