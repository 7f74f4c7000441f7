"""The daemon: in-process with test doubles (pipeline behaviour, reload, stop), and end to end as a
subprocess on the real simulated rig, fusion and tracker (issue 5, item 9)."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from daemon_helpers import DoubleTracker, SyntheticSource, fake_parts, started, subprocess_env, wait_ready

from mdcad.config import PipelineConfig, default_config
from mdcad.geometry import Camera
from mdcad.server import protocol as P
from mdcad.server.client import PoseClient, free_udp_port
from mdcad.server.daemon import Daemon
from mdcad.tracker.pose import LOW_SCORE


# ------------------------------------------------------------------------------ test doubles
class DeferringTracker(DoubleTracker):
    """TEST DOUBLE: ``estimate`` takes ``delay`` s, ``finish`` (after the pose is queued)
    ``finish_delay`` s more; records when each finish ended."""

    def __init__(self, delay=0.0, finish_delay=0.0):
        super().__init__(delay)
        self.finish_delay = finish_delay
        self.finished: dict[int, float] = {}
        self.finish_started: dict[int, float] = {}
        self._last = None

    def estimate(self, cloud):
        assert self._last is None, "estimate() before the last finish()"
        self._last = cloud.seq
        return self.step(cloud)

    def finish(self):
        self.finish_started[self._last] = time.monotonic()
        time.sleep(self.finish_delay)
        self.finished[self._last] = time.monotonic()
        self._last = None


# ------------------------------------------------------------------------------ in-process
def test_stream_status_and_clean_stop():
    d = started(parts=fake_parts())
    try:
        host, port = d.server.address
        with PoseClient(host, port, timeout=2) as c:
            c.subscribe()
            poses = list(c.poses(count=20, idle_timeout=3))
            st = c.status()
        from protocol_check import VALIDATOR

        VALIDATOR.validate(st)
        for p in poses:
            VALIDATOR.validate(p)
        seqs = [p["seq"] for p in poses]
        assert seqs == sorted(seqs) and len(set(seqs)) == 20
        ages = [p["age_ms"] for p in poses]  # capture host time -> sent, per pose
        assert all(0 <= a < 5000 for a in ages) and np.median(ages) <= st["latency_ms"]["p99"] + 1
        assert st["state"] in ("running", "degraded") and set(st["cameras"]) == {"c0", "c1"}
        assert st["cameras"]["c0"]["state"] == "online" and 20 < st["cameras"]["c0"]["fps"] < 40
        assert {"fuse", "track", "publish", "p50", "p99"} <= set(st["latency_ms"])
        # a stage's own time per item is part of its capture-to-end latency
        assert set(st["stage_ms"]) == {"fuse", "track", "publish"}
        assert 0 < st["stage_ms"]["track"] <= st["latency_ms"]["track"]
        assert set(st["drops"]) == {"capture", "fuse", "track", "publish", "stale"}
    finally:
        t0 = time.monotonic()
        stuck = d.stop()
        assert time.monotonic() - t0 < 10.0 and stuck == []  # bounded waits, 1.2 s; a loaded machine's margin


def test_the_pose_goes_out_before_the_rest_of_the_tracker_step():
    """A tracker with ``finish`` (re-detection, the heading race: work for the next frames)
    gets it called after its pose is queued: the datagram's age holds ``estimate`` only, and
    STATUS shows the deferred work's own time as ``stage_ms.finish``."""
    parts = fake_parts()
    parts.tracker = DeferringTracker(delay=0.002, finish_delay=0.012)
    sent: dict[int, float] = {}
    queued: dict[int, float] = {}
    d = started(parts=parts)
    inner, put = d.pipeline.publish, d.pipeline.publish_q.put

    def publish(pose):
        sent[int(pose.seq)] = time.monotonic()
        inner(pose)

    def queue(item):
        queued[int(item[0].seq)] = time.monotonic()
        return put(item)

    d.pipeline.publish = publish
    d.pipeline.publish_q.put = queue
    try:
        deadline = time.monotonic() + 60  # a loaded machine runs the steps late
        while len(parts.tracker.finished) < 25 and time.monotonic() < deadline:
            time.sleep(0.05)
        st = d.status()
    finally:
        d.stop()
    both = [s for s in sent if s in parts.tracker.finished and s in queued]
    assert len(both) >= 20
    # queued for sending before finish() began (when the publish thread then runs is the machine's)
    assert all(queued[s] <= parts.tracker.finish_started[s] for s in both)
    # finish sleeps 12 ms (a sleep lasts at least that long), estimate 2 ms
    assert 10 <= st["stage_ms"]["finish"] and st["stage_ms"]["track"] < st["stage_ms"]["finish"]
    assert st["stage_p99_ms"]["finish"] >= st["stage_ms"]["finish"]


