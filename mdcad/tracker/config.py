"""Tracker configuration (the ``tracker:`` section of the daemon's YAML config)."""

from __future__ import annotations

from dataclasses import dataclass, field

from mdcad.tracker.bodyfit import BodyFitConfig

__all__ = ["TrackerConfig", "DEFAULT_SIGMAS", "FilterConfig", "ProposalsConfig", "HeadingConfig",
           "FeetConfig", "BackwardsConfig", "CrossedLegsConfig", "RedetectConfig", "UnseenConfig",
           "ClutterConfig", "FacingConfig", "SupportConfig",
           "FreeSpaceConfig"]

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


def _check(section: str, checks: dict) -> None:
    """Raise ``ValueError('tracker.SECTION.KEY: ...')`` for the first check that fails
    (``checks``: key -> (ok, what it must be))."""
    for key, (ok, must) in checks.items():
        if not ok:
            raise ValueError(f"tracker.{section}.{key}: must be {must}")


@dataclass
class FilterConfig:
    """Tuned constants of the partitioned annealed filter and its initialisation (paper IV),
    the ``tracker.filter`` section.

    min_points: fewer points than this in a frame and it is not scored (lost).
    foot_top: points lower than this (a fraction of height) are the feet's: the legs, which the
        9-part model ends at the ankles, are not scored on them.
    midline_m: an initialisation searches each leg on its own half of the body and this far (m)
        across the mid-plane.
    ankle_height: the ankle joint centre above the floor (a fraction of height), for the
        initial pelvis height.
    head_centre, head_radius: the head ball (centre above the neck, radius; fractions of
        height) that holds the head's points in the base costs.
    max_dt_scale: the longest gap (frames of ``rate_hz``) the motion model bridges: the
        constant-velocity prediction reaches this far, and after a longer gap it has no velocity.
    gap_growth: the eq. (6) diffusion after a gap of ``g`` frames (skipped frames: a slower
        tracker, a dropped group) is the per-frame one times ``min(g, max_dt_scale) **
        gap_growth`` (1: linear in the gap; 0.5: a random walk's spread; 0: the per-frame one,
        the prediction and the cloud anchor bridging the gap).
    max_speed, max_angular_speed: bounds of the constant-velocity prediction (m/s, rad/s).
    height_frames: frames over which the height of a subject without subject.yaml is estimated.
    height_in_range: only frames whose cloud's top lies within the adult range the estimate is
        clipped to (1.2-2.2 m) count among them: a chair, a table or a wall the cloud held
        while the person was not yet in the common view is no person's height (False: every
        frame with points counts).
    min_limb_points: a tracked limb with fewer points near its previous bones keeps its estimate.
    torso_prior: half-widths of an initialisation's uniform torso prior around its candidate
        (x, y, z in m; yaw, pitch, roll in rad); the first layer's noise is a third of them.
    refine_passes: passes of the filter after each heading's coarse search.
    round_ratio: the trunk's cross-section is round (four headings are searched, not two) when
        its smaller horizontal spread is more than this fraction of the larger.
    head_column_m: with no legs in view an initialisation hangs the pelvis from the top of the
        head, the highest points within this horizontal distance (m) of the points' median, not
        a hand raised beside the head (0: the highest points of all).
    """

    min_points: int = 30
    foot_top: float = 0.055
    midline_m: float = 0.03
    ankle_height: float = 0.039
    head_centre: float = 0.10
    head_radius: float = 0.075
    max_dt_scale: float = 4.0
    gap_growth: float = 0.0
    max_speed: float = 4.0
    max_angular_speed: float = 15.0
    height_frames: int = 15
    height_in_range: bool = True
    min_limb_points: int = 5
    torso_prior: list = field(default_factory=lambda: [0.12, 0.12, 0.08, 0.45, 0.3, 0.2])
    refine_passes: int = 2
    round_ratio: float = 0.6
    head_column_m: float = 0.15

    def __post_init__(self):
        _check("filter", {
            "min_points": (self.min_points >= 1, ">= 1"),
            "foot_top": (0.0 <= self.foot_top < 0.5, "in [0, 0.5)"),
            "midline_m": (self.midline_m >= 0.0, ">= 0"),
            "ankle_height": (0.0 <= self.ankle_height < 0.2, "in [0, 0.2)"),
            "head_centre": (self.head_centre >= 0.0, ">= 0"), "head_radius": (self.head_radius > 0.0, "> 0"),
            "max_dt_scale": (self.max_dt_scale >= 1.0, ">= 1"),
            "gap_growth": (0.0 <= self.gap_growth <= 1.0, "in [0, 1]"), "max_speed": (self.max_speed > 0.0, "> 0"),
            "max_angular_speed": (self.max_angular_speed > 0.0, "> 0"),
            "height_frames": (self.height_frames >= 1, ">= 1"),
            "min_limb_points": (self.min_limb_points >= 1, ">= 1"),
            "torso_prior": (len(self.torso_prior) == 6 and all(v > 0 for v in self.torso_prior),
                            "6 positive numbers (x, y, z m; yaw, pitch, roll rad)"),
            "refine_passes": (self.refine_passes >= 0, ">= 0"),
            "round_ratio": (0.0 <= self.round_ratio <= 1.0, "in [0, 1]"),
            "head_column_m": (self.head_column_m >= 0.0, ">= 0")})  # fmt: skip
        self.torso_prior = [float(v) for v in self.torso_prior]


