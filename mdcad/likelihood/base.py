"""The likelihood interface shared by the NumPy and OpenCL implementations."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from mdcad.model.shape import ShapeModel


class Likelihood(Protocol):
    """Scores particles against the current cloud (see ``reference`` for the model).

    ``set_points((n, 3))`` once per frame; ``prepare(index, base_cost)`` once per
    partition (a subset of the points, ``(s,)`` indices or None for all, and their
    ``(s,)`` base costs or None for alpha^2); ``evaluate(ctx, (m, k, 4, 4) world_to_part,
    (k,) part indices) -> (m,) float64`` for any parts, and ``evaluate_limb`` /
    ``evaluate_torso``, the same numbers for a partition's particles given as their DOF (the
    tracker's calls, once per annealing layer; an implementation may build the transforms
    where it scores, as the OpenCL one does on the device).
    """

    name: str

    def set_shape(self, shape: ShapeModel) -> None: ...

    def set_points(self, points: np.ndarray) -> None: ...

    def prepare(self, index: np.ndarray | None = None, base_cost: np.ndarray | None = None) -> Any: ...

    def evaluate(self, ctx: Any, world_to_part: np.ndarray, parts) -> np.ndarray: ...

    def evaluate_limb(self, ctx: Any, name: str, R_t: np.ndarray, root: np.ndarray, angles: np.ndarray,
                      dims, k: int = 2) -> np.ndarray:
        """``(m,)`` ``evaluate`` of limb ``name``'s first ``k`` parts for ``(m, 4)`` angles, the
        torso rotation ``R_t`` ``(3, 3)`` and root joint ``root`` ``(3,)`` fixed
        (``mdcad.model.kinematics.limb_world_to_part``)."""
        ...

    def evaluate_limbs(self, ctxs, names, R_t: np.ndarray, roots: np.ndarray, angles: np.ndarray,
                       dims) -> np.ndarray:
        """``(b, m)``: row i is ``evaluate_limb(ctxs[i], names[i], R_t, roots[i], angles[i],
        dims)``, both parts of each limb; several limbs annealed side by side are scored in
        one call per layer (the OpenCL one launches a kernel per set of alike limbs)."""
        ...

    def evaluate_torso(self, ctx: Any, torso: np.ndarray, rel: np.ndarray | None, parts) -> np.ndarray:
        """``(m,)`` ``evaluate`` of the torso (``parts[0] == 0``) and the parts riding on it
        (part -> torso ``rel``) for ``(m, 6)`` torso DOF (``kinematics.torso_world_to_part``)."""
        ...

    def part_costs(self, world_to_part: np.ndarray) -> np.ndarray:
        """``(9, n)`` float64 costs of one pose ``(9, 4, 4)`` over the frame's points."""
        ...
