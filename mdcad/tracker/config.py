"""Tracker configuration (the ``tracker:`` section of the daemon's YAML config)."""

from __future__ import annotations

from dataclasses import dataclass, field, fields

__all__ = ["TrackerConfig", "DEFAULT_SIGMAS"]

#: Per-frame motion-model standard deviations (eq. 6) per partition, in metres for the
#: pelvis translation and radians for angles, for 30 Hz frames. Ordered as the
#: partition's DOF (see ``mdcad.model.kinematics.DOF_NAMES``).
DEFAULT_SIGMAS = {
    "torso": [0.03, 0.03, 0.015, 0.10, 0.04, 0.04],
    "rarm": [0.20, 0.20, 0.20, 0.20],
    "larm": [0.20, 0.20, 0.20, 0.20],
    "rleg": [0.15, 0.08, 0.08, 0.18],
    "lleg": [0.15, 0.08, 0.08, 0.18],
}


@dataclass
class TrackerConfig:
    """Every knob of the tracker, with defaults that serve Kinect-class rigs at 30 Hz.

    particles: particles per partition filter (the paper used 2000).
    rate_hz: the camera rate the sigmas are given for; when more time passes between two
        tracked frames (frames skipped), the diffusion is scaled by the elapsed frames (<= 4).
    layers / init_layers: annealing layers per partition while tracking / initialising.
    survival: Deutscher's survival rate: each layer's annealing exponent is chosen so
        that this fraction of the particles is effectively kept (ESS / m).
    layer_decay: the diffusion noise shrinks by this factor from layer to layer.
    sigmas: eq. (6) per-partition standard deviations (see DEFAULT_SIGMAS).
    alpha, sigma: association threshold and std of the scaled signed distance (eq. 8, 9).
    max_points: the fused cloud is randomly thinned to this many points per frame.
    torso_points: the torso partition is scored on a random subset of this many of the
        points the parts it holds fixed do not explain (0 = all of those).
    limb_margin: a limb partition is scored on the points within this distance (m) of the
        limb's previous bones (0 = its whole reach); re-detection searches the whole reach.
    velocity: the fraction of each partition's particles moved by the smoothed velocity of
        the last estimates before the eq. (6) diffusion (a constant-velocity hypothesis beside
        the random walk's zero velocity; 0 = the random walk alone).
    lost_score: the frame is lost when fewer than this fraction of points is explained.
    lost_frames: that many consecutive low-score frames trigger re-initialisation.
    verify_frames: after an initialisation whose best fit facing the other way is nearly as
        good, both headings are tracked this many frames and the better kept (0 = never).
    redetect_points: a limb is searched afresh (uniform prior) when at least this many
        points within its reach are unexplained, and half again as many as it explains
        (0 = never).
    device: OpenCL device spec ('' = automatic: GPU preferred, else CPU), or 'numpy'.
    seed: seed of the tracker's numpy Generator (a seeded run repeats exactly).
    estimate_body: estimate body dimensions from the first frames when no subject is given.
    """

    particles: int = 2000
    rate_hz: float = 30.0
    layers: int = 2
    init_layers: int = 6
    survival: float = 0.5
    layer_decay: float = 0.6
    sigmas: dict = field(default_factory=lambda: {k: list(v) for k, v in DEFAULT_SIGMAS.items()})
    alpha: float = 1.0
    sigma: float = 0.35
    max_points: int = 2500
    torso_points: int = 500
    limb_margin: float = 0.25
    velocity: float = 0.5
    lost_score: float = 0.45
    redetect_points: int = 30
    verify_frames: int = 30
    lost_frames: int = 3
    device: str = ""
    seed: int = 0
    estimate_body: bool = True

    def __post_init__(self):
        from mdcad.model.kinematics import PARTITIONS

        if self.particles < 10:
            raise ValueError(f"tracker.particles must be >= 10, got {self.particles}")
        if self.layers < 1 or self.init_layers < 1:
            raise ValueError("tracker.layers and tracker.init_layers must be >= 1")
        if not 0.0 < self.survival < 1.0:
            raise ValueError(f"tracker.survival must be in (0, 1), got {self.survival}")
        if not 0.0 < self.layer_decay <= 1.0:
            raise ValueError(f"tracker.layer_decay must be in (0, 1], got {self.layer_decay}")
        if not 0.0 <= self.velocity <= 1.0:
            raise ValueError(f"tracker.velocity must be in [0, 1], got {self.velocity}")
        if self.alpha <= 0 or self.sigma <= 0:
            raise ValueError("tracker.alpha and tracker.sigma must be positive")
        merged = {k: list(v) for k, v in DEFAULT_SIGMAS.items()}
        for name, values in dict(self.sigmas).items():
            if name not in PARTITIONS:
                raise ValueError(f"tracker.sigmas.{name}: unknown partition (known: {', '.join(PARTITIONS)})")
            if len(values) != len(PARTITIONS[name]):
                raise ValueError(f"tracker.sigmas.{name}: expected {len(PARTITIONS[name])} values")
            merged[name] = [float(v) for v in values]
        self.sigmas = merged

    @classmethod
    def field_names(cls) -> list[str]:
        return [f.name for f in fields(cls)]
