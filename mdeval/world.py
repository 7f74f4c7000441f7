"""One evaluation world: a body doing a mocap motion in a furnished room, seen by Kinects.

A world is fixed by its motion (a clip, or a circle chained from turning clips) and a world
seed. The seed fixes the body (proportions, build, clothing, hair), the room (walls, a wall
within range, furniture), the rig (camera placement, lenses, the calibration errors written
to rig.yaml), the floor's tilt and offset, whether a second person walks by and whether the
person carries something, and the sensor noise. The physical scene stands on its own floor;
the world frame of rig.yaml and of the ground truth is the calibration's, in which that
floor is tilted by about 1 degree and offset by about 2 cm from z = 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mdeval import writer
from mdeval.anthropometry import draw_proportions
from mdeval.body import CLOTHING, HAIR, MARKER_JOINTS, Body, Motion, posed_clip, surface
from mdeval.bvh import load_bvh
from mdeval.errors import EvalError
from mdeval.kinect import Lens, SensorModel, draw_lens, frame_times
from mdeval.raycast import render

__all__ = ["WorldSpec", "World", "build_world", "find_clip", "write_world", "MOCAP_BODY"]

MOCAP_BODY = "mocap-as-recorded"
_STREAM = {"body": 1, "room": 2, "rig": 3, "noise": 4, "extras": 5, "passer": 6}


def default_mocap_dir() -> Path:
    """``$MDCAD_SHARED/data/mocap``, else ``../shared/data/mocap`` beside the repository."""
    import os

    shared = os.environ.get("MDCAD_SHARED")
    base = Path(shared) if shared else Path(__file__).resolve().parents[1].parent / "shared"
    return base / "data" / "mocap"


def find_clip(name: str, mocap_dir: Path) -> Path:
    for p in (mocap_dir / f"{name}.bvh", mocap_dir / "dev" / f"{name}.bvh"):
        if p.is_file():
            return p
    if not mocap_dir.is_dir():
        raise EvalError(f"mocap folder {mocap_dir} not found (set --mocap DIR)")
    raise EvalError(f"unknown clip {name!r}: no {name}.bvh in {mocap_dir} or {mocap_dir / 'dev'}")


#: Effects a diagnostic world can leave out (``--ideal``): each is drawn as usual and then
#: dropped, so an ideal variant differs from the full world of its seed in that effect alone.
IDEAL = ("floor", "calibration", "distortion", "furniture", "passer", "carried", "clothing", "noise")


def ideal_suffix(ideal) -> str:
    return ("_ideal-" + "+".join(sorted(ideal))) if ideal else ""


def check_ideal(ideal) -> tuple[str, ...]:
    bad = [x for x in ideal if x not in IDEAL]
    if bad:
        raise EvalError(f"unknown --ideal effect {bad[0]!r} (known: {', '.join(IDEAL)})")
    return tuple(sorted(set(ideal)))


@dataclass(frozen=True)
class WorldSpec:
    """``motion``: one clip name, or several (a circle: chained until 360 degrees);
    ``body``: 'drawn' (from the seed) or 'mocap-as-recorded'."""

    motion: tuple[str, ...]
    seed: int
    body: str = "drawn"
    seconds: float = 12.0
    passers: tuple[str, ...] = ()
    ideal: tuple[str, ...] = ()

    @property
    def is_circle(self) -> bool:
        return len(self.motion) > 1

    @property
    def name(self) -> str:
        m = ("circle_" + "+".join(self.motion)) if self.is_circle else self.motion[0]
        b = "_mocapbody" if self.body == MOCAP_BODY else ""
        return f"{m}{b}_w{self.seed}{ideal_suffix(self.ideal)}"


@dataclass
class Camera:
    name: str
    lens: Lens
    T_world_camera: np.ndarray  # true pose, camera -> world
    cal_lens: Lens  # what rig.yaml says
    cal_T: np.ndarray


@dataclass
class World:
    spec: WorldSpec
    body: Body
    motion: Motion
    cameras: list[Camera]
    static: list[tuple]
    floor: np.ndarray  # 4x4 physical -> world
    passer: tuple[Body, Motion, float] | None = None
    carried: str | None = None
    info: dict = field(default_factory=dict)


def _rng(seed: int, stream: str, *extra: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), _STREAM[stream], *extra])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot(axis, angle) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def heading(m: Motion) -> np.ndarray:
    """Facing direction (rad) per frame: forward = left x up, left from the hip joint centres."""
    lat = m.j("UpperLeg_L") - m.j("UpperLeg_R")
    f = np.cross(lat, [0.0, 0.0, 1.0])
    return np.arctan2(f[:, 1], f[:, 0])


def _root(m: Motion) -> np.ndarray:
    return 0.5 * (m.j("UpperLeg_L") + m.j("UpperLeg_R"))


def chain_motions(parts: list[Motion], seconds: float, full_turn: bool) -> Motion:
    """Concatenate motions, each re-anchored at the root (position and heading) on the last
    frame of the one before; cyclic over ``parts`` until 360 degrees of turn (``full_turn``)
    or ``seconds``."""
    out = parts[0]
    total = float(np.abs(np.diff(np.unwrap(heading(out)))).sum())
    k = 1
    while len(parts) > 1 and out.t[-1] < seconds and (not full_turn or abs(total) < 2 * math.pi):
        nxt = parts[k % len(parts)]
        k += 1
        h_prev, h0 = heading(out)[-1], heading(nxt)[0]
        Rz = _rz(h_prev - h0)
        p_prev, p0 = _root(out)[-1], _root(nxt)[0] @ Rz.T
        shift = np.array([p_prev[0] - p0[0], p_prev[1] - p0[1], 0.0])
        moved = nxt.transformed(Rz, shift)
        total += float(np.diff(np.unwrap(heading(nxt))).sum())
        n0 = len(out.t)
        out = Motion(np.arange(n0 + len(moved.t) - 1) * out.dt,
                     np.concatenate([out.joints, moved.joints[1:]]), np.concatenate([out.rot, moved.rot[1:]]),
                     out.names, out.dt)  # fmt: skip
    n = int(min(len(out.t), math.floor(seconds / out.dt) + 1))
    return Motion(out.t[:n], out.joints[:n], out.rot[:n], out.names, out.dt)


def make_body(seed: int, kind: str, rng_stream: str = "body") -> tuple[Body, object]:
    rng = _rng(seed, rng_stream)
    if kind == MOCAP_BODY:
        return Body(name=MOCAP_BODY, proportions=None, build=1.0), None
    if kind != "drawn":
        raise EvalError(f"unknown body {kind!r} (known: drawn, {MOCAP_BODY})")
    prop = draw_proportions(rng)
    body = Body(name=f"{prop.sex}-{prop.archetype}", proportions=prop,
                clothing=CLOTHING[int(rng.integers(len(CLOTHING)))], hair=HAIR[int(rng.integers(len(HAIR)))],
                stature=prop.stature, build=prop.build, hip_breadth=prop.hip_breadth,
                ankle_height=prop.ankle_height)  # fmt: skip
    return body, prop


def posed_motion(names: tuple[str, ...], body: Body, mocap_dir: Path, seconds: float) -> Motion:
    parts = []
    dims = None
    for n in names:
        m, dims = posed_clip(load_bvh(find_clip(n, mocap_dir)), body.proportions)
        parts.append(m)
    if body.proportions is None:
        body.stature = dims["height"]
        body.hip_breadth = dims["hip_width"] + 0.16
        body.ankle_height = float(
            np.percentile(np.minimum(parts[0].j("Foot_L")[:, 2], parts[0].j("Foot_R")[:, 2]), 5)
        )
    m = chain_motions(parts, seconds, full_turn=len(names) > 1)
    from mdeval.body import true_dimensions

    body.dims = true_dimensions(m, body.stature)
    return m


def _boxes_furniture(kind: str, x: float, y: float, yaw: float, rng) -> list[tuple]:
    A = _rz(yaw)
    out = []

    def box(cx, cy, cz, hx, hy, hz):
        c = np.array([x, y, 0.0]) + A @ np.array([cx, cy, cz])
        out.append(("B", c, A, np.array([hx, hy, hz])))

    if kind == "table":
        L, W, H = rng.uniform(0.5, 0.8), rng.uniform(0.3, 0.45), rng.uniform(0.70, 0.78)
        box(0, 0, H - 0.02, L, W, 0.02)
        for sx in (-1, 1):
            for sy in (-1, 1):
                box(sx * (L - 0.05), sy * (W - 0.05), (H - 0.04) / 2, 0.025, 0.025, (H - 0.04) / 2)
    elif kind == "chair":
        box(0, 0, 0.45, 0.22, 0.22, 0.025)
        box(-0.2, 0, 0.45 + 0.22, 0.02, 0.22, 0.22)
        for sx in (-1, 1):
            for sy in (-1, 1):
                box(sx * 0.19, sy * 0.19, 0.215, 0.018, 0.018, 0.215)
    else:  # shelf
        H = rng.uniform(1.4, 2.0)
        box(0, 0, H / 2, 0.18, rng.uniform(0.35, 0.55), H / 2)
    return out


def build_world(spec: WorldSpec, mocap_dir: Path | None = None) -> World:
    mocap_dir = Path(mocap_dir) if mocap_dir else default_mocap_dir()
    ideal = check_ideal(spec.ideal)
    body, _ = make_body(spec.seed, spec.body)
    if "clothing" in ideal:
        body.clothing, body.hair = "none", "none"
    motion = posed_motion(spec.motion, body, mocap_dir, spec.seconds)
    room_rng = _rng(spec.seed, "room")
    # centre the trajectory, turn it to a random heading
    root = _root(motion)
    lo, hi = root[:, :2].min(axis=0), root[:, :2].max(axis=0)
    centre = np.array([*(0.5 * (lo + hi)), 0.0])
    Rz = _rz(float(room_rng.uniform(-math.pi, math.pi)))
    motion = motion.transformed(Rz, -(Rz @ centre))
    # rig: two opposed cameras
    rig_rng = _rng(spec.seed, "rig")
    phi = float(rig_rng.uniform(-math.pi, math.pi))
    cams = []
    dist = []
    for i, ang in enumerate((phi, phi + math.pi + math.radians(rig_rng.uniform(-12, 12)))):
        R = float(rig_rng.uniform(2.8, 3.5))
        h = float(rig_rng.uniform(0.9, 1.9))
        eye = np.array([R * math.cos(ang), R * math.sin(ang), h])
        target = np.array([0.0, 0.0, 0.9]) + np.array([*rig_rng.normal(0, 0.15, 2), 0.0])
        T = _look_at(eye, target, roll=math.radians(rig_rng.normal(0, 1.0)))
        lens = draw_lens(rig_rng)
        cal_lens = Lens(fx=lens.fx * (1 + 0.003 * rig_rng.standard_normal()),
                        fy=lens.fy * (1 + 0.003 * rig_rng.standard_normal()),
                        cx=lens.cx + rig_rng.normal(0, 1.0), cy=lens.cy + rig_rng.normal(0, 1.0))  # fmt: skip
        dT = np.eye(4)
        dT[:3, :3] = _rot(rig_rng.standard_normal(3), math.radians(abs(rig_rng.normal(0, 0.3))))
        dT[:3, 3] = rig_rng.normal(0, 0.007, 3)
        if "distortion" in ideal:
            lens = Lens(lens.fx, lens.fy, lens.cx, lens.cy)
        if "calibration" in ideal:
            cal_lens, dT = Lens(lens.fx, lens.fy, lens.cx, lens.cy), np.eye(4)
        cams.append(Camera(f"k{i}", lens, T, cal_lens, T @ dT))
        dist.append(R)
    # floor: physical -> world
    tilt = math.radians(float(rig_rng.uniform(0.5, 1.5)))
    taxis = np.array([*rig_rng.standard_normal(2), 0.0])
    floor = np.eye(4)
    floor[:3, :3] = _rot(taxis, tilt)
    floor[2, 3] = float(rig_rng.choice([-1, 1]) * rig_rng.uniform(0.01, 0.03))
    if "floor" in ideal:
        floor, tilt = np.eye(4), 0.0
    # room: floor slab, walls (one within range), ceiling, furniture away from the path
    static: list[tuple] = []

    A = _rz(phi)
    half_x = max(dist) + float(room_rng.uniform(0.3, 1.2))
    side = [float(room_rng.uniform(1.8, 2.6)), float(room_rng.uniform(2.6, 4.0))]
    if room_rng.random() < 0.5:
        side.reverse()
    static.append(("B", np.array([0.0, 0.0, -0.05]), np.eye(3), np.array([12.0, 12.0, 0.05])))
    static.append(("B", np.array([0.0, 0.0, 2.8 + 0.05]), np.eye(3), np.array([12.0, 12.0, 0.05])))
    for s in (-1, 1):
        static.append(("B", A @ np.array([s * (half_x + 0.05), 0, 1.4]), A, np.array([0.05, 8.0, 1.45])))
    static.append(("B", A @ np.array([0, -(side[0] + 0.05), 1.4]), A, np.array([8.0, 0.05, 1.45])))
    static.append(("B", A @ np.array([0, side[1] + 0.05, 1.4]), A, np.array([8.0, 0.05, 1.45])))
    path = _root(motion)[:, :2]
    furniture = []
    kinds = ["table", "chair", "shelf", "chair", "table"]
    for kind in kinds[: int(room_rng.integers(2, 5))]:
        for _ in range(40):
            lx = float(room_rng.uniform(-half_x + 0.5, half_x - 0.5))
            ly = float(room_rng.uniform(-side[0] + 0.4, side[1] - 0.4))
            p = (A @ np.array([lx, ly, 0.0]))[:2]
            if np.min(np.linalg.norm(path - p, axis=1)) < 1.0:
                continue
            if abs(ly) < 0.9:  # keep the cameras' line of sight to the middle free
                continue
            if any(np.linalg.norm(p - q) < 1.0 for q, _ in furniture):
                continue
            if any(np.linalg.norm(p - c.T_world_camera[:2, 3]) < 1.2 for c in cams):
                continue
            yaw = phi + float(room_rng.uniform(-math.pi, math.pi))
            pieces = _boxes_furniture(kind, p[0], p[1], yaw, room_rng)
            if "furniture" not in ideal:
                static += pieces
                furniture.append((p, kind))
            break
    # extras: a second person, something carried
    ex = _rng(spec.seed, "extras")
    passer = None
    if spec.passers and ex.random() < 0.4:
        pname = spec.passers[int(ex.integers(len(spec.passers)))]
        pbody, _ = make_body(spec.seed, "drawn", "passer")
        pm = posed_motion((pname,), pbody, mocap_dir, 60.0)
        proot = _root(pm)
        d = proot[-1, :2] - proot[0, :2]
        walk_dir = math.atan2(d[1], d[0])
        target_dir = phi + (0.0 if ex.random() < 0.5 else math.pi)
        Rp = _rz(target_dir - walk_dir)
        off = A @ np.array([0.0, float(ex.choice([-1, 1]) * ex.uniform(1.3, 1.9)), 0.0])
        mid = Rp @ np.array([*(0.5 * (proot[0, :2] + proot[-1, :2])), 0.0])
        pm = pm.transformed(Rp, off - mid * [1, 1, 0])
        t0 = float(ex.uniform(0.0, max(motion.t[-1] - 0.5 * pm.t[-1], 0.1)))
        passer = (pbody, pm, t0) if "passer" not in ideal else None
    carried = None
    if spec.body != MOCAP_BODY and ex.random() < 0.3:
        carried = ["bag-right", "bag-left", "box-both"][int(ex.integers(3))]
    if "carried" in ideal:
        carried = None
    motion = motion.transformed(floor[:3, :3], floor[:3, 3])
    if passer:
        passer = (passer[0], passer[1].transformed(floor[:3, :3], floor[:3, 3]), passer[2])
    static = [_move(p, floor) for p in static]
    info = {
        "body": body.name, "clothing": body.clothing, "hair": body.hair,
        "proportions": body.proportions.as_dict() if body.proportions else None,
        "furniture": [k for _, k in furniture], "walls_side_m": [round(s, 2) for s in side],
        "passer": (passer[0].name if passer else None), "carried": carried,
        "floor_tilt_deg": round(math.degrees(tilt), 3), "floor_offset_m": round(float(floor[2, 3]), 4),
    }  # fmt: skip
    return World(spec, body, motion, cams, static, floor, passer, carried, info)


def _move(p, T):
    R, t = T[:3, :3], T[:3, 3]
    if p[0] in ("E", "B"):
        return (p[0], R @ p[1] + t, R @ p[2], p[3])
    return ("F", R @ p[1] + t, R @ p[2], p[3], p[4], p[5])


def _look_at(eye, target, roll=0.0) -> np.ndarray:
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=1) @ _rot([0, 0, 1], roll)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, eye
    return T


def carried_prims(kind: str | None, J, R, idx) -> list[tuple]:
    if not kind:
        return []
    if kind == "box-both":
        c = 0.5 * (J[idx["Hand_L"]] + J[idx["Hand_R"]])
        lat = J[idx["Hand_L"]] - J[idx["Hand_R"]]
        w = max(float(np.linalg.norm(lat)) / 2 - 0.03, 0.08)
        A = _rz(math.atan2(lat[1], lat[0]))
        return [("B", c + [0, 0, 0.02], A, np.array([w, 0.14, 0.12]))]
    side = "R" if kind == "bag-right" else "L"
    w, e = J[idx[f"Hand_{side}"]], J[idx[f"LowerArm_{side}"]]
    d = (w - e) / max(np.linalg.norm(w - e), 1e-6)
    c = w + 0.10 * d + np.array([0, 0, -0.16])
    return [("B", c, _rz(math.atan2(d[1], d[0])), np.array([0.16, 0.06, 0.14]))]


def frame_prims(world: World, t: float) -> list[tuple]:
    J, R = world.motion.at(t)
    prims = surface(world.body, J, R, world.motion.idx)
    prims += carried_prims(world.carried, J, R, world.motion.idx)
    if world.passer:
        pb, pm, t0 = world.passer
        if 0.0 <= t - t0 <= pm.t[-1]:
            Jp, Rp = pm.at(t - t0)
            prims += surface(pb, Jp, Rp, pm.idx)
    return prims


def groundtruth(world: World) -> tuple[np.ndarray, np.ndarray]:
    """Sample times ``(k,)`` (the mocap frames, common clock) and markers ``(k, 4, 3)``
    RW, LW, RA, LA: joint centres of mdeval's skeleton, world metres."""
    m = world.motion
    cols = [m.idx[MARKER_JOINTS[k]] for k in ("RW", "LW", "RA", "LA")]
    return m.t.copy(), m.joints[:, cols].copy()


