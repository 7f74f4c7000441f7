"""The partitioned annealed particle filter (paper IV, IV-A to IV-C).

One :meth:`PartitionedFilter.track` per frame moves a :class:`~mdcad.tracker.state.Hypothesis`:

1. the torso partition (6 DOF) is annealed first, scored on the torso, the parts that move
   rigidly with it at their previous angles (``TORSO_CONTEXT``) and the head, with the
   limbs of the previous pose holding the points they explain (the base costs);
2. the torso is then fixed at its estimate and the four limb partitions (4 DOF each) are
   annealed side by side (one likelihood launch per layer scores them; with the torso fixed
   they are independent), each on the points within its reach that the other parts do not
   already explain, scoring only that limb's two parts (partitioned sampling, paper [16]).

Each partition keeps its own particle set from frame to frame; eq. (6) diffuses it at the
first annealing layer of each frame (``mdcad.tracker.apf``), after :meth:`predict` moved a
fraction of it by the recent velocity.
"""

from __future__ import annotations

import logging
import time
from collections import defaultdict

import numpy as np

from mdcad.likelihood.reference import LikelihoodParams, NumpyLikelihood
from mdcad.model.kinematics import (
    JOINT_INDEX,
    LOWER,
    PARTITION_PARTS,
    PARTITIONS,
    UPPER,
    constrain_arms,
    forward_kinematics,
    limb_end_height,
    limb_root,
    limb_transforms,
    limb_world_to_part,
    rigid_inverse,
    torso_frame,
)
from mdcad.model.shape import HEAD, ShapeModel
from mdcad.model.subject import BodyDimensions
from mdcad.tracker.apf import NormalPool, anneal, anneal_batch
from mdcad.tracker.config import TrackerConfig
from mdcad.tracker.freespace import limb_samples
from mdcad.tracker.state import Hypothesis

__all__ = ["PartitionedFilter", "make_likelihood", "search_limb", "LIMBS", "OTHER_ANKLE", "other_parts_costs",
           "TORSO_CONTEXT"]

log = logging.getLogger("mdcad.tracker")

LIMBS = ("rarm", "larm", "rleg", "lleg")
#: Indices (into the joint centres) of each limb's middle and end joints.
LIMB_JOINTS = {"rarm": [JOINT_INDEX["relbow"], JOINT_INDEX["rwrist"]],
               "larm": [JOINT_INDEX["lelbow"], JOINT_INDEX["lwrist"]],
               "rleg": [JOINT_INDEX["rknee"], JOINT_INDEX["rankle"]],
               "lleg": [JOINT_INDEX["lknee"], JOINT_INDEX["lankle"]]}  # fmt: skip
#: Parts scored in the torso partition besides the torso itself: the upper arms and legs
#: move rigidly with it at their previous angles and pin down the heading and roll that
#: the nearly elliptic trunk alone leaves loose; the head (``HEAD``, in the torso's frame)
#: pins down where the neck is: without it the trunk slides and rolls sideways almost for
#: free.
TORSO_CONTEXT = (1, 3, 5, 6)
TORSO_SCORED = (0, *TORSO_CONTEXT, HEAD)
_TORSO_REST = [q for q in range(9) if q not in TORSO_SCORED]
#: Coupled joint limits per partition, beyond the LOWER/UPPER box (the shoulders).
CONSTRAIN = {"rarm": constrain_arms, "larm": constrain_arms}
#: A point a part explains within this fraction of alpha (squared: its cost) adds at most that
#: much to any particle's eq. (8) sum: the torso and limb subsets leave it out.
EXPLAINED = 0.25
#: Each limb's reach beyond its bones (m, times the body's scale): arms, legs; and the margin
#: (m) around the reach within which points are the limb's.
REACH_ARM, REACH_LEG, REACH_MARGIN = 0.12, 0.10, 0.1
#: The other leg's ankle, whose height the support prior counts beside a leg's own
#: (``tracker.support``).
OTHER_ANKLE = {"rleg": "lankle", "lleg": "rankle"}
#: Weight of the newest velocity in the smoothed velocity (the rest: the previous one).
VELOCITY_SMOOTHING = 0.5


