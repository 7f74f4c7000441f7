"""OpenCL device choice: spec, MDCAD_CL_DEVICE, PYOPENCL_CTX, preference, no-platform errors, self-test."""

from __future__ import annotations

import os
import sys

import pytest

from mdcad.errors import CLError
from mdcad.likelihood import device as devmod
from mdcad.likelihood.checking import self_test
from mdcad.likelihood.device import choose_device, list_platforms

pytestmark = pytest.mark.opencl


@pytest.fixture
def clean_env(monkeypatch):
    monkeypatch.delenv("MDCAD_CL_DEVICE", raising=False)
    monkeypatch.delenv("PYOPENCL_CTX", raising=False)
    return monkeypatch


@pytest.fixture(scope="module")
def cl():
    try:
        import pyopencl as cl

        devmod.get_platforms()
    except (ImportError, CLError) as exc:
        if os.environ.get("CI"):
            raise
        pytest.skip(f"no OpenCL platform: {exc}")
    return cl


def _needs_cpu_device(cl) -> None:
    """Skip (one line) on a machine whose OpenCL platforms have no CPU device (a GPU-only box)."""
    if not any(d.type & cl.device_type.CPU for p in cl.get_platforms() for d in p.get_devices()):
        pytest.skip("no CPU OpenCL device on this machine (the test picks one by type)")


def _working_cpu_spec(cl) -> str:
    """``P:D`` of a CPU device that builds kernels."""
    for i, p in enumerate(devmod.get_platforms()):
        for j, d in enumerate(p.get_devices()):
            if d.type & cl.device_type.CPU and devmod.probe(d) is None:
                return f"{i}:{j}"
    pytest.skip("no working CPU device")


def test_env_var_picks_device_type(cl, clean_env):
    _needs_cpu_device(cl)
    clean_env.setenv("MDCAD_CL_DEVICE", "cpu")
    choice = choose_device()
    assert choice.device.type & cl.device_type.CPU
    assert choice.reason == "MDCAD_CL_DEVICE=cpu"
    assert "MDCAD_CL_DEVICE=cpu" in str(choice)


def test_env_var_indices_and_name_substring(cl, clean_env):
    spec = _working_cpu_spec(cl)
    pi, di = map(int, spec.split(":"))
    want = devmod.get_platforms()[pi].get_devices()[di]
    clean_env.setenv("MDCAD_CL_DEVICE", spec)
    assert choose_device().device.int_ptr == want.int_ptr
    clean_env.setenv("MDCAD_CL_DEVICE", want.name.strip()[-6:].upper())  # case-insensitive substring
    assert want.name.strip()[-6:].lower() in choose_device().device.name.lower()
    clean_env.setenv("MDCAD_CL_DEVICE", "pocl")
    assert "portable computing language" in choose_device().device.platform.name.lower()


def test_spec_argument_wins_over_env(cl, clean_env):
    _needs_cpu_device(cl)
    clean_env.setenv("MDCAD_CL_DEVICE", "no-such-device-xyz")
    choice = choose_device("cpu", source="config likelihood.device")
    assert choice.reason == "config likelihood.device=cpu"
    with pytest.raises(CLError, match="no-such-device-xyz"):
        choose_device("auto")  # "auto" is no choice: the env var applies


def test_pyopencl_ctx_is_honoured(cl, clean_env):
    spec = _working_cpu_spec(cl)
    clean_env.setenv("PYOPENCL_CTX", spec)
    choice = choose_device()
    assert choice.reason == f"PYOPENCL_CTX={spec}"
    clean_env.setenv("MDCAD_CL_DEVICE", "cpu")  # ours comes first
    assert choose_device().reason == "MDCAD_CL_DEVICE=cpu"


def test_no_choice_prefers_gpu_then_cpu_and_says_so(cl, clean_env):
    choice = choose_device()
    has_gpu = any(
        d.type & cl.device_type.GPU and devmod.probe(d) is None
        for p in cl.get_platforms()
        for d in p.get_devices()
    )
    if has_gpu:
        assert choice.device.type & cl.device_type.GPU and "preferred GPU" in choice.reason
    else:
        assert choice.device.type & cl.device_type.CPU
        assert choice.reason.startswith("no choice: no working GPU, using the CPU")


