# mdcad daemon configuration (`mdcad run --config /etc/mdcad/mdcad.yaml`).
#
# Every key is listed here with its default value (the stages' own sections commented out, see
# below); delete what you do not change. Unknown keys
# and wrong types are errors naming the file and the key path (exit status 78, so systemd does not
# restart-loop); `mdcad config check FILE` validates a file, `mdcad config show FILE` prints the
# effective configuration. `systemctl reload mdcad` (SIGHUP) re-reads the file: a bad file is
# logged and the running configuration kept. Lengths are metres, times seconds, angles radians.

server:
  host: 127.0.0.1          # address to bind; loopback by default. 0.0.0.0 (or ::) serves the LAN
  port: 7110               # UDP port of protocol v1 (docs/protocol.md)
  max_subscribers: 16      # leases held at once; more WATCHes get ERROR "subscriber limit"
  max_per_address: 4       # leases one source address may hold (one host cannot lock the others out);
                           # with the table full, a new address takes the oldest lease of the address
                           # holding the most (docs/protocol.md, "Leases")
  max_per_network: 8       # leases one /24 (IPv4) or /64 (IPv6) may hold
  allow: []                # networks that may talk to mdcad, e.g. [127.0.0.0/8, 192.168.1.0/24]; anything
                           # else gets no reply at all. [] = loopback only (127.0.0.0/8, ::1)
  outputs_outside_allow: false  # push and multicast destinations must lie inside `allow` unless true
  lease_s: 10              # a subscription lasts this long unless renewed by a WATCH with the cookie
  cookie_window_s: 30      # a cookie is valid for 1-2 windows (keyed hash of address + window)
  push: []                 # POSE to fixed destinations without a handshake, e.g.
                           #   push: [{host: 192.168.1.20, port: 9000}]
  multicast:
    group: ""              # e.g. 239.255.71.10 sends every POSE to that group ("" = off)
    port: 7111             # multicast destination port
    ttl: 1                 # multicast TTL (1 = this network segment)
    interface: ""          # local IPv4 address of the interface to send on ("" = system choice)
  rate_limit:              # token buckets for every reply to requests (ERROR, VERSION/CHALLENGE, STATUS)
    per_address_hz: 10     # replies per second per source address...
    per_address_burst: 20  # ...with bursts of this many
    global_hz: 500         # replies per second for the whole server...
    global_burst: 1000     # ...with bursts of this many
    table_size: 4096       # addresses remembered (least recently seen forgotten first)

vmc:                       # VMC protocol output (OSC bundles, docs/clients.md); `mdcad run --vmc HOST:PORT`
  # host: ""               # where to send ("" = off), e.g. 127.0.0.1; must lie inside server.allow
  #                        # unless server.outputs_outside_allow
  # port: 39539            # the VMC receivers' usual port

smoothing:                 # One Euro filter (Casiez et al., CHI 2012) on published poses, per output
  # json: none             # the JSON stream (subscribers, push, multicast): none | one_euro
  # vmc: none              # the VMC output: none | one_euro
  # min_cutoff: 2.0        # Hz, the cut-off at rest: lower = less jitter standing still, more lag
  # beta: 1.0              # how fast the cut-off rises with speed (per m/s or rad/s): higher = less lag
  #                        # (the trade, measured: docs/clients.md, "Smoothing")
  # d_cutoff: 1.0          # Hz, the cut-off of the speed estimate
  # reset_after_s: 0.5     # a gap (or a lost pose) longer than this restarts the filter

