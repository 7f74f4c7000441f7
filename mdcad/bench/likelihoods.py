"""Likelihood proxies: one counts the work the tracker asks of its likelihood, one also captures
the calls of a frame so that they can be replayed."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class CountingLikelihood:
    """Wraps a likelihood and counts its work; every other attribute is the wrapped object's.

    ``evaluations``: point-part evaluations done by ``evaluate`` (sum of m * s * k over the
    calls: particles x points of the prepared subset x parts scored); ``calls``: evaluate
    calls. The contexts ``prepare`` returns are passed through unchanged.
    """

    def __init__(self, inner):
        self.inner = inner
        self.evaluations = 0
        self.calls = 0
        self._sizes: dict[int, int] = {}
        self._n = 0

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def set_points(self, points: np.ndarray, clutter_cost: np.ndarray | None = None) -> None:
        self._n = int(len(points))
        self.inner.set_points(points, clutter_cost)

    def prepare(self, index=None, base_cost=None):
        ctx = self.inner.prepare(index, base_cost)
        self._sizes[id(ctx)] = self._n if index is None else int(len(index))
        return ctx

    def evaluate(self, ctx, world_to_part: np.ndarray, parts) -> np.ndarray:
        out = self.inner.evaluate(ctx, world_to_part, parts)
        self.calls += 1
        self.evaluations += int(len(world_to_part)) * self._sizes.get(id(ctx), self._n) * len(tuple(parts))
        return out

    def evaluate_limb(self, ctx, name, R_t, root, angles, dims, k=2) -> np.ndarray:
        out = self.inner.evaluate_limb(ctx, name, R_t, root, angles, dims, k)
        self.calls += 1
        self.evaluations += int(len(angles)) * self._sizes.get(id(ctx), self._n) * int(k)
        return out

    def evaluate_limbs(self, ctxs, names, R_t, roots, angles, dims) -> np.ndarray:
        out = self.inner.evaluate_limbs(ctxs, names, R_t, roots, angles, dims)
        self.calls += 1
        m = int(np.shape(angles)[1])
        self.evaluations += sum(m * self._sizes.get(id(c), self._n) * 2 for c in ctxs)
        return out

    def evaluate_torso(self, ctx, torso, rel, parts) -> np.ndarray:
        out = self.inner.evaluate_torso(ctx, torso, rel, parts)
        self.calls += 1
        self.evaluations += int(len(torso)) * self._sizes.get(id(ctx), self._n) * len(tuple(parts))
        return out


@dataclass
class _Call:
    prepare: int  # index into CapturingLikelihood.prepared
    world_to_part: np.ndarray  # (m, k, 4, 4)
    parts: tuple[int, ...]
    limb: tuple | None = None  # evaluate_limb's (name, R_t, root, angles, dims, k)
    torso: tuple | None = None  # evaluate_torso's (torso, rel, parts)


@dataclass
class _Prepared:
    index: np.ndarray | None
    base: np.ndarray | None


class CapturingLikelihood(CountingLikelihood):
    """A counting proxy that, while ``armed``, records copies of the frame's points and of
    every ``prepare`` and ``evaluate`` call, so that the same work can be replayed."""

    def __init__(self, inner):
        super().__init__(inner)
        self.armed = False
        self.points: np.ndarray | None = None
        self.clutter_cost: np.ndarray | None = None  # the frame's per-point floors (the clutter term)
        self.prepared: list[_Prepared] = []
        self.calls_seen: list[_Call] = []
        self._ctx_ids: dict[int, int] = {}

    def set_points(self, points: np.ndarray, clutter_cost: np.ndarray | None = None) -> None:
        if self.armed:
            self.points = np.array(points, dtype=np.float32, copy=True)
            self.clutter_cost = None if clutter_cost is None else np.array(clutter_cost, np.float32)
        super().set_points(points, clutter_cost)

    def prepare(self, index=None, base_cost=None):
        ctx = super().prepare(index, base_cost)
        if self.armed:
            self._ctx_ids[id(ctx)] = len(self.prepared)
            self.prepared.append(
                _Prepared(
                    None if index is None else np.array(index, copy=True),
                    None if base_cost is None else np.array(base_cost, copy=True),
                )
            )
        return ctx

    def evaluate(self, ctx, world_to_part: np.ndarray, parts) -> np.ndarray:
        out = super().evaluate(ctx, world_to_part, parts)
        if self.armed and id(ctx) in self._ctx_ids:
            self.calls_seen.append(
                _Call(
                    self._ctx_ids[id(ctx)], np.array(world_to_part, copy=True), tuple(int(q) for q in parts)
                )
            )
        return out

    def _record_limb(self, ctx, name, R_t, root, angles, dims, k) -> None:
        if self.armed and id(ctx) in self._ctx_ids:
            from mdcad.model.kinematics import PARTITION_PARTS, limb_world_to_part

            limb = (name, np.array(R_t, copy=True), np.array(root, copy=True), np.array(angles, copy=True),
                    dims, int(k))  # fmt: skip
            self.calls_seen.append(_Call(self._ctx_ids[id(ctx)], limb_world_to_part(*limb),
                                         tuple(PARTITION_PARTS[name][:k]), limb))  # fmt: skip

    def evaluate_limb(self, ctx, name, R_t, root, angles, dims, k=2) -> np.ndarray:
        out = super().evaluate_limb(ctx, name, R_t, root, angles, dims, k)
        self._record_limb(ctx, name, R_t, root, angles, dims, k)
        return out

    def evaluate_limbs(self, ctxs, names, R_t, roots, angles, dims) -> np.ndarray:
        out = super().evaluate_limbs(ctxs, names, R_t, roots, angles, dims)
        for c, name, root, a in zip(ctxs, names, roots, angles, strict=True):  # the replay scores each alone
            self._record_limb(c, name, R_t, root, a, dims, 2)
        return out

    def evaluate_torso(self, ctx, torso, rel, parts) -> np.ndarray:
        out = super().evaluate_torso(ctx, torso, rel, parts)
        if self.armed and id(ctx) in self._ctx_ids:
            from mdcad.model.kinematics import torso_world_to_part

            call = (np.array(torso, copy=True), None if rel is None else np.array(rel, copy=True),
                    tuple(int(q) for q in parts))  # fmt: skip
            self.calls_seen.append(_Call(self._ctx_ids[id(ctx)], torso_world_to_part(call[0], call[1]),
                                         call[2], torso=call))  # fmt: skip
        return out