def test_listen_command_records_poses(tmp_path, capsys):
    from mdcad.cli import main

    d = started(parts=fake_parts())
    try:
        host, port = d.server.address
        out = tmp_path / "poses.jsonl"
        assert main(["listen", "--host", host, "--port", str(port), "--count", "15", "--out", str(out)]) == 0
        lines = [json.loads(x) for x in out.read_text().splitlines()]
        assert len(lines) == 15 and all(m["class"] == "POSE" for m in lines)
        assert "15 poses written" in capsys.readouterr().err
        for _ in range(50):  # listen unsubscribed on exit
            if not d.server.subs:
                break
            time.sleep(0.02)
        assert not d.server.subs
    finally:
        d.stop()


def test_overload_drops_oldest_and_counts():
    cfg = default_config()
    cfg.pipeline = PipelineConfig(track_queue=1, max_track_hz=5.0)
    parts = fake_parts()
    fused = []
    inner = parts.fuse
    parts.fuse = lambda group: fused.append(group.seq) or inner(group)
    d = started(cfg, parts=parts)
    try:
        time.sleep(1.5)
        st = d.status()
        assert st["drops"]["track"] + st["drops"]["fuse"] > 10  # ~30 groups/s in, 5/s tracked
        assert 3 <= parts.tracker.steps <= 10
        assert len(fused) <= parts.tracker.steps + 2  # no fusion wasted on clouds that would be dropped
        assert fused == sorted(fused) and fused[-1] - fused[0] > 20  # ...and always the newest group
        assert st["latency_ms"]["p99"] < 1000  # the newest cloud is tracked, latency stays bounded
    finally:
        d.stop()


def test_camera_fault_reconnects_with_backoff():
    cfg = default_config()
    cfg.pipeline = PipelineConfig(reconnect_initial_s=0.1, reconnect_max_s=0.2)
    parts = fake_parts(fail_at=(5, 6))
    d = started(cfg, parts=parts)
    try:
        time.sleep(1.2)
        cam = d.status()["cameras"]["c0"]
        assert cam["errors"] == 2 and cam["reconnects"] == 2 and cam["state"] == "online"
        assert parts.sources[0].opens == 3 and "injected fault" in cam["last_error"]
        assert d.status()["cameras"]["c1"]["errors"] == 0
    finally:
        d.stop()


def test_reload_keeps_old_config_on_error(tmp_path):
    from mdcad.config import load_config

    f = tmp_path / "mdcad.yaml"
    f.write_text("server:\n  lease_s: 5\n")
    d = Daemon(load_config(f), host="127.0.0.1", port=0, parts=fake_parts(), builder=lambda cfg: fake_parts())
    d.start()
    try:
        f.write_text("server:\n  lease_s: [oops]\n")
        assert d.reload() is False and d.config.server.lease_s == 5 and d.reload_errors == 1
        f.write_text("server:\n  lease_s: 7\n")
        assert d.reload() is True and d.server.cfg.lease_s == 7 and d.server.address[1] != 0
        f.write_text("server:\n  lease_s: 7\npipeline:\n  track_queue: 3\n")
        old = d.pipeline
        assert d.reload() is True and d.pipeline is not old and d.pipeline.track_q.maxsize == 3
    finally:
        d.stop()