pipeline:                  # (frames waiting for fusion are bounded by grouping.max_pending / max_ready)
  track_queue: 1           # fused clouds waiting for the tracker; fusion waits for room here and keeps
                           # only the newest group meanwhile (the older ones dropped, counted as fuse)
  just_in_time: true       # fuse a group only when the tracker is waiting for it, so a cloud never ages
                           # in the queue for a whole tracker step (lowest latency); false: fuse the next
                           # group while the tracker works (more frames per second with spare cores)
  publish_queue: 8         # poses waiting to be sent (full: the oldest is dropped, counted)
  max_track_hz: 0          # cap on tracked frames per second (0 = as fast as the tracker runs)
  read_timeout_s: 0.25     # how long one Source.read waits for a frame
  stall_s: 2.0             # a camera without frames this long is "stalled" in STATUS...
                           # ...and is reopened after 3x this, or at once when its source went offline
  reconnect_initial_s: 0.5 # first delay before reopening a failed camera...
  reconnect_max_s: 10.0    # ...doubling up to this
  watchdog_stall_s: 10.0   # a stage thread silent this long stops the systemd WATCHDOG=1 pings
  startup_wait_s: 5.0      # at start, tracking waits until every camera is online, at most this long
                           # (a track initialised on one camera's one-sided view can lock onto a wrong pose)
  anytime: true            # fit the tracker's work per frame (particles, layers, points) to budget_ms, so it
                           # keeps camera rate on a loaded machine; the tracker: section is the ceiling
  budget_ms: 0             # time one frame may take, fusion and tracking (0 = one camera period at tracker.rate_hz)
  min_particles: 100       # the fewest particles per partition the budget goes down to
  confirm_frames: 3        # after start or a lost pose, this many tracked poses in a row go out as lost
                           # (no positions) before one is published with positions
  nice: -5                 # the daemon's nice value, set at start where the system allows it (root,
                           # CAP_SYS_NICE, the unit's LimitNICE): a game's busy cores then preempt the
                           # tracker less; never lowers a higher priority; null = as started

rig: ""                    # rig.yaml with each camera's intrinsics and extrinsics (from `mdcad calibrate`);
                           # relative paths are relative to this file. Required when cameras are listed.
subject: ""                # optional subject.yaml (body dimensions); without it they are estimated

cameras: []                # empty: the built-in simulated rig (see simulation:). A real rig, e.g.
#  - name: left            # must be a camera name in the rig file
#    source: openni2       # simulated | openni2 | oni | recording
#    uri: "freenect://0"   # openni2: device URI (freenect://N, vid/pid@bus/address) ...
#    serial: ""            # ... or the serial number (Xtion/Carmine; stable across replugs)
#  - name: right
#    source: oni           # an ONI recording played in real time
#    path: /var/lib/mdcad/right.oni
#    options: {}           # further options handed to the source unchanged

simulation:                # the simulated rig used when cameras: is empty
  cameras: 2               # 1..8 virtual Kinect v1 cameras around the room
  seed: 0                  # body proportions, noise and timing
  motion: ""               # built-in motion name or a BVH file ("" = the simulator's default)
  rate_hz: 30.0            # frames per second per camera
  use_subject: true        # give the tracker the simulated person's true body dimensions
                           # (false: it estimates them, as with a real person and no subject.yaml)
  render_process: true     # render each simulated camera in a child process of its own, as a real
                           # camera's driver would deliver frames (false: in the daemon's threads)
  render_priority: camera  # that process's priority: camera (5 nice levels above the daemon's where
                           # allowed: a camera's hardware does not slow under load) or idle (in the
                           # time the tracker leaves; when late, the frame is drawn in the daemon)

# The grouping, fusion and tracker sections belong to those stages: every key is optional and
# defaults to the stage's own default, shown here commented out (uncomment a line to change it).
# They are validated against the stages' dataclasses (mdcad.fusion.grouping.GroupingConfig,
# mdcad.fusion.fusion.FusionConfig, mdcad.tracker.config.TrackerConfig).