@dataclass
class HeadingConfig:
    """The heading race (``tracker.proposals.heading``): after an initialisation whose best fit
    facing the other way is nearly as good, both are tracked ``tracker.verify_frames`` frames
    and the judge keeps one.

    rival_margin: the turned-round hypothesis is raced when its fit is within this fraction.
    walk_evidence_m: pelvis travel (m) after which the heading that walks forwards is preferred...
    walk_cost_margin: ...unless it fits worse by more than this fraction;
    walk_along_cos: ...and only when the pelvis went within this cosine of the heading's axis.
    """

    enabled: bool = True
    rival_margin: float = 0.25
    walk_evidence_m: float = 0.15
    walk_cost_margin: float = 0.03
    walk_along_cos: float = 0.5

    def __post_init__(self):
        _check("proposals.heading", {
            "rival_margin": (self.rival_margin >= 0.0, ">= 0"),
            "walk_evidence_m": (self.walk_evidence_m > 0.0, "> 0"),
            "walk_cost_margin": (self.walk_cost_margin >= 0.0, ">= 0"),
            "walk_along_cos": (0.0 <= self.walk_along_cos <= 1.0, "in [0, 1]")})  # fmt: skip


@dataclass
class FeetConfig:
    """The feet cue (``tracker.proposals.feet``): the low points around the ankles (the feet,
    which the model lacks) lie in front of them; it picks the first pose of someone standing
    and votes in a heading race.

    margin_m: a heading wins when its feet lie this much (m) further forwards on average...
    cost_margin: ...and its fit is at most this fraction worse;
    frames: frames of a race that must show both feet before the cue may switch the heading;
    still_step_m: a frame shows the feet when the pelvis moved less than this (m) along the
        heading since the last frame...
    straight_knee: ...and both knees are bent less than this (rad);
    radius_m, above_ankle_m, min_points: the feet's points: within ``radius_m`` of an ankle
        horizontally and less than ``above_ankle_m`` above it, at least ``min_points`` per ankle.
    """

    enabled: bool = True
    margin_m: float = 0.03
    cost_margin: float = 0.10
    frames: int = 3
    still_step_m: float = 0.02
    straight_knee: float = 0.35
    radius_m: float = 0.25
    above_ankle_m: float = 0.06
    min_points: int = 8

    def __post_init__(self):
        _check("proposals.feet", {
            "margin_m": (self.margin_m >= 0.0, ">= 0"), "cost_margin": (self.cost_margin >= 0.0, ">= 0"),
            "frames": (self.frames >= 1, ">= 1"), "still_step_m": (self.still_step_m >= 0.0, ">= 0"),
            "straight_knee": (self.straight_knee > 0.0, "> 0"), "radius_m": (self.radius_m > 0.0, "> 0"),
            "above_ankle_m": (self.above_ankle_m > 0.0, "> 0"),
            "min_points": (self.min_points >= 1, ">= 1")})  # fmt: skip