def test_no_choice_skips_a_broken_device_loudly(cl, clean_env, caplog):
    _needs_cpu_device(cl)
    first = next(d for p in cl.get_platforms() for d in p.get_devices() if d.type & cl.device_type.CPU)
    real = devmod.probe
    clean_env.setattr(
        devmod, "probe", lambda d: "unknown target CPU 'generic'" if d.int_ptr == first.int_ptr else real(d)
    )
    others = [
        d
        for p in cl.get_platforms()
        for d in p.get_devices()
        if d.type & cl.device_type.CPU and d.int_ptr != first.int_ptr and real(d) is None
    ]
    if not others:
        with pytest.raises(CLError, match="no OpenCL device works: .*unknown target CPU 'generic'"):
            choose_device()
        return
    choice = choose_device()
    assert choice.device.int_ptr != first.int_ptr
    assert "skipped" in choice.reason and "unknown target CPU 'generic'" in choice.reason
    assert any("does not work, skipping it" in r.getMessage() for r in caplog.records)


@pytest.mark.parametrize(
    "spec, pattern",
    [
        ("no-such-device-xyz", r"'no-such-device-xyz' matches no device .*devices found: 0:0 [^\n]*$"),
        ("99", r"no platform 99 \(there are \d+\)"),
        ("0:99", r"platform 0 has no device 99"),
        ("accelerator", None),
    ],
)
def test_bad_spec_gives_clear_error(cl, clean_env, spec, pattern):
    if spec == "accelerator":
        if any(d.type & cl.device_type.ACCELERATOR for p in cl.get_platforms() for d in p.get_devices()):
            pytest.skip("this machine has an accelerator device")
        pattern = "no ACCELERATOR device; devices found: 0:0 "
    with pytest.raises(CLError, match=pattern) as err:
        choose_device(spec, source="tracker.device")
    assert str(err.value).startswith("tracker.device: OpenCL device") and "\n" not in str(err.value)
    clean_env.setenv("MDCAD_CL_DEVICE", spec)
    with pytest.raises(CLError, match=pattern) as err:
        choose_device()
    assert str(err.value).startswith("MDCAD_CL_DEVICE: OpenCL device") and "\n" not in str(err.value)


def test_no_platform_error_names_the_fixes(cl, clean_env):
    def no_platform():
        raise cl.LogicError("clGetPlatformIDs failed: PLATFORM_NOT_FOUND_KHR")

    clean_env.setattr(cl, "get_platforms", no_platform)
    for call in (choose_device, list_platforms, lambda: choose_device("cpu")):
        with pytest.raises(CLError) as info:
            call()
        msg = str(info.value)
        assert "PLATFORM_NOT_FOUND_KHR" in msg
        assert "pip install pyopencl pocl-binary-distribution" in msg and "mdcad[pocl]" in msg
        assert "pocl-opencl-icd" in msg and "GPU vendor" in msg
    from mdcad.likelihood.opencl import OpenCLLikelihood
    from mdcad.model.shape import ShapeModel
    from mdcad.model.subject import BodyDimensions

    with pytest.raises(CLError, match="no OpenCL platform found"):
        OpenCLLikelihood(ShapeModel.from_dimensions(BodyDimensions.standard()))


def test_empty_platform_list_is_no_platform(cl, clean_env):
    clean_env.setattr(cl, "get_platforms", lambda: [])
    with pytest.raises(CLError, match="no OpenCL platform found; install"):
        choose_device()


def test_pyopencl_missing(clean_env):
    clean_env.setitem(sys.modules, "pyopencl", None)  # import pyopencl -> ImportError
    with pytest.raises(
        CLError, match="pyopencl cannot be imported.*pip install pyopencl pocl-binary-distribution"
    ):
        choose_device()