grouping:                  # frames of unsynchronised cameras -> one group per tracker step
  # rate_hz: 30.0          # nominal camera rate
  # tolerance: null        # max |stamp - reference| in a group (null = half a frame period)
  # deadline: null         # a group leaves this long after its first frame (null = 1.5 x tolerance)
  # dead_after: 0.5        # a camera silent this long is not waited for
  # reuse: null            # a camera missing from a group is filled with its next frame when that comes
  #                        # before the deadline, else with its previous frame if that is this close
  #                        # to the reference, seconds (null = one frame period, 0 = never fill)
  # max_pending: 8         # frames kept per camera (oldest dropped, counted)
  # max_ready: 2           # finished groups waiting for fusion (oldest dropped, counted)

fusion:                    # depth -> one segmented person cloud in the world frame (paper V-A)
  # method: stride         # stride | voxel
  # factor: 16             # stride: keep 1 pixel in factor (a square number; 16 = every 4th row and column)
  # voxel_size: 0.04       # voxel: cell edge
  # voxel_stride: 2        # voxel: pixel stride before the voxel grid
  # min_depth: 0.4         # readings nearer than this are invalid
  # max_depth: 8.0         # readings farther than this are invalid
  # floor_height: 0.04     # drop points at z <= this (null keeps the floor)
  # room_box: null         # working volume [[xmin, ymin, zmin], [xmax, ymax, zmax]] (null = none)
  # min_views: 0           # keep points seen by >= this many cameras (0 = all of them; 1 = no view test)
  # view_margin: 0.05      # each camera's view is widened by this fraction of the image on each side
  # ceiling: 2.5           # drop points above this height (null = no limit)
  # background_frames: 0   # learn a per-pixel background from this many empty-room frames (0 = off)
  # background_margin: 0.04  # background tolerance = margin + k z^2 ...
  # background_k: 0.01156  # ... with this k
  # segment: true          # cluster the cloud and keep the person (false: keep every cropped point)
  # cluster_tolerance: 0.05  # Euclidean clustering cell
  # min_cluster_points: 30 # smaller clusters are noise
  # cluster_above: 0.10    # cluster what is this high over the floor, then attach the feet below (0 = all points):
  #                        # the noise of a far floor just above the crop no longer joins people to furniture
  # max_people: 1          # clusters reported; the cloud is the first
  # search_radius: 0.5     # keep following the cluster nearest its last position within this
  # search_motion: true    # ...or within this of the segment from it along the person's motion
  # search_max_speed: 4.0  # the person's speed for search_motion is at most this (m/s)
  # hold_s: 2.0            # with none within reach, take no other cluster for the person this long (s; 0 = off)
  # candidates: 2          # other person-shaped clusters sent with the cloud, for the tracker to compare
  #                        # at (re-)initialisation and to follow (0 = off: the cloud alone)
  # person_min_height: 0.9 # a person's top is at least this high...
  # person_max_height: 2.4 # ...and at most this high
  # person_max_width: 2.2  # horizontal extent at most (arms spread)
  # person_max_bottom: 0.7 # a person's lowest point is below this
  # person_cut_view: true  # ...unless the view ends there: the cluster's lowest pixels lie at the image's
  #                        # bottom edge or just above something nearer (a desk): an upper body in view
  # person_cut_min_extent: 0.30  # such a cut-off person is at least this tall (m)
  # attach_margin: 0.30    # other clusters within the person's box grown by this join it
  # view_rescue: 0.30      # points outside a camera's view within this of the person, joined to them, stay (0 = off)
  # view_follow_s: 0.5     # the rescue follows the person out of the common view: this long after a cloud, the
  #                        # readings within its box (grown by view_rescue) stay, one camera's view of the person (0 = off)
  # follow_nearest: true   # ...and with no person left in the common view, the person-sized cluster nearest the
  #                        # last cloud is the person (false: the largest, none when wider than a person)
  # floor_fit: true        # fit the floor plane (RANSAC) and crop floor_height above it, not above z = 0
  # floor_fit_every: 15    # groups between two floor fits
  # floor_fit_band: 0.12   # a fit uses the points within this of the current floor plane
  # floor_fit_max_tilt_deg: 5.0  # a fitted floor tilts at most this much from z = 0...
  # floor_fit_max_shift: 0.10    # ...and lies at most this far from z = 0 under the rig's centre
  # static_map: true       # learn the static scene outside the person; its points in the person's cloud are marked
  # static_voxel: 0.05     # the static map's voxel edge
  # static_after_s: 1.0    # a voxel occupied outside the person this long is static...
  # static_hold_s: 30.0    # ...and stays static this long after it was last seen outside the person
  # static_person_max: 0.8 # a person-shaped cluster with this fraction of static points is not the person (1 = off)
  # still_release: true    # a person moves, a shelf does not: the cluster sent first that has not moved since
  #                        # it was taken is let go for a person-shaped cluster that moves (docs/fusion.md)
  # still_window_s: 0.3    # ...once it has been watched this long after the map settled (still_after_s + still_settle_s)
  # still_max: 0.06        # it moved in a group when more of its points than this lie in unsettled voxels...
  # moving_min: 0.5        # ...and the cluster it is let go for has at least this share in them
  # still_gap_s: 1.0       # a voxel unseen this long (hidden by someone passing) is unsettled when seen again
  # still_after_s: 0.5     # a voxel occupied this long (gaps of at most still_gap_s) is settled
  # still_settle_s: 0.2    # the watch begins once the map has had still_after_s + this to settle
  # still_grow: 1          # a cluster let go marks its voxels static and those this many voxels round them
  # confirm_moves: 2       # a pose on the cluster sent first is reported lost (reason: still) until it has moved
  #                        # in this many groups, while something else moves (0 = off; docs/fusion.md)
  # confirm_motion_px: 50  # something else moves: this many changed readings away from that cluster...
  # confirm_motion_s: 0.5  # ...within this long
  # still_from_start_s: 0.1 # the still watch reads the voxels seen in its first this long as settled