@dataclass
class BackwardsConfig:
    """The walking-backwards check (``tracker.proposals.backwards``): a track whose pelvis went
    ``window_m`` within ``window_s`` (seen over at least ``min_span_s``) straight behind its
    heading (cosine below ``cos``) is raced against a search facing the way it went, which may
    take over after ``race_frames`` frames; the next check waits ``retry_s`` seconds. A check
    that fires again within ``repeat_s`` of the last with no heading switch between races with
    the last margin times ``escalate`` (1: never), at most ``max_margin``."""

    enabled: bool = True
    cos: float = -0.8
    window_m: float = 0.30
    window_s: float = 1.0
    min_span_s: float = 0.6
    retry_s: float = 3.0
    race_frames: int = 5
    escalate: float = 2.0
    repeat_s: float = 6.0
    max_margin: float = 0.25

    def __post_init__(self):
        _check("proposals.backwards", {
            "cos": (-1.0 <= self.cos <= 0.0, "in [-1, 0]"), "window_m": (self.window_m > 0.0, "> 0"),
            "window_s": (self.window_s > 0.0, "> 0"), "min_span_s": (0.0 <= self.min_span_s <= self.window_s,
                                                                     "in [0, window_s]"),
            "retry_s": (self.retry_s >= 0.0, ">= 0"),
            "race_frames": (self.race_frames >= 0, ">= 0"), "escalate": (self.escalate >= 1.0, ">= 1"),
            "repeat_s": (self.repeat_s >= 0.0, ">= 0"),
            "max_margin": (self.max_margin >= 0.0, ">= 0")})  # fmt: skip


@dataclass
class CrossedLegsConfig:
    """Crossed legs (``tracker.proposals.crossed_legs``): the right ankle ``distance_m`` or more on
    the left of the left ankle for ``frames`` frames in a row searches both legs again on their
    own halves of the body; the uncrossed pair is kept unless it fits worse by more than
    ``cost_margin`` (a fraction)."""

    enabled: bool = True
    distance_m: float = 0.08
    frames: int = 3
    cost_margin: float = 0.01

    def __post_init__(self):
        _check("proposals.crossed_legs", {
            "distance_m": (self.distance_m >= 0.0, ">= 0"), "frames": (self.frames >= 1, ">= 1"),
            "cost_margin": (self.cost_margin >= 0.0, ">= 0")})  # fmt: skip


@dataclass
class RedetectConfig:
    """Limb re-detection (``tracker.proposals.redetect``): a limb with ``tracker.redetect_points``
    unexplained points within its reach, and ``ratio`` times as many as it explains, is searched
    afresh from the uniform prior; the search is kept when it explains, net, ``gain`` of
    ``redetect_points`` more (nats of eq. 8); after a search that is not kept the limb waits
    ``backoff_min``, then twice as many, ... up to ``backoff_max`` frames."""

    enabled: bool = True
    ratio: float = 1.5
    gain: float = 0.5
    backoff_min: int = 4
    backoff_max: int = 64

    def __post_init__(self):
        _check("proposals.redetect", {
            "ratio": (self.ratio >= 0.0, ">= 0"), "gain": (self.gain >= 0.0, ">= 0"),
            "backoff_min": (self.backoff_min >= 0, ">= 0"),
            "backoff_max": (self.backoff_max >= self.backoff_min, ">= backoff_min")})  # fmt: skip


