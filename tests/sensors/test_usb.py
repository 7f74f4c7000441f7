"""Known-camera table, udev rule and pyusb discovery (this machine, and injected fake buses)."""

from __future__ import annotations

import errno
import re
from pathlib import Path

import pytest
import usb.core

from mdcad.sensors import usb as mdusb
from mdcad.sensors.devices import KNOWN_DEVICES, UDEV_RULE, depth_cameras, lookup

ROOT = Path(__file__).resolve().parents[2]

# the IDs of ../shared/notes/openni2.md
NOTES_IDS = {
    "045e:02ae", "045e:02b0", "045e:02ad", "045e:02bf", "045e:02be", "045e:02c2", "045e:02d8", "045e:02c4",
    "045e:097c", "045e:097d", "045e:097e", "1d27:0500", "1d27:0600", "1d27:0601", "1d27:0609",
    "2bc5:0401", "2bc5:0402", "2bc5:0403", "2bc5:0404",
}  # fmt: skip


def test_table_holds_every_known_id_once():
    ids = [d.usb_id for d in KNOWN_DEVICES]
    assert len(ids) == len(set(ids)) and set(ids) == NOTES_IDS
    k = lookup(0x045E, 0x02AE)
    assert k.model.startswith("Kinect v1") and k.driver_file == "libFreenectDriver.so.0" and not k.has_serial
    assert k.depth_size == (640, 480) and k.depth_unit_m == 0.001 and k.supported
    x = lookup(0x1D27, 0x0601)
    assert x.driver_file == "libPS1080.so.0" and x.has_serial and x.supported
    assert not lookup(0x045E, 0x02D8).supported and not lookup(0x045E, 0x02B0).streams_depth
    assert lookup(0x1234, 0x5678) is None
    assert {d.usb_id for d in depth_cameras()} >= {"045e:02ae", "045e:02bf", "1d27:0601"}


def test_udev_rule_covers_every_id():
    text = (ROOT / UDEV_RULE).read_text()
    rules = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    pat = re.compile(
        r'^SUBSYSTEM=="usb", ATTR\{idVendor\}=="([0-9a-f]{4})", ATTR\{idProduct\}=="([0-9a-f]{4})", '
        r'MODE="0660", GROUP="plugdev", TAG\+="uaccess"$'
    )
    ids = set()
    for ln in rules:
        m = pat.match(ln)
        assert m, f"not a well-formed rule line (udev has no trailing comments): {ln!r}"
        ids.add(f"{m.group(1)}:{m.group(2)}")
    assert ids == NOTES_IDS


def test_this_machine_gets_lines_not_tracebacks():
    res = mdusb.scan()
    assert all(isinstance(p, str) and "\n" not in p for p in res.problems)
    assert mdusb.discover() == res.cameras and mdusb.usb_problems() == res.problems
    if not mdusb.USB_DEVFS.exists():  # a container or VM without USB
        assert res.cameras == [] and not res.available
        assert len(res.problems) == 1 and res.problems[0].startswith("USB: no ")
    elif not res.cameras:
        assert res.problems[-1] == "USB: no known depth camera is plugged in"


class FakeDev:
    def __init__(self, vid, pid, bus=1, address=4, ports=(2, 3), serial="A00364A07944047A", deny=False):
        self.idVendor, self.idProduct, self.bus, self.address, self.port_numbers = (
            vid,
            pid,
            bus,
            address,
            ports,
        )
        self._serial, self._deny = serial, deny

    @property
    def serial_number(self):
        if self._deny:
            raise usb.core.USBError("Access denied (insufficient permissions)", errno.EACCES, errno.EACCES)
        return self._serial


def test_no_backend_is_one_clear_line():
    def find():
        raise usb.core.NoBackendError("No backend available")

    res = mdusb.scan(find)
    assert not res.available and res.cameras == []
    assert res.problems == ["USB: no libusb backend available (install libusb-1.0-0); cannot list cameras"]
    assert mdusb.discover(find) == [] and mdusb.usb_problems(find) == res.problems


def test_permission_problem_names_the_udev_rule(tmp_path):
    devs = [FakeDev(0x045E, 0x02AE, deny=True), FakeDev(0x045E, 0x02B0), FakeDev(0x8086, 0x0001)]
    res = mdusb.scan(lambda: devs, driver_dirs=[tmp_path])
    assert [c.usb_id for c in res.cameras] == ["045e:02ae", "045e:02b0"]  # unknown devices are left out
    cam = res.cameras[0]
    assert cam.accessible is False and cam.port == "1-2.3" and cam.bus == 1 and cam.address == 4
    perm = [p for p in res.problems if "permission denied" in p]
    assert len(perm) == 1 and UDEV_RULE in perm[0] and "Kinect v1" in perm[0] and "port 1-2.3" in perm[0]
    assert cam.as_dict()["accessible"] is False and UDEV_RULE in cam.as_dict()["problem"]


def test_accessible_cameras_missing_drivers_and_unsupported_models(tmp_path):
    (tmp_path / "libPS1080.so.0").write_bytes(b"")
    devs = [
        FakeDev(0x1D27, 0x0601, bus=3, address=9, ports=(1,), serial="1208250015"),
        FakeDev(0x045E, 0x02AE, bus=2, address=5, ports=(4,)),
        FakeDev(0x045E, 0x02BF, bus=2, address=6, ports=(5,)),
        FakeDev(0x045E, 0x02D8, bus=4, address=2, ports=(1, 1)),
    ]
    res = mdusb.scan(lambda: devs, driver_dirs=[tmp_path])
    xtion = res.cameras[0]
    assert xtion.accessible is True and xtion.serial == "1208250015" and xtion.port == "3-1"
    assert xtion.as_dict() == {
        "model": "Asus Xtion PRO / PRO LIVE", "function": "camera", "usb_id": "1d27:0601", "bus": 3,
        "address": 9, "port": "3-1", "driver": xtion.device.driver, "supported": True,
        "serial": "1208250015", "accessible": True,
    }  # fmt: skip
    missing = [p for p in res.problems if p.startswith("libFreenectDriver.so.0")]
    assert len(missing) == 1 and "BUILD_OPENNI2_DRIVER" in missing[0]  # said once for both Kinects
    assert any("Kinect v2" in p and "not usable by mdcad" in p for p in res.problems)
    assert not any("libPS1080" in p for p in res.problems)


def test_empty_bus_says_no_camera():
    res = mdusb.scan(lambda: [], driver_dirs=[])
    assert res.cameras == [] and res.problems == ["USB: no known depth camera is plugged in"]


@pytest.mark.parametrize("exc", [usb.core.USBError("Access denied (insufficient permissions)", 13, 13)])
def test_enumeration_permission_error(exc):
    def find():
        raise exc

    res = mdusb.scan(find)
    assert not res.available and len(res.problems) == 1 and UDEV_RULE in res.problems[0]