def other_parts_costs(C: np.ndarray, head: np.ndarray, names) -> dict:
    """Per limb of ``names``, the points' costs under every part but its own two, and under
    the head ball: the minimum over the rows of ``C`` ``(9, n)`` of the other parts and
    ``head`` ``(n,)``, from one minimum per limb (the same numbers as taking each limb's
    seven rows, in a few operations instead of a copy of seven rows per limb)."""
    own = {name: np.minimum(C[PARTITION_PARTS[name][0]], C[PARTITION_PARTS[name][1]]) for name in LIMBS}
    rest = np.minimum(C[0], head)  # the torso and the head, in no limb
    out = {}
    for name in names:
        base = rest.copy()
        for other in LIMBS:
            if other != name:
                np.minimum(base, own[other], out=base)
        out[name] = base
    return out


def make_likelihood(config: TrackerConfig, shape: ShapeModel):
    """The OpenCL likelihood on the configured device, or the NumPy reference when it is
    configured (``device: numpy``, or ``MDCAD_CL_DEVICE=numpy`` with no device configured).

    Never falls back silently: a spec that matches nothing, or no usable OpenCL device,
    raises :class:`~mdcad.errors.CLError` (``mdcad.likelihood.backend``).
    """
    from mdcad.likelihood.backend import wants_numpy

    params = LikelihoodParams(alpha=config.alpha, sigma=config.sigma)
    if wants_numpy(config.device):
        return NumpyLikelihood(shape, params)
    from mdcad.likelihood.device import choose_device
    from mdcad.likelihood.opencl import OpenCLLikelihood

    choice = choose_device(config.device or None, source="tracker.device")  # errors name the key
    return OpenCLLikelihood(shape, params, device=choice)