@dataclass
class UnseenConfig:
    """Unseen limbs to rest (``tracker.proposals.unseen``): in an initialisation, a limb that
    explains fewer than ``min_points`` points, or a leg when fewer than ``min_points`` lie
    ``leg_drop`` (a fraction of the upper leg) below the hips, is put in the rest pose, its
    particles around it (``jitter`` rad). ``report``: every pose lists in POSE ``unseen`` the joints
    that fewer than ``min_points`` points show, on their side of the parts that meet there
    (``mdcad.tracker.visibility``), also when ``enabled`` is false."""

    enabled: bool = True
    min_points: int = 15
    leg_drop: float = 0.35
    jitter: float = 0.02
    report: bool = True

    def __post_init__(self):
        _check("proposals.unseen", {
            "min_points": (self.min_points >= 0, ">= 0"), "leg_drop": (self.leg_drop >= 0.0, ">= 0"),
            "jitter": (self.jitter >= 0.0, ">= 0")})  # fmt: skip


@dataclass
class ClutterConfig:
    """``tracker.clutter``: the clutter term of the likelihood (``mdcad/likelihood/reference.py``).

    enabled: score the points that fusion marks as static scene (``PointCloud.static``:
        furniture, walls, floor that joined the person's cloud) with the floor ``static_cost``
        instead of alpha^2, and leave them out of the explained fraction (loss of track).
    static_cost: their floor, in units of d^2 (at most alpha^2; 0 = they count for nothing).
    """

    enabled: bool = True
    static_cost: float = 0.1

    def __post_init__(self):
        if not 0.0 <= self.static_cost:
            raise ValueError(f"tracker.clutter.static_cost must be >= 0, got {self.static_cost}")


@dataclass
class SupportConfig:
    """``tracker.support``: the floor carries the body (a prior on the legs, not a special case
    of one scene). While the cloud reaches the floor (points lower than ``seen_below`` of the
    height: the lower legs are in view), a leg hypothesis whose ankle ends more than
    ``tolerance`` (m) above its standing height (``filter.ankle_height`` above z = 0) costs, on
    top of its eq. (8) sum, as if each of its scored points were unexplained once per
    ``softness`` (m) of excess, squared. While tracking, the lower of the two ankles counts (the
    other leg at its last estimate), so that one leg may kick, step or climb while the other
    stands; an initialisation's search asks it of each leg. A loose skirt or coat has many more
    points than the shins below it, and legs folded up into it would otherwise explain them
    better than the legs that stand on the floor.

    enabled: apply it (True, the default; False: the likelihood alone, as in the paper; see
        docs/tracking.md for what it does on mdeval's development and test parts).
    tracking: apply it in the frame-to-frame tracking of the legs too, not only in the searches
        from the uniform prior (initialisation, re-detection).
    tolerance: the excess height (m) of the lower ankle that costs nothing: a stride's stance
        foot lifting, a run's flight (a higher jump is charged while it lasts).
    softness: the excess (m) beyond the tolerance that costs one alpha^2 per scored point.
    seen_below: the cloud must hold at least ``min_points`` points below this fraction of the
        height (the lower legs are seen; an upper body alone, someone behind a desk, are free).
    min_points: see ``seen_below``.
    """

    enabled: bool = True
    tracking: bool = True
    tolerance: float = 0.12
    softness: float = 0.05
    seen_below: float = 0.15
    min_points: int = 5

    def __post_init__(self):
        for key in ("enabled", "tracking"):
            if not isinstance(getattr(self, key), bool):
                raise ValueError(f"tracker.support.{key} must be true or false, got {getattr(self, key)!r}")
        _check("support", {
            "tolerance": (self.tolerance >= 0.0, ">= 0"), "softness": (self.softness > 0.0, "> 0"),
            "seen_below": (0.0 < self.seen_below < 1.0, "in (0, 1)"),
            "min_points": (self.min_points >= 1, ">= 1")})  # fmt: skip