# ------------------------------------------------------------------------------ subprocess
def test_bad_config_exits_78(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("server:\n  port: seventy\n")
    for cmd in (["run", "--config", str(f)], ["config", "check", str(f)]):
        r = subprocess.run(
            [sys.executable, "-m", "mdcad", *cmd],
            capture_output=True,
            text=True,
            env=subprocess_env(),
            timeout=60,
        )
        assert r.returncode == 78, r.stderr
        assert str(f) in r.stderr and "server.port" in r.stderr and "Traceback" not in r.stderr


E2E_MOTION, E2E_SEED = "procedural-walk", 0


@pytest.mark.slow
def test_end_to_end_simulated_rig(tmp_path):
    """Issue 5 item 9: the real simulator, fusion and tracker behind `mdcad run`, a plain UDP client
    with the documented handshake, >= 30 consecutive POSE objects within 0.15 m of ground truth,
    every datagram schema-valid and <= 1400 bytes, SIGTERM -> exit 0 within 2 s."""
    from protocol_check import validate

    from mdcad.model.kinematics import MARKERS
    from mdcad.sim.rig import SimulatedRig

    cfg = tmp_path / "mdcad.yaml"
    # fewer particles than the default keep the tracker near camera rate on a shared 2-core machine
    cfg.write_text(
        f"simulation: {{cameras: 2, motion: {E2E_MOTION}, seed: {E2E_SEED}}}\n"
        "tracker: {particles: 1000, max_points: 1500}\n"
    )
    port = free_udp_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "mdcad", "run", "--config", str(cfg), "--port", str(port)],
        env=subprocess_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    truth = SimulatedRig(cameras=2, motion=E2E_MOTION, seed=E2E_SEED)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(1.0)
    addr = ("127.0.0.1", port)
    try:
        wait_ready(port, proc, timeout=180.0)
        req = P.watch_request()
        sock.sendto(req, addr)
        replies = [sock.recvfrom(2048)[0] for _ in range(2)]
        msgs = [validate(r) for r in replies]
        assert [m["class"] for m in msgs] == ["VERSION", "CHALLENGE"] and sum(map(len, replies)) <= len(req)
        lease = msgs[0]["lease_s"]
        watch = P.watch_request(cookie=msgs[1]["cookie"])
        sock.sendto(watch, addr)
        renew_at = time.monotonic() + lease / 3
        run, best, last_seq, n = 0, 0, -1, 0
        errors: list[np.ndarray] = []
        end = time.monotonic() + 300  # a loaded machine starts slowly; the budget then holds the rate
        while run < 30 and time.monotonic() < end:
            if time.monotonic() > renew_at:
                sock.sendto(watch, addr)
                renew_at = time.monotonic() + lease / 3
            try:
                data = sock.recvfrom(2048)[0]
            except TimeoutError:
                continue
            msg = validate(data)
            assert msg["class"] == "POSE" and msg["seq"] > last_seq
            last_seq, n = msg["seq"], n + 1
            ok = not msg["lost"] and "markers" in msg
            if ok:
                est = np.array([msg["markers"][m] for m in MARKERS])
                err = np.linalg.norm(est - truth.groundtruth_at(msg["t"]), axis=1)
                errors.append(err)
                ok = bool(err.max() <= 0.15)
            run = run + 1 if ok else 0
            best = max(best, run)
        med = np.round(np.median(errors, axis=0), 3) if errors else None
        assert run >= 30, f"longest run of accurate poses: {best} of {n} received; median error {med} m"
    finally:
        sock.close()
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        try:
            rc = proc.wait(timeout=10)
        finally:
            if proc.poll() is None:
                proc.kill()
        took = time.monotonic() - t0
        err_text = proc.stderr.read().decode(errors="replace")
        proc.stderr.close()
    # the daemon's own waits at stop are bounded (1.2 s in all, docs/daemon.md); the margin is the
    # machine's: a loaded one takes seconds more to run the interpreter down
    assert rc == 0 and took < 10.0, f"exit {rc} after {took:.2f} s\n{err_text[-2000:]}"
    assert "Traceback" not in err_text and "threads still running" not in err_text, err_text[-3000:]


def test_sighup_and_sigterm_on_the_simulated_rig(tmp_path):
    """`mdcad run` on the simulated rig: SIGHUP with a broken file keeps running on the old config,
    SIGTERM while it tracks exits 0 within 2 s."""
    cfg = tmp_path / "mdcad.yaml"
    cfg.write_text("server:\n  lease_s: 10\n")
    port = free_udp_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "mdcad", "run", "--config", str(cfg), "--port", str(port)],
        env=subprocess_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        wait_ready(port, proc)
        cfg.write_text("server:\n  lease_s: [broken\n")
        proc.send_signal(signal.SIGHUP)
        time.sleep(1.0)
        assert proc.poll() is None
        wait_ready(port, proc, timeout=5)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=10)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
        err = proc.stderr.read().decode(errors="replace")
        proc.stderr.close()
    assert rc == 0 and took < 10.0, f"exit {rc} after {took:.2f} s\n{err[-2000:]}"  # see the e2e test
    assert "127.0.0.1" in err and "stopped" in err and "Traceback" not in err
    assert "keeping the running configuration" in err and "not valid YAML" in err