tracker:                   # annealed partitioned particle filter (paper IV)
  # particles: 2000        # particles per partition (the paper used 2000)
  # rate_hz: 30.0          # camera rate the sigmas are per frame of; skipped frames widen the diffusion
  # layers: 2              # annealing layers per partition while tracking
  # init_layers: 6         # annealing layers while (re-)initialising
  # survival: 0.5          # survival rate that sets each layer's annealing exponent
  # layer_decay: 0.6       # diffusion noise shrinks by this factor per layer
  # sigmas:                # eq. (6) motion noise per partition and DOF (metres / radians per frame);
  #   torso: [0.03, 0.03, 0.015, 0.1, 0.04, 0.04]   # a partition left out keeps its default
  #   rarm: [0.2, 0.2, 0.2, 0.2]
  #   larm: [0.2, 0.2, 0.2, 0.2]
  #   rleg: [0.15, 0.08, 0.08, 0.18]
  #   lleg: [0.15, 0.08, 0.08, 0.18]
  # alpha: 1.0             # data-association threshold of the scaled signed distance (eq. 9)
  # sigma: 0.35            # std of the scaled signed distance (eq. 8)
  # max_points: 2500       # the cloud is thinned to this many points per frame
  # thin_by_area: false    # ...each point weighted by the surface it stands for, (range / focal length)^2
  # torso_points: 500      # the torso partition is scored on a random subset of this many points (0 = all)
  # limb_margin: 0.25      # a limb is scored on the points this close (m) to its previous bones (0 = its reach)
  # velocity: 0.5          # fraction of particles moved by the recent velocity before the random walk
  #                        # (a constant-velocity hypothesis for fast motion; 0 = random walk alone)
  # new_person: true       # a lost frame of a cluster the fusion took afresh (a still one let go, another person
  #                        # after the hold) is searched at once, with its heading race, not after lost_frames
  # cloud_anchor: 0.1      # after a lost frame or a gap: this fraction of the torso's particles starts
  #                        # where the cloud puts the pelvis (its median + the last offset; 0 = never)
  # lost_score: 0.45       # a frame is lost when fewer than this fraction of points is explained...
  # lost_frames: 3         # ...and that many lost frames in a row re-initialise the track
  # publish_score: 0.5     # a pose explained less than this is reported lost (reason: low score) while
  #                        # the track goes on (lost_score or lower: off)
  # candidates: true       # at each (re-)initialisation fit every person-shaped cluster the fusion sent
  #                        # (fusion.candidates) and keep the best explained; while tracking follow the nearest
  # compare: points        # points: keep the cluster whose body explains the most points; fraction: compare
  #                        # only when the first explains less than lost_score, by the explained fraction
  # candidate_switch: 0.3  # ...a candidate this much nearer the track's pelvis than the cloud sent first (m)
  # verify_frames: 30      # after an initialisation, a nearly as good opposite heading is tracked
  #                        # beside the best for this many frames and the better kept (0 = never)
  # redetect_points: 30    # a limb with this many unexplained points in reach (and 1.5x what it explains)
  #                        # is searched afresh from the uniform prior (0 = never)
  # device: ""             # OpenCL device ("" = GPU preferred, else CPU; gpu, cpu, pocl, P:D, a name),
  #                        # or numpy (the reference, only when named); MDCAD_CL_DEVICE overrides "";
  #                        # a spec that matches no device is an error (mdcad run exits 78)
  # seed: 0                # seed of the tracker's random generator
  # estimate_body: true    # estimate body dimensions from the first frames when no subject is given
  # filter:                # the filter's tuned constants (docs/tracking.md)
  #   min_points: 30       # a frame with fewer points is not scored (lost)
  #   foot_top: 0.055      # points below this fraction of height are the feet's: the legs are not scored on them
  #   midline_m: 0.03      # an initialisation searches each leg on its half of the body and this far (m) across
  #   ankle_height: 0.039  # ankle joint above the floor (fraction of height), for the initial pelvis height
  #   head_centre: 0.10    # head ball above the neck (fraction of height); it holds the head's points
  #   head_radius: 0.075   # head ball radius (fraction of height)
  #   max_dt_scale: 4.0    # the longest gap (frames) the motion model bridges (velocity, diffusion)
  #   gap_growth: 0.0      # after a gap of g frames eq. (6) diffuses min(g, max_dt_scale) ** this wider
  #                        # (1: linear, 0.5: a random walk's spread, 0: the per-frame sigmas)
  #   max_speed: 4.0       # bound of the constant-velocity prediction (m/s)...
  #   max_angular_speed: 15.0  # ...and of its angles (rad/s)
  #   height_frames: 15    # frames over which the height of a subject without subject.yaml is estimated
  #   height_in_range: true  # only frames whose cloud top lies within 1.2-2.2 m count among them
  #   min_limb_points: 5   # a tracked limb with fewer points near its previous bones keeps its estimate
  #   torso_prior: [0.12, 0.12, 0.08, 0.45, 0.3, 0.2]  # initial torso search box (+-m x y z, +-rad yaw pitch roll)
  #   refine_passes: 2     # passes of the filter after each heading's coarse initial search
  #   round_ratio: 0.6     # a trunk this round (spread ratio) is searched facing four ways, not two
  #   head_column_m: 0.15  # no legs in view: the pelvis hangs from the highest points this close (m,
  #                        # horizontally) to the points' median: the head, not a raised hand (0: all)
  # proposals:             # the special cases around the filter, each switchable (enabled: false)
  #   heading:             # the heading race after an initialisation (lasts verify_frames frames)
  #     enabled: true
  #     rival_margin: 0.25     # the turned-round fit is raced when within this fraction of the best
  #     walk_evidence_m: 0.15  # pelvis travel after which the heading that walks forwards wins...
  #     walk_cost_margin: 0.03 # ...unless it fits worse by more than this fraction...
  #     walk_along_cos: 0.5    # ...and only when the pelvis went within this cosine of the heading's axis
  #   feet:                # the feet cue: first pose of someone standing, a vote in the heading race
  #     enabled: true
  #     margin_m: 0.03     # a heading whose feet lie this much further forwards (m) wins...
  #     cost_margin: 0.10  # ...if it fits at most this fraction worse
  #     frames: 3          # raced frames showing the feet before the cue may switch the heading
  #     still_step_m: 0.02 # a frame shows the feet when the pelvis moved less than this along the heading...
  #     straight_knee: 0.35  # ...and both knees bend less than this (rad)
  #     radius_m: 0.25     # the feet's points: within this of an ankle horizontally...
  #     above_ankle_m: 0.06  # ...less than this above it...
  #     min_points: 8      # ...at least this many per ankle
  #   backwards:           # the walking-backwards check: a search facing the way the pelvis went is raced
  #     enabled: true
  #     cos: -0.8          # the pelvis went within this cosine of straight behind the heading...
  #     window_m: 0.30     # ...this far (m)...
  #     window_s: 1.0      # ...within this long (s)...
  #     min_span_s: 0.6    # ...seen over at least this long (s)
  #     retry_s: 3.0       # seconds between checks after a race
  #     race_frames: 5     # frames before the search may take over the track
  #     escalate: 2.0      # a check again within repeat_s, no switch between: the last margin times this
  #     repeat_s: 6.0      # (1: every race at the heading race's walk_cost_margin)
  #     max_margin: 0.25   # the largest walking margin it reaches
  #   crossed_legs:        # legs that swapped sides are searched again on their own halves of the body
  #     enabled: true
  #     distance_m: 0.08   # the right ankle this far on the left of the left ankle...
  #     frames: 3          # ...this many frames in a row
  #     cost_margin: 0.01  # the uncrossed pair is kept unless it fits worse by more than this fraction
  #   redetect:            # limb re-detection (on when redetect_points > 0)
  #     enabled: true
  #     ratio: 1.5         # due when the unexplained points are also this many times those the limb explains
  #     gain: 0.5          # kept when it explains, net, this fraction of redetect_points more (eq. 8 nats)
  #     backoff_min: 4     # frames a limb waits after a search not kept, doubling...
  #     backoff_max: 64    # ...up to this many
  #   unseen:              # limbs out of view in an initialisation are put in the rest pose
  #     enabled: true
  #     min_points: 15     # a limb explaining fewer points (a leg: fewer points low enough) is unseen
  #     leg_drop: 0.35     # "low enough": this many upper legs below the hips
  #     jitter: 0.02       # spread (rad) of its particles around the rest pose
  #     report: true       # every pose lists in POSE "unseen" the joints fewer than min_points points show
  #                        # (on their side of the parts meeting there): the model's, not measured
  #   facing:              # legs out of view and cameras on one side: the heading facing the cameras
  #     enabled: true      # goes first in an initialisation and votes in the heading race...
  #     cost_margin: 0.10  # ...unless it fits worse by more than this fraction
  # body_fit:              # body dimensions fitted to the cloud online, subject.yaml / standard proportions the prior
  #   enabled: false       # off by default (docs/tracking.md, "Generalisation mechanisms")
  #   params: [trunk_width]  # of shoulder_width, hip_width, torso, upper_arm, lower_arm, upper_leg, lower_leg, trunk_width
  #   every: 3             # observe every this many tracked frames...
  #   update_every: 6      # ...and move the parameters after this many observations
  #   memory: 30           # an observation's evidence fades by 1/memory per later observation
  #   step: 0.02           # evidence at k steps (a fraction of the value), k = -reach..reach
  #   reach: 2
  #   bound: 0.3           # a parameter stays within this fraction of its prior's mean
  #   subject_sigma: 0.02  # error (m) of a subject.yaml length
  #   population_sigma: 0.08  # relative spread of a proportion from the height (and of the trunk's width)
  #   points: 400          # points per observation
  #   min_score: 0.8       # frames explaining less of the cloud are not observed
  # clutter:               # the clutter term: points fusion marks as static scene (furniture, walls, floor)
  #   enabled: true        # ...are floored at static_cost in eq. (8) and left out of the explained fraction
  #   static_cost: 0.1     # their floor (units of d^2, at most alpha^2)
  # support:               # the floor carries the body: a prior on the legs (docs/tracking.md)
  #   enabled: true        # false: the likelihood alone (legs fold up into a loose skirt or coat)
  #   tracking: true       # in frame-to-frame tracking too, not only in searches from the uniform prior
  #   tolerance: 0.12      # m the lower ankle may be above its standing height for free
  #   softness: 0.05       # m of excess beyond it that costs one alpha^2 per scored point
  #   seen_below: 0.15     # only while the cloud has min_points points below this fraction of the height
  #   min_points: 5
  # free_space:            # where a camera sees through, the limbs are not (docs/tracking.md)
  #   enabled: false       # true: charge limb samples a camera sees past (off: more wrong headings)
  #   points: 8.0          # unexplained points each such sample costs, per camera
  #   margin: 0.10         # how much further (m) the camera must see than the sample
  #   erode: 1             # the depth images' nearest reading within this many strided pixels
  #   fractions: [0.25, 0.5, 0.75]  # where each bone is sampled (fractions of its length)

