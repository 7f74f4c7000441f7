"""The tracker: the frame step around the filter and its proposals (paper IV).

One call of :meth:`Tracker.estimate` per fused cloud, then :meth:`Tracker.finish`
(:meth:`Tracker.step` is both):

1. the cloud is thinned to ``max_points`` (a seeded random subset);
2. a first frame, or a track lost, is initialised from the frame alone (IV-D,
   ``mdcad.tracker.init``); else the filter (``mdcad.tracker.filter``) predicts and tracks the
   current :class:`~mdcad.tracker.state.Hypothesis`, and a heading race in progress tracks its
   rival beside it (``proposals/heading.py``);
3. the explained fraction of the cloud decides whether the frame is ``lost``; the pose is out;
4. :meth:`finish` runs the proposals that only prepare the next frames (limb re-detection,
   crossed legs, walking backwards), the velocity of the motion model, and a fresh
   initialisation after ``lost_frames`` lost frames.

Each proposal offers a candidate hypothesis or nothing, and the one rule
(``mdcad.tracker.proposals.base.accept``) keeps it or the current one.
"""

from __future__ import annotations

import logging
import time
from collections import defaultdict

import numpy as np

from mdcad.fusion.cloud import PointCloud
from mdcad.model.kinematics import forward_kinematics
from mdcad.model.shape import ShapeModel
from mdcad.model.subject import BodyDimensions
from mdcad.tracker.apf import NormalPool
from mdcad.tracker.body import HEIGHT_RANGE, HeightEstimator, dimensions_from_height, estimate_height
from mdcad.tracker.bodyfit import BodyFit
from mdcad.tracker.config import TrackerConfig
from mdcad.tracker.filter import LIMBS, PartitionedFilter, make_likelihood
from mdcad.tracker.freespace import FreeSpace
from mdcad.tracker.init import Initialiser
from mdcad.tracker.pose import LOW_SCORE, STILL, PoseEstimate
from mdcad.tracker.proposals.backwards import WalkingBackwards
from mdcad.tracker.proposals.base import accept, keeps
from mdcad.tracker.proposals.crossed_legs import CrossedLegs
from mdcad.tracker.proposals.facing import FacingCue
from mdcad.tracker.proposals.feet import FeetCue
from mdcad.tracker.proposals.heading import HeadingRace
from mdcad.tracker.proposals.redetect import Redetect
from mdcad.tracker.proposals.unseen import UnseenLimbs
from mdcad.tracker.state import Hypothesis, TrackFrame
from mdcad.tracker.visibility import JOINT_PARTS, unseen_joints

__all__ = ["Tracker", "make_likelihood", "LIMBS"]

log = logging.getLogger("mdcad.tracker")


def _median_xy(pts: np.ndarray) -> np.ndarray:
    """The horizontal median of a cloud's points: where the body is, robust to a limb
    stretched out or a stray cluster of points."""
    return np.median(pts[:, :2], axis=0).astype(np.float64)


#: Fewer points than this in a frame while the body is still unknown: not tracked (lost).
MIN_POINTS_UNKNOWN_BODY = 200


