"""Limb re-detection: a limb that has lost its points is searched afresh.

A fast wave or an occlusion can leave a limb behind, beyond the reach of the filter's
diffusion. When the points within a limb's reach that nothing explains outnumber, by
``tracker.redetect_points`` and by ``ratio`` times, the points the limb explains, the limb is
searched from the uniform prior as in initialisation (``mdcad.tracker.filter.search_limb``); the
search replaces the tracked limb when it explains, net, ``gain`` of ``redetect_points`` more
(each unexplained point costs alpha^2 / (2 sigma^2) nats, eq. 8): a genuinely lost limb gains
far more, while a search that lands a few nats better flipped tracked limbs (a straight arm's
twist by half a turn, a squatting leg folded backwards). After a search that is not kept the
limb waits ``backoff_min``, then twice as many, ... up to ``backoff_max`` frames.
"""

from __future__ import annotations

import numpy as np

from mdcad.model.kinematics import (
    JOINT_INDEX,
    LOWER,
    PARTITION_PARTS,
    PARTITIONS,
    UPPER,
    limb_world_to_part,
    torso_frame,
)
from mdcad.tracker.config import RedetectConfig
from mdcad.tracker.filter import (
    CONSTRAIN,
    LIMBS,
    OTHER_ANKLE,
    PartitionedFilter,
    other_parts_costs,
    search_limb,
)
from mdcad.tracker.proposals.base import Candidate, Proposal, accept
from mdcad.tracker.state import Hypothesis, TrackFrame

__all__ = ["Redetect"]


class Redetect(Proposal):
    """``tracker.proposals.redetect`` (:class:`~mdcad.tracker.config.RedetectConfig`); on when
    ``enabled`` and ``tracker.redetect_points`` > 0. ``searches``: searches run so far."""

    name = "redetect"

    def __init__(self, config: RedetectConfig, filt: PartitionedFilter):
        super().__init__(config.enabled and filt.config.redetect_points > 0)
        self.config = config
        self.filt = filt
        self.searches = 0
        self._wait: dict[str, tuple[int, int]] = {}  # limb -> (next frame, backoff)

    def due(self, name: str, C: np.ndarray, head: np.ndarray, idx: np.ndarray) -> bool:
        """Whether limb ``name`` calls for a search: of the points ``idx`` within its reach,
        those nothing explains (``C`` ``(9, n)``, the head ball's ``head`` ``(n,)``) outnumber
        ``redetect_points`` and ``ratio`` times those the limb explains."""
        cfg = self.filt.config
        a2 = cfg.alpha**2
        best = np.minimum(C.min(axis=0)[idx], head[idx])
        unexplained = int(np.count_nonzero(best >= a2))
        explained = int(np.count_nonzero(C[list(PARTITION_PARTS[name])][:, idx].min(axis=0) < a2))
        return not unexplained < max(cfg.redetect_points, self.config.ratio * explained)

    def gain(self) -> float:
        """Nats (eq. 8) a search must gain to be kept: ``gain`` of ``redetect_points``
        unexplained points' worth."""
        cfg = self.filt.config
        return self.config.gain * cfg.redetect_points * cfg.alpha**2 / (2.0 * cfg.sigma**2)

    def propose(self, h: Hypothesis, frame: TrackFrame) -> Candidate | None:
        """Each limb of ``h`` in turn, against the costs of the pose with the limbs before it
        re-found: searched when due and not waiting, its search kept by the shared rule
        (:func:`~mdcad.tracker.proposals.base.accept`: the search's cost, minus log-likelihood
        on the limb's points, must be below the tracked limb's by :meth:`gain`). Returns ``h``
        with its re-found limbs (forced: each limb was judged already), or None."""
        filt, pts = self.filt, frame.points
        out = h.copy()
        x, W = out.x, out.W
        R_t, pelvis = torso_frame(x[None, 0:6])
        C = filt.costs(W=W)
        head = filt.head_cost(pts, x)
        found = False
        top = filt.support_top(pts)
        for name in LIMBS:
            dof = list(PARTITIONS[name])
            base = other_parts_costs(C, head, (name,))[name]  # C as a limb re-found before left it
            root, idx = filt.limb_reach(name, pts, base, R_t, pelvis)
            if not self.due(name, C, head, idx):
                continue
            wait = self._wait.get(name, (0, 0))
            if frame.index < wait[0]:
                continue  # a recent search found nothing better: back off
            score = filt.freed(filt.limb_score(name, filt.prepare(idx, base[idx]), R_t[0], root), name, R_t[0],
                               root)  # the whole reach  # fmt: skip
            if top is not None and name in OTHER_ANKLE:  # the floor carries the body (tracker.support)
                other = filt.fk(x).joints[0][JOINT_INDEX[OTHER_ANKLE[name]], 2]
                score = filt.supported(score, name, R_t[0], root, len(idx), top, other)
            P2, est2 = search_limb(filt, score, LOWER[dof], UPPER[dof], filt.config.init_layers,
                                   CONSTRAIN.get(name))  # fmt: skip
            ll = score(np.stack([x[dof], est2]))
            self.searches += 1
            if accept(Candidate(out, cost=-ll[1], against=-ll[0], gain=self.gain(), strict=True)):
                self._wait[name] = (0, 0)
                x[dof] = est2
                parts = list(PARTITION_PARTS[name])
                W[parts] = limb_world_to_part(name, R_t[0], root, est2[None], filt.dims)[0]
                out.particles[name] = np.array(P2)
                C = filt.costs(W=W)
                found = True
                continue
            backoff = min(max(2 * wait[1], self.config.backoff_min), self.config.backoff_max)
            self._wait[name] = (frame.index + backoff, backoff)
        return Candidate(out, cost=0.0, against=0.0, forced=True) if found else None