transport:                 # Zenoh: sensor nodes (`mdcad node`) and the fusion node; docs/distributed.md
  # kind: zenoh            # the only transport
  # mode: peer             # peer | client (client: through a Zenoh router)
  # listen: []             # endpoints to accept sessions on, e.g. [tcp/127.0.0.1:7447] (fusion node)
  # connect: []            # endpoints to connect to, e.g. [tcp/127.0.0.1:7447] (sensor node); no
  #                        # endpoint: no transport. Multicast and gossip scouting are always off
  # prefix: mdcad          # first chunk of every key expression
  # pose_key: poses        # the fusion node publishes every pose (POSE JSON) on <prefix>/<pose_key>
  # clock: ntp             # ntp: node clocks are disciplined (NTP/PTP), measured and checked, not
  #                        # corrected; estimate: each node's measured offset is subtracted
  # max_clock_offset_s: null  # a node off (ntp) or uncertain (estimate) by more is refused
  #                        # (null = half a frame, 0.5 / grouping.rate_hz)
  # clock_interval_s: 0.5  # how often the fusion node measures each node's clock offset
  # lease_ms: 1000         # a peer silent this long is dropped (its liveliness token goes)
  # stale_s: 0.5           # a connected node's camera silent this long shows stalled
  # insecure: false        # allow endpoints beyond loopback without mutual TLS
  # tls: {}                # mutual TLS for tls/ endpoints: root_ca, certificate, private_key (files,
  #                        # from tools/make-node-certs); every endpoint must then be tls/

logging:
  level: info              # debug | info | warning | error (stderr; journald keeps the levels)

health:                    # `mdcad health`
  status_timeout_s: 0.5    # wait this long for a running daemon's STATUS
  require_opencl: true     # no usable OpenCL device is a problem
  require_openni2: false   # no libOpenNI2 is a problem (also when openni2/oni cameras are configured)

view:                      # the operator's live web page (docs/viewer.md); off unless http is set
  # http: ""               # HOST:PORT to serve it on, e.g. 127.0.0.1:7180 (`mdcad run --http` overrides)
  # token: ""              # required in every request when set (>= 16 characters); bound beyond
  #                        # loopback without one, a token is made at start and printed once
  # allow_control: false   # control actions from the page (only `mdcad view` has any: play/pause/step)
  # max_connections: 128   # open HTTP connections at once; more are closed at once
  # idle_timeout_s: 10     # an idle connection is closed after this long
  # max_fps: 15            # the page asks for at most this many frames per second