class Tracker:
    """Tracks one person through a sequence of fused clouds.

    ``subject``: the subject's :class:`BodyDimensions` (from ``subject.yaml``); without it
    they are estimated from the first frames (``body_report`` says what was estimated).
    ``likelihood``: an object of the :class:`~mdcad.likelihood.base.Likelihood` interface;
    by default :func:`make_likelihood`. ``cameras``: the rig's cameras; the tracker works on
    fused clouds, and only the facing cue uses where the cameras stand.
    """

    def __init__(self, config: TrackerConfig | None = None, cameras=None,
                 subject: BodyDimensions | None = None, likelihood=None):  # fmt: skip
        self.filter = None
        self.config = config or TrackerConfig()
        cfg = self.config
        self.timing: dict[str, float] = defaultdict(float)  # accumulated seconds per stage
        # the annealing layers' diffusion noise, drawn ahead by finish() (after the pose is out)
        self._normal = NormalPool(np.random.default_rng((cfg.seed, 1)))
        self.filter = PartitionedFilter(cfg, np.random.default_rng(cfg.seed), self._normal, likelihood,
                                        self.timing)  # fmt: skip
        self.subject_given = subject is not None
        self.bodyfit: BodyFit | None = None  # tracker.body_fit: the body fitted to the cloud
        if subject is not None:
            self._use_dims(subject)
        p = cfg.proposals
        self.unseen = UnseenLimbs(p.unseen, self.filter)
        self.initialiser = Initialiser(self.filter, self.unseen)
        self.feet = FeetCue(p.feet, self.filter)
        self.facing = FacingCue(p.facing, self.filter, list(cameras or []))
        # tracker.thin_by_area: where each camera stands and its focal length (by name)
        self._cams = {c.name: (np.asarray(c.position, np.float32), 0.5 * (c.fx + c.fy)) for c in cameras or ()}
        self.redetect = Redetect(p.redetect, self.filter)
        self.crossed_legs = CrossedLegs(p.crossed_legs, self.filter)
        self.race = HeadingRace(p.heading, self.filter, self.feet, self.redetect, self.initialiser.facing,
                                self.facing)  # fmt: skip
        self.backwards = WalkingBackwards(p.backwards, self.race, self.initialiser.facing)
        self._heights = self._height_estimator()
        self.body_report: dict = {"source": "subject.yaml" if subject else "pending"}
        self.h: Hypothesis | None = None
        self.low = 0
        self.frames = 0
        self._initialisations = 0
        self._last_t: float | None = None
        self._unfinished: tuple | None = None  # what finish() needs of the last estimate()
        self._clouds: list = []  # this frame's clusters: (points, static, centroid); the first sent first
        self.follow_hint = None  # the centroid of the candidate taken this frame (fusion.follow)
        self.on_follow = None  # callable(centroid): the driver passes follow hints to the fusion
        self._anchor = None  # (pelvis xy, points) of the last explained frame (cloud_anchor)
        self.candidate_switches = 0
        self.comparison_searches = 0  # initialisations run to compare clusters (_best_cloud)

    # ------------------------------------------------------------------ what it reports
    @property
    def config(self) -> TrackerConfig:
        """The configuration; setting it (e.g. fewer particles or layers from the next frame on,
        ``mdcad.tracker.anytime``) sets the filter's too."""
        return self._config

    @config.setter
    def config(self, value: TrackerConfig) -> None:
        self._config = value
        if getattr(self, "filter", None) is not None:
            self.filter.config = value

    @property
    def rng(self) -> np.random.Generator:
        return self.filter.rng

    @property
    def dims(self) -> BodyDimensions | None:
        return self.filter.dims

    @property
    def shape(self) -> ShapeModel | None:
        return self.filter.shape

    @property
    def lik(self):
        return self.filter.lik

    @property
    def x(self) -> np.ndarray | None:
        """``(22,)`` the current pose estimate (None before the first pose or after a loss)."""
        return None if self.h is None else self.h.x

    @property
    def particles(self) -> dict[str, np.ndarray]:
        """The current hypothesis's particle sets (partition -> ``(m, d)``; empty without one)."""
        return {} if self.h is None else self.h.particles

    @property
    def initialisations(self) -> int:
        """Searches from a frame alone that set the track (first frames, losses, a walking-
        backwards check's search, a search across both raced headings that won)."""
        return self._initialisations + self.backwards.searches + self.race.searches_kept

    @property
    def redetections(self) -> int:
        """Limb searches from the uniform prior (re-detection), kept or not."""
        return self.redetect.searches

    @property
    def heading_switches(self) -> int:
        return self.race.switches

    @property
    def uncrossings(self) -> int:
        return self.crossed_legs.uncrossings

    # ------------------------------------------------------------------ initialisation
    def initialise(self, pts: np.ndarray, heading: float | None = None) -> float:
        """Find the pose from this frame alone (``heading``: search only around this yaw);
        returns the explained fraction of the points. Starts a heading race when the best fit
        facing the other way is nearly as good."""
        frame = TrackFrame(pts, self.frames, self._last_t if self._last_t is not None else 0.0)
        hyps = self.initialiser.search(frame, heading)
        self.feet.first(hyps, frame)
        self.facing.first(hyps, frame)
        h = hyps[0][1]
        h.W = forward_kinematics(h.x, self.dims).world_to_part()[0]
        self.h = h
        self.race.offer(hyps, h)
        self.backwards.restart()
        self._initialisations += 1
        return float(np.mean(self.filter.best_costs(h) < self.config.alpha**2))

    # ------------------------------------------------------------------ per frame
    def step(self, cloud: PointCloud) -> PoseEstimate:
        """Estimate the pose of one fused cloud; returns a :class:`PoseEstimate`.

        The same as :meth:`estimate` followed by :meth:`finish`: the daemon publishes the
        pose between the two, so that the work that only prepares the next frames does not
        delay this frame's pose."""
        pose = self.estimate(cloud)
        self.finish()
        return pose

    def estimate(self, cloud: PointCloud) -> PoseEstimate:
        """The pose of one fused cloud (the particle filter's step); call :meth:`finish`
        before the next cloud."""
        if self._unfinished is not None:
            self.finish()
        t_start = time.perf_counter()
        lik_before = self.timing["likelihood"]
        cfg, filt = self.config, self.filter
        self.frames += 1
        filt.frame = self.frames
        pts, static = self._thin(cloud.points, cloud.static, ids=cloud.camera_ids, names=cloud.cameras)
        self._clouds = [(pts, static, None)]
        filt.free = None  # where the group's cameras see through (tracker.free_space)
        fs = cfg.free_space
        if fs.enabled and cloud.extra and cloud.extra.get("views"):
            free = FreeSpace(cloud.extra["views"], fs.margin, fs.erode)
            filt.free = free if free else None
        self.follow_hint = None
        # a cloud the fusion took afresh (tracker.new_person): searched at its first lost frame,
        # and never traded for the candidate nearest the track (the nearness is to the cluster let go)
        fresh = cfg.new_person and bool(cloud.extra and cloud.extra.get("new_person"))
        if cfg.candidates:  # the other person-shaped clusters (fusion.candidates)
            # thinned by a generator of their own: the track's draws stay those of the cloud alone
            crng = np.random.default_rng((cfg.seed, 2, self.frames))
            for c in cloud.extra.get("candidates", ()) if cloud.extra else ():
                cp, cs = self._thin(c["points"], c.get("static"), crng, c.get("camera_ids"), c.get("cameras", ()))
                if len(cp) >= cfg.filter.min_points:
                    self._clouds.append((cp, cs, np.asarray(c["centroid"], dtype=np.float64)))
            if self.h is not None and len(self._clouds) > 1 and not fresh:
                pts, static = self._follow_nearest(pts, static)
        if len(pts) < cfg.filter.min_points or (self.dims is None and len(pts) < MIN_POINTS_UNKNOWN_BODY):
            self.low += 1
            if self.low >= cfg.lost_frames:
                self.h = None
            return self._output(cloud, pts, lost=True, score=0.0)
        self._update_dims(pts)
        self._set_points(pts, static)
        dt = cloud.t - self._last_t if self._last_t is not None else 0.0
        filt.begin_frame(dt)
        self._last_t = cloud.t
        before = None
        if self.h is None:
            pts, static, _ = self._best_cloud(pts, static)
            frame = TrackFrame(pts, self.frames, cloud.t)
            self.low = 0
        else:
            frame = TrackFrame(pts, self.frames, cloud.t)
            before = frame.before = self.h.x.copy()
            filt.predict(self.h, dt)
            # the track losing the body (the last frame lost) or a gap longer than the motion
            # model bridges: some of the torso's particles start where the cloud puts the pelvis
            behind = self.low > 0 or not dt * cfg.rate_hz <= cfg.filter.max_dt_scale
            if cfg.cloud_anchor > 0 and self._anchor is not None and behind:
                xy, seen = self._anchor  # the pelvis's offset from its cloud's median, carried over
                filt.anchor(self.h, _median_xy(pts) + (xy - _median_xy(seen)), cfg.cloud_anchor)
            filt.track(self.h, pts)
            # the heading race decides which heading this frame reports (only in the frames
            # after an initialisation, where one frame's delay would show the wrong heading)
            c = self.race.propose(self.h, frame)
            if c is not None and accept(c):
                self.h = c.hypothesis
        explained = filt.explained(self.h)
        lost = explained < cfg.lost_score
        self.low = self.low + 1 if lost else 0
        if lost and before is not None and fresh:
            self.low = max(self.low, cfg.lost_frames)  # another cluster than the track's: search it now
        if not lost:
            self._set_anchor(pts)
        self._unfinished = (frame, before, dt, explained)
        # fusion.confirm_moves: the cluster sent first has not moved while something else does
        still = bool(cloud.extra and cloud.extra.get("unconfirmed")) and pts is self._clouds[0][0]
        pose = self._output(cloud, pts, lost=lost, score=explained, still=still)
        self._count_filter(t_start, lik_before)
        return pose

    def finish(self) -> None:
        """The rest of the step of the last :meth:`estimate`, which only prepares the next
        frames: re-detection of lost limbs, crossed legs, the walking-backwards check, the
        velocity of the motion model, and re-initialisation of a lost track. Its findings show
        from the next pose on (a limb re-found, a track turned or picked up afresh). The
        heading race after an initialisation stays in :meth:`estimate`: deferred, each
        initialisation that starts facing the wrong way showed it one frame longer. Does
        nothing when there is nothing left to do."""
        if self._unfinished is None:
            return
        frame, before, dt, explained = self._unfinished
        self._unfinished = None
        t_start = time.perf_counter()
        lik_before = self.timing["likelihood"]
        cfg = self.config
        if before is not None:
            inits = self.initialisations
            for proposal in (self.redetect, self.crossed_legs, self.backwards):
                if not proposal.enabled:
                    continue
                c = proposal.propose(self.h, frame)
                if c is not None and accept(c):
                    self.h = c.hypothesis
                    if proposal is self.crossed_legs:
                        self.crossed_legs.kept(frame)
            if self.initialisations == inits:
                self.filter.update_velocity(self.h.x, before, dt)
            if self.bodyfit is not None and self.h is not None:
                self._observe_body(frame, explained)
        if self.low >= cfg.lost_frames:
            log.info("frame %d: track lost (explained %.2f); re-initialising", frame.index, explained)
            saved = (self.h, self.race.current)
            pts, static, score = self._best_cloud(frame.points, self.filter.static)
            if pts is not frame.points:  # another cluster, better explained: a new track
                frame = TrackFrame(pts, frame.index, frame.t)
                saved, explained = (None, None), 0.0
            # the shared rule on the explained fractions (higher is better: their negatives)
            if keeps(-explained, -score):
                self.low = 0 if score >= cfg.lost_score else self.low
                if score >= cfg.lost_score:
                    self._set_anchor(frame.points)
            else:
                self.h, self.race.current = saved
        self._normal.fill()  # the next frame's diffusion noise
        self._count_filter(t_start, lik_before)

    def _set_anchor(self, pts: np.ndarray) -> None:
        """Keep the pelvis's horizontal position and ``pts``, the frame its estimate explains
        (``tracker.cloud_anchor``; the median is taken only when the anchor is used)."""
        if self.h is not None and len(pts):
            self._anchor = (self.h.x[:2].copy(), pts)

    # ------------------------------------------------------------------ which cluster
    def _thin(self, points, static, rng=None, ids=None, names=()) -> tuple[np.ndarray, np.ndarray | None]:
        """The finite points of a cluster thinned to ``max_points`` (a seeded subset: ``rng``, by
        default the filter's), and their static-scene flags (the clutter term) or None.
        ``ids``/``names``: each point's camera (``PointCloud.camera_ids`` and ``cameras``), for
        ``tracker.thin_by_area``."""
        cfg = self.config
        pts = np.asarray(points, dtype=np.float32)
        sel = np.flatnonzero(np.all(np.isfinite(pts), axis=1))
        if len(sel) > cfg.max_points:
            rng = rng if rng is not None else self.filter.rng
            area = self._areas(pts[sel], ids[sel] if ids is not None and len(ids) == len(pts) else None, names) \
                if cfg.thin_by_area else None  # fmt: skip
            if area is None:
                sel = sel[np.sort(rng.choice(len(sel), cfg.max_points, replace=False))]
            else:  # a weighted sample without replacement (exponential keys over the weights)
                keys = rng.standard_exponential(len(sel)) / area
                sel = sel[np.sort(np.argpartition(keys, cfg.max_points)[: cfg.max_points])]
        out = None
        if cfg.clutter.enabled and static is not None and len(static) == len(pts):
            out = np.asarray(static, dtype=bool)[sel]
            out = out if out.any() else None
        return pts[sel], out

    def _areas(self, pts: np.ndarray, ids, names) -> np.ndarray | None:
        """The surface each point stands for, up to a common factor: (range / focal length)^2
        to the camera that saw it (its pixel's footprint; the incidence left out), or to the
        nearest camera when the points' cameras are not known. None without the rig's cameras."""
        if not self._cams:
            return None
        cams = [self._cams.get(n) for n in names] if ids is not None and names else []
        if ids is not None and cams and all(c is not None for c in cams) and int(np.max(ids)) < len(cams):
            pos = np.stack([c[0] for c in cams])[ids]
            f = np.array([c[1] for c in cams], np.float32)[ids]
            return np.maximum(np.sum((pts - pos) ** 2, axis=1), 1e-4) / (f * f)
        pos = np.stack([c[0] for c in self._cams.values()])
        f = np.array([c[1] for c in self._cams.values()], np.float32)
        d2 = np.sum((pts[:, None, :] - pos[None]) ** 2, axis=2)
        j = np.argmin(d2, axis=1)
        return np.maximum(d2[np.arange(len(pts)), j], 1e-4) / (f[j] * f[j])

    def _set_points(self, pts: np.ndarray, static: np.ndarray | None) -> None:
        """The points the likelihood scores; the static scene's floored (the clutter term, eq. 8)."""
        cfg = self.config
        self.filter.static = static
        if static is None:
            self.lik.set_points(pts)
        else:
            a2 = cfg.alpha**2
            floor = np.where(static, min(cfg.clutter.static_cost, a2), a2).astype(np.float32)
            self.lik.set_points(pts, floor)

    def _follow_nearest(self, pts, static):
        """While tracking: the cluster whose centroid is nearest the track's pelvis (horizontal),
        when it is a candidate nearer than the cloud sent first by ``candidate_switch``."""
        root = self.h.x[:2]
        d0 = float(np.hypot(*(pts[:, :2].mean(0) - root))) if len(pts) else np.inf
        best = min(self._clouds[1:], key=lambda c: float(np.hypot(*(c[2][:2] - root))))
        if float(np.hypot(*(best[2][:2] - root))) + self.config.candidate_switch < d0:
            self._adopt(best)
            return best[0], best[1]
        return pts, static

    def _best_cloud(self, pts, static):
        """Initialise on the cloud sent first; when the fusion sent candidates, initialise on each
        too and keep the one whose body explains the most points (``tracker.compare: points``;
        ``fraction``: only when the first explains less than ``lost_score``, the highest
        explained fraction), by the shared rule, the first kept on a tie. Returns ``(points,
        static, explained)`` of the cluster kept (its explained fraction), with the track's
        state that of its search alone (a comparison restores the random state and repeats the
        winner's search); the likelihood's points are the winner's."""
        inits = self._initialisations
        pool = self._normal
        state = (self.filter.rng.bit_generator.state, pool.rng.bit_generator.state, pool._buf, pool._at)
        dims = self.dims
        first = (pts, static, None)
        score = self.initialise(pts)
        by_points = self.config.compare == "points"
        if len(self._clouds) < 2 or (not by_points and score >= self.config.lost_score):
            return pts, static, score
        clouds = [first] + [c for c in self._clouds if c[0] is not pts]
        scores = [score]

        def use(cloud):
            if not self.subject_given and not self._heights.ready:
                self._use_dims(dimensions_from_height(estimate_height(cloud[0])))
            elif dims is not None and self.dims is not dims:
                self._use_dims(dims)
            self._set_points(cloud[0], cloud[1])

        for c in clouds[1:]:
            use(c)
            scores.append(self.initialise(c[0]))
            self.comparison_searches += 1
        # the evidence of a fit is the points it explains: a fraction favours a small cluster (a
        # pole fitted by a limb), and a person partly hidden explains less of theirs than a chair
        evidence = [sc * len(c[0]) for sc, c in zip(scores, clouds)] if by_points else scores
        best = 0
        for i in range(1, len(clouds)):
            if keeps(-evidence[best], -evidence[i], strict=True):
                best = i
        if best != len(clouds) - 1:  # the state is the last search's: repeat the winner's
            self.filter.rng.bit_generator.state, pool.rng.bit_generator.state, pool._buf, pool._at = state
            use(clouds[best])
            self.initialise(clouds[best][0])
            self.comparison_searches += 1
        self._initialisations = inits + 1
        if best != 0:
            log.info("initialised on another cluster (explained %.2f against %.2f of the first)",
                     scores[best], scores[0])  # fmt: skip
            if not self.subject_given and not self._heights.ready:  # the heights seen were another's
                self._heights = self._height_estimator()
            self._adopt(clouds[best])
        return clouds[best][0], clouds[best][1], scores[best]

    def _adopt(self, cluster) -> None:
        """Tell the fusion (``on_follow``) to send this cluster first from now on."""
        self.follow_hint = cluster[2]
        self.candidate_switches += 1
        if self.on_follow is not None and cluster[2] is not None:
            self.on_follow(cluster[2])

    def _count_filter(self, t_start: float, lik_before: float) -> None:
        """Add the time since ``t_start`` outside likelihood calls to ``timing["filter"]``."""
        total = time.perf_counter() - t_start
        self.timing["filter"] += total - (self.timing["likelihood"] - lik_before)

    def _height_estimator(self) -> HeightEstimator:
        f = self.config.filter
        return HeightEstimator(f.height_frames, f.height_in_range)

    def _use_dims(self, dims: BodyDimensions) -> None:
        """Track with ``dims`` (``subject.yaml`` or estimated from the height): with
        ``tracker.body_fit`` they start a fit of the body to the cloud, whose model is used."""
        if self.config.body_fit.enabled:
            self.bodyfit = BodyFit(self.config.body_fit, dims, self.subject_given, seed=self.config.seed)
            self.filter.set_dims(self.bodyfit.dims, self.bodyfit.shape())
        else:
            self.filter.set_dims(dims)

    def _observe_body(self, frame: TrackFrame, explained: float) -> None:
        """One tracked frame for the body fit (after the pose is out); a moved model is used
        from the next frame on."""
        cfg = self.config
        pts, costs = frame.points, self.filter.costs(W=self.h.W)
        if self.filter.static is not None:  # the static scene's points are not the person's
            pts, costs = pts[~self.filter.static], costs[:, ~self.filter.static]
        if self.bodyfit.observe(pts, self.h.x, explained, cfg.alpha, cfg.sigma, part_costs=costs):
            self.filter.set_dims(self.bodyfit.dims, self.bodyfit.shape())
            self.body_report = {**self.body_report, "fit": self.bodyfit.report()}

    def _update_dims(self, pts: np.ndarray) -> None:
        if self.subject_given:
            return
        if self.dims is None:
            h = estimate_height(pts)
            self._use_dims(dimensions_from_height(h))
            self.body_report = {"source": "estimated", "frames": 1, **self.dims.as_dict()}
            log.info("body dimensions estimated from the first frame: height %.3f m", self.dims.height)
        if not self._heights.ready:
            self._heights.add(pts)
            if self._heights.ready:
                dims = self._heights.dimensions()
                if abs(dims.height - self.dims.height) > 0.01:
                    self._use_dims(dims)
                self.body_report = {"source": "estimated", "frames": len(self._heights.values),
                                    **self.dims.as_dict()}  # fmt: skip
                log.info("body dimensions estimated over %d frames: height %.3f m (%d frames with a top "
                         "outside %.1f-%.1f m not counted)", len(self._heights.values), self.dims.height,
                         self._heights.rejected, *HEIGHT_RANGE)  # fmt: skip

    def _output(self, cloud: PointCloud, pts, lost: bool, score: float, still: bool = False) -> PoseEstimate:
        if self.h is None:
            dof = np.full(22, np.nan)
            joints = np.full((14, 3), np.nan)
        else:
            dof = self.h.x.copy()
            dof[3] = (dof[3] + np.pi) % (2 * np.pi) - np.pi  # heading reported in [-pi, pi)
            joints = self.filter.fk(self.h.x).joints[0].copy()
        unseen = None
        u = self.config.proposals.unseen
        if self.h is not None and u.report:
            # the costs the explained fraction was just computed from (cached); a frame too small
            # to be tracked supports no joint
            C = self.filter.costs(W=self.h.W) if score > 0.0 else None
            unseen = list(JOINT_PARTS) if C is None else unseen_joints(C, self.config.alpha, u.min_points,
                                                                       pts, joints)  # fmt: skip
        # tracker.publish_score: tracked, but too little of the cloud explained to be published;
        # fusion.confirm_moves: tracked on a cluster that has not moved while something else does
        unsure = not lost and self.h is not None and score < self.config.publish_score
        still = still and not lost and self.h is not None and not unsure
        reason = {"reason": LOW_SCORE} if unsure else {"reason": STILL} if still else {}
        return PoseEstimate(seq=cloud.seq, t=cloud.t, lost=bool(lost or self.h is None or unsure or still),
                            dof=dof, joints=joints, score=score, points=len(pts), unseen=unseen,
                            extra=reason)  # fmt: skip