def write_world(world: World, out: Path, progress=None) -> Path:
    """Render and write the recording (format v1) of ``world`` to ``out``."""
    out = Path(out)
    seconds = float(world.motion.t[-1]) + 1e-6
    w = writer.RecordingWriter(out)
    w.write_rig([(c.name, c.cal_lens, c.cal_T) for c in world.cameras])
    w.write_subject(world.body.dims)
    sensor = SensorModel(noise="noise" not in world.spec.ideal)
    for ci, cam in enumerate(world.cameras):
        rays = cam.lens.rays().astype(np.float32)
        Tcw = np.linalg.inv(cam.T_world_camera)
        Rcw, tcw = Tcw[:3, :3], Tcw[:3, 3]
        size = (cam.lens.height, cam.lens.width)
        bg = render(world.static, rays, cam.lens.K, size, Rcw, tcw, margin=8)
        static = sensor.structure(bg, cam.lens.fx)
        times = frame_times(_rng(world.spec.seed, "noise", ci, 1), seconds)
        noise = _rng(world.spec.seed, "noise", ci, 2)
        for t in times:
            roi = [0, 0, 0, 0]
            z = render(
                frame_prims(world, float(t)), rays, cam.lens.K, size, Rcw, tcw, depth=bg.copy(), roi=roi
            )
            w.add_frame(cam.name, float(t), sensor.measure(z, noise, cam.lens.fx, roi=roi, static=static))
        w.flush(cam.name)
        if progress:
            progress(cam.name, len(times))
    t, mk = groundtruth(world)
    w.write_groundtruth(t, mk)
    w.write_info(world_description(world))
    return out


def world_description(world: World) -> dict:
    cams = []
    for c in world.cameras:
        L = c.lens
        cams.append(
            {
                "name": c.name,
                "fx": L.fx,
                "fy": L.fy,
                "cx": L.cx,
                "cy": L.cy,
                "k1": L.k1,
                "k2": L.k2,
                "p1": L.p1,
                "p2": L.p2,
                "T_world_camera_true": c.T_world_camera.round(6).tolist(),
            }
        )
    s = world.spec
    return {
        "generator": "mdeval",
        "motion": list(s.motion),
        "seed": s.seed,
        "body_kind": s.body,
        "ideal": list(s.ideal),
        "seconds": s.seconds,
        **world.info,
        "true_dimensions": world.body.dims,
        "cameras_true": cams,
    }