@dataclass
class FreeSpaceConfig:
    """``tracker.free_space`` (:mod:`mdcad.tracker.freespace`): where a camera sees through, the
    body is not. Each scored limb's bones are sampled at ``fractions`` of their length; a sample
    that a camera of the group sees past by more than ``margin`` (m) costs ``points``
    unexplained points (eq. 8's value at the threshold each) per such camera. The depth images
    are eroded by ``erode`` strided pixels (the nearest reading round each pixel).

    enabled: apply it in the limbs' tracking and searches (False, the default).
    """

    enabled: bool = False
    points: float = 8.0
    margin: float = 0.10
    erode: int = 1
    fractions: list = field(default_factory=lambda: [0.25, 0.5, 0.75])

    def __post_init__(self):
        if not isinstance(self.enabled, bool):
            raise ValueError(f"tracker.free_space.enabled must be true or false, got {self.enabled!r}")
        _check("free_space", {
            "points": (self.points >= 0.0, ">= 0"), "margin": (self.margin >= 0.0, ">= 0"),
            "erode": (isinstance(self.erode, int) and not isinstance(self.erode, bool) and 0 <= self.erode <= 8,
                      "an integer in [0, 8]"),
            "fractions": (len(self.fractions) >= 1 and all(0.0 <= f <= 1.0 for f in self.fractions),
                          "a list of fractions in [0, 1]")})  # fmt: skip


@dataclass
class FacingConfig:
    """The facing cue (``tracker.proposals.facing``): with the lower legs out of view (no point
    lower than the knees of legs hanging straight) and every camera on one side of the person
    (within 90 degrees of one another, seen from the pelvis), the heading that faces the cameras
    is preferred unless its fit is worse by more than ``cost_margin``: in an initialisation's
    first pose and as a vote in the heading race. Someone seated at a desk or standing close to
    a camera faces it; the nearly symmetric model fits an upper body facing away about as well,
    and neither the feet nor a stride can tell."""

    enabled: bool = True
    cost_margin: float = 0.10

    def __post_init__(self):
        _check("proposals.facing", {"cost_margin": (self.cost_margin >= 0.0, ">= 0")})


