"""Initialisation from a single frame (paper IV-D): coarse to fine, partition by partition.

For each candidate heading of the trunk (from the horizontal spread of the points around the
hips: the shoulder line, and turned round), the torso is searched from a uniform prior with
the thighs hanging straight down and the head riding on it, then each limb from its own
uniform prior (the upper part alone first, then the whole limb, Fig. 9), each leg on its own
half of the body; two refinement passes of the filter follow. The hypotheses come back best
fit first.
"""

from __future__ import annotations

import numpy as np

from mdcad.model.kinematics import LOWER, UPPER, forward_kinematics, rest_pose, rigid_inverse
from mdcad.model.shape import HEAD
from mdcad.tracker.apf import anneal
from mdcad.tracker.filter import PartitionedFilter, search_limb
from mdcad.tracker.state import Hypothesis, TrackFrame

__all__ = ["Initialiser", "search_limb", "INIT_TORSO_PARTS"]

#: The initial search of the trunk scores it with the upper legs hanging straight down (the
#: rest pose) and the head (see :meth:`Initialiser.search`).
INIT_THIGHS = (5, 6)
INIT_TORSO_PARTS = (0, *INIT_THIGHS, HEAD)
#: The band of the trunk the heading is read from (fractions of the torso above the pelvis),
#: and the fewest points it needs (else all points).
BAND = (0.1, 0.9)
BAND_MIN_POINTS = 20


class Initialiser:
    """IV-D on the filter ``filt``; ``unseen``: the proposal that puts limbs out of view in
    the rest pose (:class:`mdcad.tracker.proposals.unseen.UnseenLimbs`), applied to each
    hypothesis before it is scored."""

    def __init__(self, filt: PartitionedFilter, unseen=None):
        self.filt = filt
        self.unseen = unseen

    def torso_candidates(self, pts: np.ndarray) -> tuple[np.ndarray, list[float]]:
        """The trunk's centre ``(3,)`` (the pelvis height from the body, or from the top of
        the head when no legs are in view, ``tracker.filter.head_column_m``) and the headings to
        search (rad)."""
        d = self.filt.dims
        pelvis_z = d.upper_leg + d.lower_leg + self.filt.config.filter.ankle_height * d.height
        if np.percentile(pts[:, 2], 1) > 0.5 * pelvis_z:
            # no legs in view (an upper body, someone seated behind a desk, or a rig whose floor
            # is not at z = 0): the pelvis sits below the top of the head by the height above the
            # hip joints. The head is the top of the trunk's column (head_column_m around the
            # points' median), not a hand raised beside it: the highest points of all put the
            # pelvis 0.34 m too high on a real frame with both arms up (both wrists 0.36-0.42 m
            # from the hands), and 0.3 m too high on someone seated, waving overhead
            r = self.filt.config.filter.head_column_m
            off = pts[:, :2] - np.median(pts[:, :2], axis=0)
            column = pts[np.einsum("ij,ij->i", off, off) < r * r] if r > 0 else pts
            top = column if len(column) >= BAND_MIN_POINTS else pts
            pelvis_z = float(np.percentile(top[:, 2], 99.7)) + 0.015 - (d.height - pelvis_z)
        band = pts[(pts[:, 2] > pelvis_z + BAND[0] * d.torso) & (pts[:, 2] < pelvis_z + BAND[1] * d.torso)]
        if len(band) < BAND_MIN_POINTS:
            band = pts
        centre = np.array([*np.median(band[:, :2], axis=0), pelvis_z])
        xy = band[:, :2] - band[:, :2].mean(axis=0)
        evals, evecs = np.linalg.eigh(xy.T @ xy / max(len(xy), 1))
        lateral = evecs[:, 1]  # the widest horizontal direction of the trunk (shoulder line)
        yaw0 = float(np.arctan2(lateral[1], lateral[0]) + np.pi / 2)
        yaws = [yaw0, yaw0 + np.pi]
        if evals[0] > self.filt.config.filter.round_ratio * evals[1]:  # round: the direction is unreliable
            yaws += [yaw0 + np.pi / 2, yaw0 - np.pi / 2]
        return centre, yaws

    def search(self, frame: TrackFrame, heading: float | None = None) -> list[tuple[float, Hypothesis]]:
        """``(total, hypothesis)`` per heading searched (``heading``: only this one), best
        first (``total``: minus the hypothesis's summed cost at its pose ``x``); each
        hypothesis's ``W`` is left for the caller to set."""
        filt = self.filt
        cfg, m, rng = filt.config, filt.config.particles, filt.rng
        pts = frame.points
        filt.reset_motion()
        centre, yaws = self.torso_candidates(pts)
        if heading is not None:
            yaws = [heading]
        half = np.array(cfg.filter.torso_prior)
        ctx = filt.prepare(None, None)
        # The trunk is searched with the thighs hanging straight down and the head riding on
        # it (INIT_TORSO_PARTS): scored alone, an elliptic trunk slid sideways and rolled to
        # take in arms held in front of it (8 cm and 12 degrees on a punch), the legs then
        # hung from hips beside their points and crossed. A thigh that hangs where no leg is
        # explains nothing and costs nothing (eq. 8 takes each point's best part), so a
        # raised or bent leg does not push the trunk away; standing legs pin down where the
        # hips are.
        T = forward_kinematics(rest_pose(), filt.dims).transforms[0]
        rel = np.concatenate([rigid_inverse(T[0]) @ T[list(INIT_THIGHS)], np.eye(4)[None]])

        def torso_first(p):
            return filt.timed(filt.lik.evaluate_torso, ctx, p, rel, INIT_TORSO_PARTS)

        hyps = []
        for yaw in yaws:
            mid = np.array([*centre, yaw, 0.0, 0.0])
            P = rng.uniform(mid - half, mid + half, size=(m, 6))
            P, est, _ = anneal(rng, P, half / 3, cfg.init_layers, cfg.layer_decay, cfg.survival, torso_first,
                               LOWER[0:6], UPPER[0:6], first_noise=False,
                               normal=filt.normal.take)  # fmt: skip
            x = np.zeros(22)
            x[0:6] = est
            h = Hypothesis(x, {"torso": P})
            filt.track_limbs(h, pts, x, cfg.init_layers, init=True)
            # refine: the torso with the limbs holding their points, then the limbs again
            for _ in range(cfg.filter.refine_passes):
                filt.track(h, pts, layers=cfg.init_layers)
            if self.unseen is not None and self.unseen.enabled:
                c = self.unseen.propose(h, frame)
                if c is not None:
                    h = c.hypothesis  # out of view: nothing to judge it by (see UnseenLimbs)
            h.W = filt.fk(h.x).world_to_part()[0]
            total = -filt.cost(h)
            hyps.append((total, Hypothesis(h.x.copy(), {k: v.copy() for k, v in h.particles.items()})))
        hyps.sort(key=lambda e: -e[0])
        return hyps

    def facing(self, frame: TrackFrame, heading: float) -> Hypothesis:
        """The hypothesis searched facing ``heading`` alone, its transforms set."""
        h = self.search(frame, heading)[0][1]
        h.W = forward_kinematics(h.x, self.filt.dims).world_to_part()[0]
        return h