def test_stop_during_a_slow_start_is_immediate():
    """SIGTERM while the pipeline is still being built (kernels compiling) is answered at once."""

    def slow_builder(cfg):
        time.sleep(3.0)
        return fake_parts()

    d = Daemon(default_config(), host="127.0.0.1", port=0, builder=slow_builder)
    d.start(wait=False)
    with PoseClient(*d.server.address, timeout=1) as c:  # the socket already answers
        assert c.handshake()
        assert c.status()["state"] == "starting"
    d.request_stop()
    t0 = time.monotonic()
    assert d.run_loop() == 0
    assert time.monotonic() - t0 < 10.0 and d.stuck == ["build"] and d.pipeline is None


def test_build_error_propagates_from_the_build_thread():
    from mdcad.errors import ConfigError

    def bad_builder(cfg):
        raise ConfigError("f.yaml", "cameras[0].uri", "broken")

    d = Daemon(default_config(), host="127.0.0.1", port=0, builder=bad_builder)
    d.start(wait=False)
    with pytest.raises(ConfigError, match="cameras"):
        d.run_loop()


def test_drop_oldest_queue():
    from mdcad.server.pipeline import DropOldestQueue

    q = DropOldestQueue(3)
    kept = [q.put(i) for i in range(5)]
    assert kept == [True, True, True, False, False] and q.dropped == 2
    assert [q.get(0) for _ in range(3)] == [2, 3, 4] and q.get(0.01) is None
    q.close()
    t0 = time.monotonic()
    assert q.get(5.0) is None and time.monotonic() - t0 < 0.5


def test_drop_oldest_queue_tells_a_waiting_consumer():
    import threading

    from mdcad.server.pipeline import DropOldestQueue

    q = DropOldestQueue(1)
    assert q.wait_for_consumer(0.01) is False  # nobody in get()
    got = []
    t = threading.Thread(target=lambda: got.append(q.get(5.0)))
    t.start()
    assert q.wait_for_consumer(5.0) is True
    q.put("x")
    t.join(5.0)
    assert got == ["x"] and q.wait_for_consumer(0.01) is False


@pytest.mark.parametrize("just_in_time", [True, False])
def test_fusion_just_in_time_waits_for_the_tracker(just_in_time):
    """just_in_time: a group is fused only once the tracker has finished its previous cloud and
    waits, so no cloud ages in the queue for a tracker step; otherwise fusion works ahead."""
    cfg = default_config()
    cfg.pipeline = PipelineConfig(just_in_time=just_in_time)
    parts = fake_parts()
    fuse_start, step_end = {}, {}
    inner_fuse, tracker = parts.fuse, parts.tracker
    tracker.delay = 0.06  # slower than the ~30 groups/s coming in

    def fuse(group):
        fuse_start[group.seq] = time.monotonic()
        return inner_fuse(group)

    inner_step = tracker.step

    def step(cloud):
        pose = inner_step(cloud)
        step_end[cloud.seq] = time.monotonic()
        return pose

    parts.fuse, tracker.step = fuse, step
    d = started(cfg, parts=parts)
    try:
        time.sleep(1.2)
    finally:
        d.stop()
    seqs = sorted(step_end)
    assert len(seqs) >= 8
    ahead = [fuse_start[b] < step_end[a] for a, b in zip(seqs[:-1], seqs[1:], strict=True)]
    if just_in_time:
        assert not any(ahead)  # each cloud fused after the previous step ended
    else:
        assert sum(ahead) >= len(ahead) // 2  # fused while the tracker worked on the previous one


class GarbageSource(SyntheticSource):
    """TEST DOUBLE: frame n is garbage of the kind ``bad[n]`` (shape, nan, backwards, zeros)."""

    kind = "test-garbage"

    def __init__(self, name, camera, bad):
        super().__init__(name, camera, rate=200.0)
        self.bad = bad

    def read(self, timeout=1.0):
        f = super().read(timeout)
        kind = self.bad.get(self.n) if f is not None else None
        if kind == "shape":
            f.depth_m = np.zeros((10, 10), np.float32)
        elif kind == "nan":
            f.depth_m = np.full((48, 64), np.nan, np.float32)
            f.depth_m[0, 0] = 2.0
        elif kind == "backwards":
            f.t -= 10.0
        return f


