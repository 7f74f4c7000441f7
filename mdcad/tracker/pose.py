"""The tracker's output for one fused frame, and its JSON form (the POSE object)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mdcad.model.humanoid import bone_rotations, head_joint
from mdcad.model.kinematics import JOINTS, MARKER_JOINTS, MARKERS

__all__ = ["LOW_SCORE", "STILL", "PoseEstimate", "wire_quaternions", "bones_message"]


def _r(v, nd=4):
    return [round(float(a), nd) for a in v]


def _q(q):
    """A quaternion's 4 decimals, whole numbers as integers (``1``, ``0``: fewer bytes)."""
    out = []
    for a in q:
        a = round(float(a), 4) + 0.0  # + 0.0: no negative zero
        out.append(int(a) if a.is_integer() else a)
    return out


def wire_quaternions(qs) -> list:
    """Quaternions as the protocol carries them (4 decimals each, see ``_q``)."""
    return [_q(q) for q in qs]


#: The ``reason`` of a pose tracked but reported lost by ``tracker.publish_score``.
LOW_SCORE = "low score"
#: The ``reason`` of a pose tracked on a cluster that has not moved while something else does
#: (``fusion.confirm_moves``): reported lost, the track goes on.
STILL = "still"


@dataclass
class PoseEstimate:
    """``dof``: ``(22,)`` state; ``joints``: ``(14, 3)`` world metres (``JOINTS`` order)."""

    seq: int
    t: float
    lost: bool
    dof: np.ndarray
    joints: np.ndarray
    score: float = 0.0  # fraction of the cloud's points explained by the model
    points: int = 0
    extra: dict = field(default_factory=dict)
    unseen: list[str] | None = None  # joints the cloud does not support (POSE "unseen"); None: not checked

    @property
    def unsure(self) -> bool:
        """Tracked, but reported lost as too unsure to publish (``tracker.publish_score``, or
        ``fusion.confirm_moves``: a cluster that has not moved while something else does)."""
        return bool(self.lost) and self.extra.get("reason") in (LOW_SCORE, STILL)

    def markers(self) -> dict[str, list[float]]:
        idx = {n: i for i, n in enumerate(JOINTS)}
        return {m: _r(self.joints[idx[MARKER_JOINTS[m]]]) for m in MARKERS}

    def to_message(self, lost_positions: bool = False) -> dict:
        """The ``POSE`` object of protocol v1 (and of ``mdcad track`` JSON lines): a lost pose
        carries no positions (``lost_positions``: it does, where the track was, for the live
        view)."""
        msg = {
            "class": "POSE",
            "seq": int(self.seq),
            "t": round(float(self.t), 6),
            "frame": "world",
            "lost": bool(self.lost),
        }
        shown = lost_positions or not self.lost
        if shown and np.all(np.isfinite(self.joints)) and np.all(np.isfinite(self.dof)):
            # absent, never null: a frame without any pose carries no markers/joints/dof
            msg["markers"] = self.markers()
            msg["joints"] = {n: _r(self.joints[i]) for i, n in enumerate(JOINTS)}
            msg["joints"]["head"] = _r(head_joint(self.joints))  # protocol 1.1
            msg["dof"] = _r(self.dof, 5)
            msg["bones"] = [_q(q) for q in bone_rotations(self.dof)[0]]  # protocol 1.1, BONES order
            if self.unseen is not None:
                msg["unseen"] = list(self.unseen)
        msg["score"] = round(float(self.score), 4)
        msg["points"] = int(self.points)
        msg.update(self.extra)
        return msg


def bones_message(pose: dict) -> dict | None:
    """The ``BONES`` object (protocol 1.2) that follows ``pose`` (a POSE object) to a subscriber
    whose WATCH asked for world rotations: the 17 bones' quaternions relative to the T-pose in
    the world frame, ``BONES`` order; None for a POSE without a pose (lost)."""
    from mdcad.model.humanoid import world_bone_quaternions

    if pose.get("lost") or "dof" not in pose:
        return None
    return {"class": "BONES", "seq": pose["seq"], "t": pose["t"], "frame": "world",
            "bones_world": wire_quaternions(world_bone_quaternions(pose["dof"]))}  # fmt: skip