def test_list_platforms_describes_every_device(cl):
    plats = list_platforms()
    assert len(plats) == len(cl.get_platforms())
    for i, p in enumerate(plats):
        assert p["index"] == i and p["name"] and p["version"]
        for j, d in enumerate(p["devices"]):
            assert d["spec"] == f"{i}:{j}" and d["compute_units"] >= 1 and d["type"]


def test_self_test_passes_on_the_chosen_device(cl, clean_env):
    ok, err, msg = self_test(m=48, s=300)
    assert ok, msg
    assert 0.0 < err < 0.01 and "matches the NumPy reference" in msg
    assert msg.endswith(("zero-copy buffers", "copied buffers"))  # which path the self-test checked


def test_self_test_reports_a_device_that_cannot_build(cl, clean_env):
    broken = [
        f"{i}:{j}"
        for i, p in enumerate(cl.get_platforms())
        for j, d in enumerate(p.get_devices())
        if devmod.probe(d)
    ]
    if not broken:
        pytest.skip("every device here builds kernels")
    ok, err, msg = self_test(broken[0], m=8, s=50)
    assert not ok and err == float("inf") and "building OpenCL program" in msg


def test_the_likelihood_backend_is_explicit(cl, clean_env):
    """A spec that matches nothing is an error, never a silent NumPy fallback; NumPy only by name."""
    from mdcad.errors import ConfigError
    from mdcad.likelihood import backend
    from mdcad.likelihood.reference import NumpyLikelihood
    from mdcad.model.shape import ShapeModel
    from mdcad.model.subject import BodyDimensions
    from mdcad.tracker.config import TrackerConfig
    from mdcad.tracker.tracker import make_likelihood

    shape = ShapeModel.from_dimensions(BodyDimensions.standard())
    clean_env.setenv("MDCAD_CL_DEVICE", "no-such-device")
    with pytest.raises(CLError, match="^MDCAD_CL_DEVICE: OpenCL device 'no-such-device' matches no device"):
        make_likelihood(TrackerConfig(), shape)
    with pytest.raises(ConfigError) as err:
        backend.check_config("", "m.yaml")
    assert str(err.value).startswith("MDCAD_CL_DEVICE: OpenCL device 'no-such-device'")
    assert "devices found: 0:0 " in str(err.value) and "\n" not in str(err.value)
    # the config's choice wins over the environment, and is named by its key
    assert backend.check("cpu")["backend"] == "opencl"
    with pytest.raises(ConfigError, match=r"^m\.yaml: tracker\.device: OpenCL device 'nope' matches no"):
        backend.check_config("nope", "m.yaml")
    clean_env.setenv("MDCAD_CL_DEVICE", "numpy")
    assert isinstance(make_likelihood(TrackerConfig(), shape), NumpyLikelihood)
    assert backend.check("")["backend"] == "numpy"
    clean_env.delenv("MDCAD_CL_DEVICE")
    assert isinstance(make_likelihood(TrackerConfig(device="numpy"), shape), NumpyLikelihood)
    lik = make_likelihood(TrackerConfig(), shape)
    assert backend.describe(lik) == {"backend": "opencl", "device": backend.device_label(lik.device)}
    assert backend.check("")["device"] == backend.device_label(lik.device)


def test_no_opencl_at_all_is_an_error_not_numpy(monkeypatch, clean_env):
    from mdcad.likelihood import device as D
    from mdcad.model.shape import ShapeModel
    from mdcad.model.subject import BodyDimensions
    from mdcad.tracker.config import TrackerConfig
    from mdcad.tracker.tracker import make_likelihood

    def none():
        raise CLError(f"no OpenCL platform found; {D.NO_PLATFORM_HELP}")

    monkeypatch.setattr(D, "get_platforms", none)
    shape = ShapeModel.from_dimensions(BodyDimensions.standard())
    with pytest.raises(CLError, match="no OpenCL platform found"):
        make_likelihood(TrackerConfig(), shape)
    from mdcad.errors import ConfigError
    from mdcad.likelihood.backend import check_config

    with pytest.raises(ConfigError, match=r"tracker\.device: no OpenCL platform .*'numpy' selects the NumPy"):
        check_config("", None)