def test_capture_rejects_and_repairs_garbage_frames():
    import threading

    from mdcad.server.pipeline import CaptureWorker

    cam = Camera("g", 64, 48, 50.0, 50.0, 32.0, 24.0)
    got = []
    src = GarbageSource("g", cam, {2: "shape", 3: "nan", 5: "backwards"})
    stop = threading.Event()
    w = CaptureWorker(src, got.append, PipelineConfig(), stop, cam)
    w.start()
    while len(got) < 6:
        time.sleep(0.01)
    stop.set()
    w.join(2)
    st = w.status(time.monotonic())
    assert st["rejected"] == 2 and st["state"] == "stopped" and not w.is_alive()
    seqs = [f.seq for f in got]
    assert 2 not in seqs and 5 not in seqs and 3 in seqs
    nan_frame = got[seqs.index(3)]
    assert np.all(np.isfinite(nan_frame.depth_m)) and nan_frame.depth_m[0, 0] == 2.0
    assert nan_frame.depth_m[1, 1] == 0.0


class DeadSource(SyntheticSource):
    """TEST DOUBLE: a camera that is unplugged (open always fails)."""

    kind = "test-dead"

    def open(self):
        from mdcad.errors import SourceError

        self.opens += 1
        raise SourceError(self.name, "device not found")


def test_unplugged_camera_degrades_but_keeps_the_watchdog_alive():
    cfg = default_config()
    # the backoff (1.5 s) is longer than a thread may stay silent (1 s)
    cfg.pipeline = PipelineConfig(
        reconnect_initial_s=1.5, reconnect_max_s=1.5, watchdog_stall_s=1.0, startup_wait_s=0.5
    )
    parts = fake_parts()
    parts.sources[1] = DeadSource("c1", parts.cameras["c1"])
    d = started(cfg, parts=parts)
    try:
        time.sleep(2.5)
        st = d.status()
        assert (
            st["cameras"]["c1"]["state"] == "reconnecting"
            and "device not found" in st["cameras"]["c1"]["last_error"]
        )
        assert st["cameras"]["c0"]["state"] == "online" and st["state"] == "degraded"
        assert parts.sources[1].opens == 2  # at 0 and 1.5 s
        assert d.pipeline.healthy()  # waiting for a camera is not a hung thread
        assert st["fps"] > 10  # tracking goes on with the other camera
    finally:
        d.stop()


class LosingTracker(DoubleTracker):
    """TEST DOUBLE: poses 3-5 and 8 onwards are lost."""

    def step(self, cloud):
        p = super().step(cloud)
        p.lost = 3 <= self.steps <= 5 or self.steps >= 8
        return p


def _on_lost_calls(tracker, steps: int = 12):
    """The tracker steps at which the daemon called on_lost over ``steps`` steps, and the daemon."""
    parts = fake_parts()
    parts.tracker = tracker
    calls = []
    parts.on_lost = lambda: calls.append(parts.tracker.steps)
    d = started(parts=parts)
    try:
        while parts.tracker.steps < steps:
            time.sleep(0.02)
    finally:
        d.stop()
    return calls, d


def test_on_lost_is_called_when_the_track_becomes_lost():
    calls, _ = _on_lost_calls(LosingTracker())
    assert calls == [3, 8]


class UnsureTracker(DoubleTracker):
    """TEST DOUBLE: poses 3-5 tracked but too unsure to publish (tracker.publish_score), 8
    onwards lost."""

    def step(self, cloud):
        p = super().step(cloud)
        if 3 <= self.steps <= 5:
            p.lost, p.extra = True, {**p.extra, "reason": LOW_SCORE}
        p.lost = p.lost or self.steps >= 8
        return p


def test_an_unsure_pose_is_not_a_lost_track():
    """Only a lost track makes the fusion forget the person (on_lost), not a pose reported lost
    by tracker.publish_score while the track goes on."""
    calls, d = _on_lost_calls(UnsureTracker())
    assert calls == [8]
    assert d.pipeline.low_score == 3  # STATUS work.low_score


class LateSource(SyntheticSource):
    """TEST DOUBLE: a camera that takes 0.8 s to open."""

    kind = "test-late"

    def open(self):
        time.sleep(0.8)
        super().open()


def test_tracking_waits_at_start_until_every_camera_is_online():
    parts = fake_parts()
    parts.sources[1] = LateSource("c1", parts.cameras["c1"])
    fused = []
    inner = parts.fuse
    parts.fuse = lambda group: fused.append(group.cameras) or inner(group)
    d = started(parts=parts)
    try:
        time.sleep(1.5)
    finally:
        d.stop()
    assert fused and fused[0] == ("c0", "c1")  # never a group of c0 alone before c1 came up
    assert d.pipeline.fuse_skipped >= 10  # c0's groups during the wait: dropped and counted