class PartitionedFilter:
    """The filter's parts for one person: the likelihood, the body, the random numbers, the
    motion model (eq. 6 diffusion scaled by the time since the last frame, the velocity), the
    point subsets each partition is scored on, and :meth:`track`.

    ``rng``: the tracker's one ``numpy.random.Generator`` (subsets, prediction, resampling,
    initial searches); ``normal``: the diffusion's standard normal numbers
    (:class:`~mdcad.tracker.apf.NormalPool`). ``frame``: the index of the frame whose points
    the likelihood holds (the key of the cost cache), set by the tracker.
    """

    def __init__(self, config: TrackerConfig, rng: np.random.Generator, normal: NormalPool,
                 likelihood=None, timing: dict | None = None):  # fmt: skip
        self.config = config
        self.rng = rng
        self.normal = normal
        self.lik = likelihood
        self.dims: BodyDimensions | None = None
        self.shape: ShapeModel | None = None
        self.timing: dict[str, float] = timing if timing is not None else defaultdict(float)
        self.frame = 0
        self.static: np.ndarray | None = None  # (n,) bool: this frame's points of the static scene
        self.free = None  # this frame's FreeSpace (tracker.free_space), or None
        self.dt_scale = 1.0
        self.vel: np.ndarray | None = None  # (22,) smoothed DOF velocity, per second
        self._sig = {k: np.asarray(v, dtype=np.float64) for k, v in config.sigmas.items()}
        self._cost_cache: tuple | None = None  # (frame, W, C) of the last costs call
        self._fk_cache: list = []  # (pose bytes, dims, FKResult) of the last two poses

    # ------------------------------------------------------------------ body and likelihood
    def set_dims(self, dims: BodyDimensions, shape: ShapeModel | None = None) -> None:
        """Use the body ``dims`` (the shape model and the likelihood follow; ``shape``: a shape
        model fitted to the person, ``mdcad.tracker.bodyfit``, instead of the dimensions' own)."""
        self.dims = dims
        self.shape = shape if shape is not None else ShapeModel.from_dimensions(dims)
        if self.lik is None:
            self.lik = make_likelihood(self.config, self.shape)
        else:
            self.lik.set_shape(self.shape)

    def fk(self, x: np.ndarray):
        """``forward_kinematics`` of one pose ``x`` ``(22,)``, remembered for the last two
        poses asked for (the pose reported, its checks in ``finish`` and the next frame's
        start ask for the same one); the arrays are read-only."""
        key = np.asarray(x, dtype=np.float64).tobytes()
        for k, dims, fk in self._fk_cache:
            if k == key and dims is self.dims:
                return fk
        fk = forward_kinematics(x, self.dims)
        fk.transforms.flags.writeable = False
        fk.joints.flags.writeable = False
        self._fk_cache = [(key, self.dims, fk), *self._fk_cache[:1]]
        return fk

    def timed(self, call, *args):
        """``call(*args)``, a likelihood call, its time counted in ``timing["likelihood"]``."""
        t0 = time.perf_counter()
        out = call(*args)
        self.timing["likelihood"] += time.perf_counter() - t0
        return out

    def prepare(self, index, base):
        return self.timed(self.lik.prepare, index, None if base is None else base.astype(np.float32))

    def costs(self, x=None, W=None) -> np.ndarray:
        """``(9, n)`` every part's cost (d^2 or alpha^2) of every frame point at pose ``x``
        (or for its world-to-part transforms ``W`` ``(9, 4, 4)``)."""
        if W is None:
            W = self.fk(x).world_to_part()[0]
        cached = self._cost_cache
        if cached is not None and cached[0] == self.frame and np.array_equal(cached[1], W):
            return cached[2]  # the same pose on the same frame's points (read-only)
        C = self.timed(self.lik.part_costs, W)
        C.flags.writeable = False
        self._cost_cache = (self.frame, np.array(W, copy=True), C)
        return C

    def best_costs(self, h: Hypothesis) -> np.ndarray:
        """``(n,)`` each point's cost under its best part of ``h`` (at its transforms ``h.W``)."""
        return self.costs(W=h.W).min(axis=0)

    def cost(self, h: Hypothesis) -> float:
        """The hypothesis's cost: the sum over the points of their best part's cost (eq. 8's
        negative log-likelihood, up to its scale), at its transforms ``h.W``."""
        return float(self.best_costs(h).sum())

    def explained(self, h: Hypothesis) -> float:
        """The fraction of the points some part of ``h`` explains (cost below alpha^2); the
        points of the static scene (``static``, set per frame by the tracker's clutter term) are
        not the person's and are left out."""
        ok = self.best_costs(h) < self.config.alpha**2
        if self.static is not None and not self.static.all():
            ok = ok[~self.static]
        return float(np.mean(ok))

    def head_cost(self, pts, x) -> np.ndarray:
        """Costs ``(n,)`` of the points on the head, which the 9-part model does not have.

        The head is a ball riding on the torso (``filter.head_centre``, ``filter.head_radius``);
        its scaled signed distance is the ball's version of eq. (7). It is never scored: it only
        holds the head's points in the base costs, so that a limb cannot gain by moving onto them.
        """
        d, f = self.dims, self.config.filter
        R, p = torso_frame(x[None, 0:6])
        centre = p[0] + R[0] @ np.array([0.0, 0.0, d.torso + f.head_centre * d.height])
        dist = np.linalg.norm(pts - centre, axis=1) / (f.head_radius * d.height) - 1.0  # eq. (7), a ball
        a = self.config.alpha
        return np.where(np.abs(dist) < a, dist * dist, a * a)

    def limb_score(self, name, ctx, R_t, root):
        """Score function of one limb partition: ``(m, 4)`` angles -> ``(m,)`` (``k``: its first
        ``k`` parts, 1 = the upper part alone)."""
        dims = self.dims

        def score(p, k=2):  # the likelihood builds the transforms from the angles (on the device)
            return self.timed(self.lik.evaluate_limb, ctx, name, R_t, root, p, dims, k)

        return score

    def limbs_score(self, jobs, R_t):
        """Score function of a batch of limb partitions: ``(b, m, 4)`` angles -> ``(b, m)``."""
        names = [j[0] for j in jobs]
        ctxs = [j[5] for j in jobs]
        roots = np.stack([j[3] for j in jobs])

        def score(p):  # one launch per set of alike limbs
            return self.timed(self.lik.evaluate_limbs, ctxs, names, R_t, roots, p, self.dims)

        return score

    # ------------------------------------------------------------------ point subsets
    def torso_subset(self, rest: np.ndarray) -> np.ndarray:
        """Indices of the points the torso partition is scored on, from ``rest`` ``(n,)``, the
        points' costs under the parts it holds fixed (forearms, shanks). A point that one of
        those explains well (cost below ``(alpha / 4)^2``, as for the limbs) adds at most that
        much to any particle's eq. (8) sum and is left out; of the others, all or a seeded
        random ``torso_points`` (the trunk is large; a subset pins it down as well)."""
        idx = np.nonzero(rest > (EXPLAINED * self.config.alpha) ** 2)[0]
        if len(idx) < self.config.filter.min_points:
            idx = np.arange(len(rest))  # nearly everything on the fixed parts: keep it all
        k = self.config.torso_points
        if k <= 0 or len(idx) <= k:
            return idx
        return np.sort(self.rng.choice(idx, k, replace=False))

    def limb_reach(self, name, pts, base, R_t, pelvis):
        """``(root, wide)`` of a limb whose points' costs under every other part and the head
        ball are ``base`` (:func:`other_parts_costs`): its root joint, and the indices of the
        points within its reach that those do not explain."""
        root = limb_root(name, R_t, pelvis, self.dims)[0]
        return root, self.limb_subset(name, pts, base, root)

    def limb_subset(self, name, pts, base, root) -> np.ndarray:
        """Indices of the points within the limb's reach from ``root`` that ``base`` does not
        explain; a leg's leave out the feet (below ``filter.foot_top`` of the height)."""
        d = self.dims
        reach = (d.upper_arm + d.lower_arm + REACH_ARM * d.scale) if name.endswith("arm") else (
            d.upper_leg + d.lower_leg + REACH_LEG * d.scale)  # fmt: skip
        tau = (EXPLAINED * self.config.alpha) ** 2
        near = np.einsum("ij,ij->i", pts - root, pts - root) < (reach + REACH_MARGIN) ** 2
        if name.endswith("leg"):
            # the feet, which the 9-part model lacks: a shank folded sideways or back over
            # them explains their points and beats the straight leg that stands on them
            near &= pts[:, 2] > self.config.filter.foot_top * d.height
        return np.nonzero(near & (base > tau))[0]

    def own_side(self, name, pts, idx, R_t, pelvis) -> np.ndarray:
        """The points of ``idx`` on the leg's own side of the body's mid-plane (up to
        ``filter.midline_m`` across it), where an initialisation searches the leg: from its
        whole reach, the first leg searched could settle on the other leg's points (it fits
        them as well), the second then takes the first's, and the crossed pair holds: no single
        leg can leave the other's points while the other keeps its own."""
        side = 1.0 if name[0] == "l" else -1.0  # the torso's y axis points to the subject's left
        lateral = (pts[idx] - pelvis) @ R_t[:, 1]
        return idx[side * lateral > -self.config.filter.midline_m]

    def near_limb(self, name, pts, idx, root, joints) -> np.ndarray:
        """The points of ``idx`` within ``limb_margin`` of the limb's previous bones (a
        frame's motion plus the limb's radius): the limb is scored on these only.
        ``joints``: ``(14, 3)`` the joint centres of the pose that holds those bones."""
        margin = self.config.limb_margin
        if margin <= 0 or len(idx) == 0:
            return idx
        joints = [np.asarray(root), *joints[LIMB_JOINTS[name]]]
        p = pts[idx].astype(np.float64)
        best = np.full(len(p), np.inf)
        for a, b in zip(joints[:-1], joints[1:], strict=True):
            ab = b - a
            u = np.clip((p - a) @ ab / max(ab @ ab, 1e-12), 0.0, 1.0)
            d = p - (a + u[:, None] * ab)
            best = np.minimum(best, np.einsum("ij,ij->i", d, d))
        return idx[best < margin**2]

    # ------------------------------------------------------------------ the floor carries the body
    def support_top(self, pts) -> float | None:
        """The highest an ankle may end without cost (``tracker.support``: the standing ankle
        height plus the tolerance, m above z = 0), or None when the prior is off or the cloud
        does not reach the floor (no lower legs in view)."""
        sup, d = self.config.support, self.dims
        if not sup.enabled or len(pts) == 0:
            return None
        if np.count_nonzero(pts[:, 2] < sup.seen_below * d.height) < sup.min_points:
            return None
        return self.config.filter.ankle_height * d.height + sup.tolerance

    def support_cost(self, name, R_t, root, angles, n, top, other=np.inf) -> np.ndarray:
        """``(m,)`` the support prior's cost (nats, as eq. 8's) of leg ``name`` at ``(m, 4)``
        angles scored on ``n`` points: ``n alpha^2 / (2 sigma^2) ((z - top) / softness)^2`` for
        the part of the lower of its ankle's height ``z`` and ``other`` (the other ankle's, or
        inf) above ``top``: each ``softness`` of excess as if all ``n`` were unexplained."""
        cfg = self.config
        z = limb_end_height(name, R_t, root, angles, self.dims)
        excess = np.maximum(np.minimum(z, other) - top, 0.0) / cfg.support.softness
        return n * cfg.alpha**2 / (2.0 * cfg.sigma**2) * excess * excess

    # ------------------------------------------------------------------ tracking
    def sigmas(self, name: str) -> np.ndarray:
        """``(d,)`` eq. (6)'s standard deviations of partition ``name`` for this frame: the
        per-frame ``sigmas`` scaled by the frames elapsed since the last one."""
        return self._sig[name] * self.dt_scale

    def track(self, h: Hypothesis, pts: np.ndarray, layers: int | None = None) -> None:
        """One frame of the filter on ``h`` (in place): the torso partition, then the limbs."""
        cfg = self.config
        layers = layers or cfg.layers
        x = h.x.copy()
        # torso partition: scored on the torso, the parts that move rigidly with it at their
        # previous joint angles (TORSO_CONTEXT) and the head; the other parts keep their points
        T = self.fk(x).transforms[0]
        rest = self.costs(W=rigid_inverse(T))[_TORSO_REST].min(axis=0)
        sub = self.torso_subset(rest)
        ctx = self.prepare(sub, rest[sub])
        rel = rigid_inverse(T[0]) @ T[list(TORSO_CONTEXT)]  # (k, 4, 4) part -> torso frame
        rel = np.concatenate([rel, np.eye(4)[None]])  # the head's shape frame is the torso's

        def score(p):
            return self.timed(self.lik.evaluate_torso, ctx, p, rel, TORSO_SCORED)

        # eq. (6): the torso's particles diffused with the frame's sigmas in the first layer
        P, est, _ = anneal(self.rng, h.particles["torso"], self.sigmas("torso"), layers, cfg.layer_decay,
                           cfg.survival, score, LOWER[0:6], UPPER[0:6], normal=self.normal.take)  # fmt: skip
        h.particles["torso"] = P
        x[0:6] = est
        h.x = x
        self.track_limbs(h, pts, x, layers, first_noise=True)

    def track_limbs(self, h: Hypothesis, pts, x, layers, first_noise=True, init=False, limbs=LIMBS) -> None:
        """The limb partitions of ``h`` after the torso of ``x`` (which becomes ``h.x``): in
        tracking, the four limbs are annealed side by side (one likelihood call per layer scores
        them all), each against the base costs of the pose before them; in initialisation, the
        limbs of ``limbs`` one after another (:func:`search_limb`), each
        seeing the ones before, each leg on its own half of the body."""
        cfg = self.config
        R_t, pelvis = torso_frame(x[None, 0:6])
        fk = self.fk(x)  # the limbs' previous bones: each batch moves only its own
        W, joints = fk.world_to_part()[0], fk.joints[0]
        C = self.costs(W=W)
        head = self.head_cost(pts, x)
        top = self.support_top(pts)
        for batch in [(name,) for name in limbs] if init else (LIMBS,):
            jobs, scored = [], {}
            bases = other_parts_costs(C, head, batch)
            for name in batch:
                dof = list(PARTITIONS[name])
                base = bases[name]
                root, wide = self.limb_reach(name, pts, base, R_t, pelvis)
                if init:
                    idx = self.own_side(name, pts, wide, R_t[0], pelvis[0]) if name.endswith("leg") else wide
                else:
                    idx = self.near_limb(name, pts, wide, root, joints)
                if len(idx) < cfg.filter.min_limb_points and not init:
                    continue  # limb not seen: keep its previous estimate
                jobs.append((name, dof, base, root, wide, self.prepare(idx, base[idx])))
                scored[name] = len(idx)
            if not jobs:
                continue
            if init:
                (name, dof, _, root, _, ctx), = jobs
                score = self.freed(self.limb_score(name, ctx, R_t[0], root), name, R_t[0], root)
                if top is not None and name.endswith("leg"):  # each leg stands in an initialisation
                    score = self.supported(score, name, R_t[0], root, scored[name], top)
                P, est = search_limb(self, score, LOWER[dof], UPPER[dof], layers, CONSTRAIN.get(name))
                Ps, ests = [P], [est]
            else:
                names = [j[0] for j in jobs]
                score = self._freed_batch(self.limbs_score(jobs, R_t[0]), jobs, R_t[0])
                if top is not None and cfg.support.tracking and any(n.endswith("leg") for n in names):
                    score = self._supported_batch(score, jobs, scored, R_t[0], joints, top)
                # eq. (6): each limb's particles diffused with its sigmas in the first layer
                Ps, ests, _ = anneal_batch(
                    self.rng, np.stack([h.particles[n] for n in names]),
                    np.stack([self.sigmas(n) for n in names]), layers, cfg.layer_decay, cfg.survival,
                    score,
                    np.stack([LOWER[j[1]] for j in jobs]), np.stack([UPPER[j[1]] for j in jobs]),
                    first_noise=first_noise, constrain=[CONSTRAIN.get(n) for n in names],
                    normal=self.normal.take)  # fmt: skip
            for (name, dof, _, root, _, _), est in zip(jobs, ests, strict=True):
                x[dof] = est
                W[list(PARTITION_PARTS[name])] = limb_world_to_part(name, R_t[0], root, est[None],
                                                                    self.dims)[0]  # fmt: skip
            C = self.costs(W=W)
            for (name, _, _, _, _, _), P in zip(jobs, Ps, strict=True):
                h.particles[name] = np.array(P)
        h.x = x
        h.W = W

    # ------------------------------------------------------------------ free space
    def free_cost(self, name, R_t, root, angles, k=2) -> np.ndarray:
        """``(m,)`` the free-space cost (nats, as eq. 8's) of limb ``name`` at ``(m, 4)``
        ``angles``, its first ``k`` parts: ``points`` unexplained points per sample of its
        bones that a camera sees through (:mod:`mdcad.tracker.freespace`)."""
        cfg = self.config
        fs = cfg.free_space
        a = np.atleast_2d(angles)
        if self.free is None:
            return np.zeros(len(a))
        T, _ = limb_transforms(name, R_t, root, a, self.dims)
        d = self.dims
        lengths = (d.upper_arm, d.lower_arm) if name.endswith("arm") else (d.upper_leg, d.lower_leg)
        X = limb_samples(T[:, :k], lengths[:k], fs.fractions)
        n = self.free.count(X).sum(axis=1)
        return fs.points * cfg.alpha**2 / (2.0 * cfg.sigma**2) * n

    def freed(self, score, name, R_t, root):
        """``score`` (a limb search's, ``(m, 4) -> (m,)`` on ``k`` parts) less the free-space
        cost of those parts."""
        if self.free is None:
            return score

        def freed(p, k=2):
            return score(p, k=k) - self.free_cost(name, R_t, root, p, k)

        return freed

    def _freed_batch(self, score, jobs, R_t):
        """``score`` of a tracked batch of limbs less each limb's free-space cost."""
        if self.free is None:
            return score

        def freed(p):
            out = np.array(score(p), dtype=np.float64)
            for i, (name, _, _, root, _, _) in enumerate(jobs):
                out[i] -= self.free_cost(name, R_t, root, p[i])
            return out

        return freed

    def supported(self, score, name, R_t, root, n, top, other=np.inf):
        """``score`` (a limb search's log-likelihood, ``(m, 4) -> (m,)``, ``k`` parts) less the
        support cost of the whole leg on ``n`` points (the upper part alone, ``k = 1``, leaves
        the ankle open: no cost); ``other``: the other ankle's height (inf: this leg must
        stand)."""

        def supported(p, k=2):
            out = score(p, k=k)
            return out if k < 2 else out - self.support_cost(name, R_t, root, p, n, top, other)

        return supported

    def _supported_batch(self, score, jobs, scored, R_t, joints, top):
        """``score`` of a tracked batch of limbs less each leg's support cost, the lower of its
        ankle and the other ankle at ``joints`` (the pose before the batch) counting."""
        other = {leg: joints[JOINT_INDEX[ankle], 2] for leg, ankle in OTHER_ANKLE.items()}

        def supported(p):
            out = np.array(score(p), dtype=np.float64)
            for i, (name, _, _, root, _, _) in enumerate(jobs):
                if name in other:
                    out[i] -= self.support_cost(name, R_t, root, p[i], scored[name], top, other[name])
            return out

        return supported

    # ------------------------------------------------------------------ motion model
    def begin_frame(self, dt: float) -> None:
        """The motion model of a frame ``dt`` seconds after the last: eq. (6)'s sigmas are per
        camera frame; when frames were skipped (a slower tracker, a dropped group) the body
        moved further: the diffusion grows with the elapsed frames (up to
        ``filter.max_dt_scale``) to the power ``filter.gap_growth`` (0: not at all)."""
        cfg = self.config
        gap = float(np.clip(dt * cfg.rate_hz, 1.0, cfg.filter.max_dt_scale)) if np.isfinite(dt) else 1.0
        self.dt_scale = gap ** cfg.filter.gap_growth

    def reset_motion(self) -> None:
        """Before a search: no velocity, no widened diffusion (the refinement passes of an
        initialisation are searches, not time steps)."""
        self.dt_scale = 1.0
        self.vel = None

    def predict(self, h: Hypothesis, dt: float) -> None:
        """Move a fraction ``config.velocity`` of every partition's particles by the smoothed
        velocity of its DOF over ``dt`` seconds (a constant-velocity prediction mixed into the
        eq. (6) random walk, which then diffuses all of them): fast limbs (running, a quick
        wave) move further in one frame than the random walk reaches, while the other
        particles keep the zero-velocity hypothesis for a limb that stops or turns back."""
        cfg = self.config
        frac = cfg.velocity
        if self.vel is None or frac <= 0 or not np.isfinite(dt) or dt <= 0:
            return
        step = self.vel * min(dt, cfg.filter.max_dt_scale / cfg.rate_hz)
        for name, P in h.particles.items():
            dof = list(PARTITIONS[name])
            pick = self.rng.random(len(P)) < frac
            P[pick] += step[dof]
            np.maximum(P, LOWER[dof], out=P)
            np.minimum(P, UPPER[dof], out=P)
            if name in CONSTRAIN:
                CONSTRAIN[name](P)

    def anchor(self, h: Hypothesis, xy: np.ndarray, frac: float) -> None:
        """Set the horizontal root position of a random fraction ``frac`` of the torso's
        particles to ``xy`` (where the cloud puts the pelvis), before eq. (6) diffuses them: a
        hypothesis from the data beside the motion model's, which the annealing weighs like any
        other (``tracker.cloud_anchor``)."""
        P = h.particles["torso"]
        pick = self.rng.random(len(P)) < frac
        P[pick, 0:2] = np.clip(xy, LOWER[0:2], UPPER[0:2])

    def update_velocity(self, x: np.ndarray, before: np.ndarray, dt: float) -> None:
        """Smoothed DOF velocity (per second) from the estimates ``before`` and ``x`` ``dt``
        seconds apart; heading wrapped, bounded by ``filter.max_speed`` (m/s) and
        ``filter.max_angular_speed`` (rad/s); none after a gap longer than
        ``filter.max_dt_scale`` frames."""
        cfg = self.config
        f = cfg.filter
        if not np.isfinite(dt) or dt <= 0 or dt > f.max_dt_scale / cfg.rate_hz:
            self.vel = None
            return
        d = x - before
        d[3] = (d[3] + np.pi) % (2 * np.pi) - np.pi
        v = d / dt
        v[0:3] = np.clip(v[0:3], -f.max_speed, f.max_speed)
        v[3:] = np.clip(v[3:], -f.max_angular_speed, f.max_angular_speed)
        self.vel = v if self.vel is None else VELOCITY_SMOOTHING * (self.vel + v)


def search_limb(filt: PartitionedFilter, score, lo, hi, layers, constrain=None):
    """Coarse (uniform prior) to fine (Gaussian) search of one limb (IV-D, Fig. 9): first the
    upper part alone over the root joint's 3 DOF, then the whole limb. ``score``:
    :meth:`PartitionedFilter.limb_score`; returns ``(m, 4)`` particles and the ``(4,)`` estimate."""
    cfg, rng = filt.config, filt.rng
    m = cfg.particles
    span = hi - lo
    P = rng.uniform(lo, hi, size=(m, 4))
    normal = filt.normal.take
    P, est, _ = anneal(rng, P, span / 6, layers, cfg.layer_decay, cfg.survival, lambda p: score(p, k=1),
                       lo, hi, first_noise=False, constrain=constrain, normal=normal)  # fmt: skip
    P[:, 3] = rng.uniform(lo[3], hi[3], size=m)
    P[:, 2] = rng.uniform(lo[2], hi[2], size=m)
    sig = np.array([0.1, 0.1, span[2] / 6, span[3] / 6])
    P, est, _ = anneal(rng, P, sig, layers, cfg.layer_decay, cfg.survival, score, lo, hi,
                       first_noise=False, constrain=constrain, normal=normal)
    return P, est