@dataclass
class ProposalsConfig:
    """The special cases around the filter (``tracker.proposals``), each its own section."""

    heading: HeadingConfig = field(default_factory=HeadingConfig)
    feet: FeetConfig = field(default_factory=FeetConfig)
    backwards: BackwardsConfig = field(default_factory=BackwardsConfig)
    crossed_legs: CrossedLegsConfig = field(default_factory=CrossedLegsConfig)
    redetect: RedetectConfig = field(default_factory=RedetectConfig)
    unseen: UnseenConfig = field(default_factory=UnseenConfig)
    facing: FacingConfig = field(default_factory=FacingConfig)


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
    thin_by_area: that thinning keeps each point with a weight in proportion to the surface
        it stands for (its range to its camera squared over the focal length squared), so that
        a camera near the person, whose pixels sample the body densely, does not crowd out a
        far one's points (False: every point alike).
    torso_points: the torso partition is scored on a random subset of this many of the
        points the parts it holds fixed do not explain (0 = all of those).
    limb_margin: a limb partition is scored on the points within this distance (m) of the
        limb's previous bones (0 = its whole reach); re-detection searches the whole reach.
    velocity: the fraction of each partition's particles moved by the smoothed velocity of
        the last estimates before the eq. (6) diffusion (a constant-velocity hypothesis beside
        the random walk's zero velocity; 0 = the random walk alone).
    cloud_anchor: in a frame after a lost one or after a gap longer than ``filter.max_dt_scale``
        frames, the fraction of the torso partition's particles whose horizontal position is
        set, before the eq. (6) diffusion, to where the cloud puts the pelvis: the median of the
        cloud's points plus the pelvis's offset from that median in the last explained frame (a
        hypothesis from the data beside the motion model's: after a gap or a slow
        initialisation the track catches up with the body instead of staying behind; 0 = never).
    lost_score: the frame is lost when fewer than this fraction of points is explained.
    publish_score: a pose whose explained fraction is below this (but at least ``lost_score``)
        is reported lost (``reason: low score``) while the track goes on: the tracker's
        confidence check on what it publishes, the same for the first pose as for any other.
        Only the report changes: re-initialisation still waits for ``lost_score``.
        ``lost_score`` or lower: off.
    lost_frames: that many consecutive low-score frames trigger re-initialisation.
    verify_frames: after an initialisation whose best fit facing the other way is nearly as
        good, both headings are tracked this many frames and the better kept (0 = never).
    redetect_points: a limb is searched afresh (uniform prior) when at least this many
        points within its reach are unexplained, and half again as many as it explains
        (0 = never).
    device: OpenCL device spec ('' = automatic: GPU preferred, else CPU), or 'numpy'.
    seed: seed of the tracker's numpy Generator (a seeded run repeats exactly).
    estimate_body: estimate body dimensions from the first frames when no subject is given.
    filter: the filter's tuned constants (:class:`FilterConfig`).
    proposals: the special cases around the filter, each switchable (:class:`ProposalsConfig`).
    body_fit: the online fit of the body's dimensions to the cloud, ``subject.yaml`` or the
        height's standard proportions as its prior (:class:`~mdcad.tracker.bodyfit.BodyFitConfig`).
    clutter: the clutter term for points of the static scene (:class:`ClutterConfig`).
    support: the floor carries the body, a prior on the legs (:class:`SupportConfig`).
    free_space: where a camera sees through, the limbs are not (:class:`FreeSpaceConfig`).
    candidates: compare the other person-shaped clusters the fusion sends with the cloud
        (``fusion.candidates``): at every (re-)initialisation each is initialised on and the
        best explained kept, and while tracking the cluster nearest the track is followed
        (False: the cloud sent first alone).
    compare: how an initialisation compares the clusters (``candidates``): ``points``, each
        cluster is searched and the one whose body explains the most points is kept;
        ``fraction``, only when the cloud sent first explains less than ``lost_score``, the one
        with the highest explained fraction.
    candidate_switch: while tracking, a candidate is followed instead of the cloud sent
        first when its centroid is nearer the track's pelvis by more than this (m).
    new_person: a lost frame of a cloud the fusion took afresh (``extra["new_person"]``: a
        still cluster let go for one that moves, or another person taken after the hold) is
        re-initialised on at once, with its heading race, instead of after ``lost_frames``
        (the track of the cluster before would otherwise be pulled onto it, with its heading);
        and such a cloud is never traded for the candidate nearest the old track.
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
    thin_by_area: bool = False
    torso_points: int = 500
    limb_margin: float = 0.25
    velocity: float = 0.5
    cloud_anchor: float = 0.1
    lost_score: float = 0.45
    publish_score: float = 0.5
    redetect_points: int = 30
    verify_frames: int = 30
    lost_frames: int = 3
    device: str = ""
    seed: int = 0
    estimate_body: bool = True
    filter: FilterConfig = field(default_factory=FilterConfig)
    proposals: ProposalsConfig = field(default_factory=ProposalsConfig)
    body_fit: BodyFitConfig = field(default_factory=BodyFitConfig)
    clutter: ClutterConfig = field(default_factory=ClutterConfig)
    support: SupportConfig = field(default_factory=SupportConfig)
    free_space: FreeSpaceConfig = field(default_factory=FreeSpaceConfig)
    candidates: bool = True
    compare: str = "points"
    candidate_switch: float = 0.3
    new_person: bool = True

    def __post_init__(self):
        from mdcad.model.kinematics import PARTITIONS

        for key in ("candidates", "new_person", "thin_by_area"):
            if not isinstance(getattr(self, key), bool):
                raise ValueError(f"tracker.{key} must be true or false, got {getattr(self, key)!r}")
        if self.compare not in ("points", "fraction"):
            raise ValueError(f"tracker.compare must be 'points' or 'fraction', got {self.compare!r}")
        if not self.candidate_switch >= 0:
            raise ValueError(f"tracker.candidate_switch must be >= 0, got {self.candidate_switch}")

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
        if not 0.0 <= self.cloud_anchor <= 1.0:
            raise ValueError(f"tracker.cloud_anchor must be in [0, 1], got {self.cloud_anchor}")
        if not 0.0 <= self.publish_score <= 1.0:
            raise ValueError(f"tracker.publish_score must be in [0, 1], got {self.publish_score}")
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
