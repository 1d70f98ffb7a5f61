"""cltex.runtime: device choice, the program and kernel caches, include expansion and
build errors."""

import gc
import warnings

import numpy as np
import pytest

import cltex.runtime as rtmod
from cltex.errors import DeviceError, KernelBuildError
from cltex.runtime import DeviceInfo, Runtime, list_devices, load_source


@pytest.fixture
def clean_env(monkeypatch):
    """No device variables: each test sets the one it means."""
    monkeypatch.delenv("CLTEX_DEVICE", raising=False)
    monkeypatch.delenv("PYOPENCL_CTX", raising=False)
    return monkeypatch


def same_device(a, b) -> bool:
    return a.int_ptr == b.int_ptr


# Devices ---------------------------------------------------------------------------------

def test_list_devices():
    infos = list_devices()
    assert infos, "no OpenCL device listed"
    for info in infos:
        assert isinstance(info, DeviceInfo)
        assert info.kind in ("gpu", "cpu", "accelerator", "other"), info.kind
        assert str(info).startswith(f"{info.platform_index}:{info.device_index}  ")
        assert info.compute_units >= 1


def test_default_runtime_device_is_listed(runtime):
    names = [d.name for d in list_devices()]
    assert runtime.device.name.strip() in names
    assert runtime.fp64 == ("cl_khr_fp64" in runtime.device.extensions)


def test_default_is_first_cpu_device(clean_env):
    infos = list_devices()
    cpus = [d for d in infos if d.kind == "cpu"]
    want = cpus[0] if cpus else infos[0]
    assert Runtime().device.name.strip() == want.name


def test_cltex_device_name_substring(clean_env):
    info = list_devices()[-1]
    clean_env.setenv("CLTEX_DEVICE", info.name[:12].upper())  # case-insensitive substring
    assert Runtime().device.name.strip() == info.name


def test_cltex_device_platform_device_index(clean_env):
    import pyopencl as cl

    info = list_devices()[0]
    clean_env.setenv("CLTEX_DEVICE", f"{info.platform_index}:{info.device_index}")
    want = cl.get_platforms()[info.platform_index].get_devices()[info.device_index]
    assert same_device(Runtime().device, want)


def test_argument_beats_environment(clean_env):
    clean_env.setenv("CLTEX_DEVICE", "no-such-device-from-env")
    info = list_devices()[0]
    rt = Runtime(f"{info.platform_index}:{info.device_index}")
    assert rt.device.name.strip() == info.name


@pytest.mark.parametrize("spec", ["no-such-device-xyz", "9:9", "0:99"])
def test_bad_spec_names_the_spec(clean_env, spec):
    with pytest.raises(DeviceError, match=repr(spec)):
        Runtime(spec)
    clean_env.setenv("CLTEX_DEVICE", spec)
    with pytest.raises(DeviceError, match=repr(spec)):
        Runtime()


# Programs and kernels --------------------------------------------------------------------

def _options():
    """The build options noise_at uses for 1-octave 2D fBm (its program of noise_points
    alone), read from the library."""
    from cltex.noise import Noise, build_options

    return build_options(Noise(octaves=1), 2, entry="noise_points")


OPTIONS = _options()


def test_program_built_once(runtime):
    a = runtime.program("noise.cl", OPTIONS)
    assert runtime.program("noise.cl", OPTIONS) is a
    assert runtime.program("noise.cl", list(OPTIONS)) is a, "options as a list hit the same entry"
    assert runtime.program("noise.cl", OPTIONS[:-1] + ("-DCLTEX_OCTAVE_COUNT=3",)) is not a


def test_kernel_fetched_once(monkeypatch):
    """pyopencl makes a new kernel object (and warns) at every ``program.name``; the runtime
    must fetch each kernel once. Count the fetches through a wrapper around the program."""
    from cltex.noise import Noise, noise_at

    rt = Runtime()  # its own caches, so that every fetch goes through the wrapper
    real = rt.program("noise.cl", OPTIONS)

    class Counting:
        fetches = 0

        def __getattr__(self, name):
            Counting.fetches += 1
            return getattr(real, name)

    monkeypatch.setattr(rt, "program", lambda filename, options=(): Counting())
    first = rt.kernel("noise.cl", "noise_points", OPTIONS)
    assert rt.kernel("noise.cl", "noise_points", OPTIONS) is first
    assert Counting.fetches == 1
    pts = np.zeros((16, 2), np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # pyopencl's RepeatedKernelRetrieval
        noise_at(pts, Noise(octaves=1), runtime=rt)
        after_first = Counting.fetches
        for _ in range(3):
            noise_at(pts, Noise(octaves=1), runtime=rt)
    assert Counting.fetches == after_first, "noise_at fetched its kernel again"


def test_permutation_cache_follows_the_runtime():
    """The seed's permutation buffer lives in the runtime that uses it (Runtime.cached),
    so a new Runtime never sees a dead one's buffer, whatever ids Python reuses."""
    import cltex.noise as N

    pts = np.zeros((16, 2), np.float32)
    for _ in range(20):
        rt = Runtime()
        N.noise_at(pts, N.Noise(octaves=1), runtime=rt)
        buf = rt.cached(("permutation", 0), lambda: None)
        assert buf is not None and buf.context.int_ptr == rt.context.int_ptr
        del rt, buf
        gc.collect()


# Sources and build errors ----------------------------------------------------------------

def test_load_source_expands_includes():
    src = load_source("noise.cl")
    assert '#include "' not in src
    assert "cltex_perlin3" in src and "cltex_floor" in src, "perlin.h and common.h inlined"
    assert src.count("#define CLTEX_COMMON_H") == 1, "common.h included once"


def test_kernel_dir_holds_the_kernels():
    d = rtmod.kernel_dir()
    assert (d / "noise.cl").is_file() and (d / "perlin.h").is_file()


@pytest.fixture
def broken_kernels(tmp_path, monkeypatch):
    (tmp_path / "good.h").write_text("#define GOOD 1\n")
    (tmp_path / "broken.cl").write_text(
        '#include "good.h"\n__kernel void k(__global float *x) { x[0] = GOOD + undefined_name; }\n')
    monkeypatch.setattr(rtmod, "kernel_dir", lambda: tmp_path)
    return tmp_path


def test_build_failure_names_the_file(broken_kernels, clean_env):
    rt = Runtime()
    with pytest.raises(KernelBuildError, match="broken.cl") as info:
        rt.program("broken.cl", ("-DFOO=1",))
    assert "undefined_name" in info.value.log, "the build log is kept on the error"
    assert "-DFOO=1" in str(info.value), "the message gives the options"
    assert "\n" not in str(info.value), "a one-line message"
    with pytest.raises(KernelBuildError, match="broken.cl"):  # not cached as a success
        rt.program("broken.cl", ("-DFOO=1",))


def test_missing_kernel_file(broken_kernels, clean_env):
    with pytest.raises(KernelBuildError, match="missing.cl"):
        Runtime().program("missing.cl")


def test_binary_cache_is_used_and_survives_a_corrupt_file(tmp_path, monkeypatch):
    """Built programs are stored as device binaries keyed by source, options and driver;
    a second runtime with the same CLTEX_CACHE_DIR builds from the binary and never from
    the source (every pyopencl.Program made is recorded: from source text, or from
    binaries), and a damaged binary falls back to a source build that rewrites it. No
    timing is involved."""
    import pyopencl as cl

    made = []
    real = cl.Program

    def spy(context, *args):
        made.append("source" if len(args) == 1 and isinstance(args[0], str) else "binary")
        return real(context, *args)

    monkeypatch.setenv("CLTEX_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(cl, "Program", spy)
    Runtime().program("noise.cl", OPTIONS)
    assert made == ["source"]                      # nothing cached yet
    bins = list(tmp_path.glob("*.bin"))
    assert len(bins) == 1 and bins[0].stat().st_size > 0
    stored = bins[0].read_bytes()
    made.clear()
    prg = Runtime().program("noise.cl", OPTIONS)
    assert made == ["binary"], "a second runtime must load the cached binary"
    assert prg.get_info(cl.program_info.NUM_KERNELS) > 0
    assert bins[0].read_bytes() == stored          # read, not rewritten
    made.clear()
    Runtime().program("noise.cl", OPTIONS + ("-DCLTEX_CACHE_TEST_OTHER=1",))
    assert made == ["source"], "other options are another program"
    assert len(list(tmp_path.glob("*.bin"))) == 2
    made.clear()
    bins[0].write_bytes(b"garbage")
    prg = Runtime().program("noise.cl", OPTIONS)   # rebuilt from source, binary rewritten
    assert made == ["binary", "source"]
    assert prg.get_info(cl.program_info.NUM_KERNELS) > 0
    assert bins[0].read_bytes() not in (b"garbage", b"")


def test_no_platform_says_how_to_get_pocl(monkeypatch, capsys):
    """With no OpenCL platform at all: a DeviceError naming the PoCL wheel, and the CLI
    prints it as one line and exits 1."""
    import pyopencl as cl

    import cli
    from cltex.errors import DeviceError

    def none():
        raise cl.LogicError("clGetPlatformIDs failed: PLATFORM_NOT_FOUND_KHR")

    monkeypatch.setattr(cl, "get_platforms", none)
    with pytest.raises(DeviceError, match="pocl-binary-distribution"):
        Runtime()
    assert cli.main(["devices"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install pocl-binary-distribution" in err[0]


def test_parallel_builds_give_each_program_once(tmp_path, monkeypatch):
    """Runtime.build compiles different programs on several threads at once (one lock per
    program); threads asking for the same program get the same object, and the binary
    cache written by concurrent builders holds whole files only (unique temporaries)."""
    from cltex.noise import Noise, build_options

    monkeypatch.setenv("CLTEX_CACHE_DIR", str(tmp_path))
    rt = Runtime()
    progs = [("noise.cl", build_options(Noise(octaves=k), 2)) for k in (1, 2, 3)]
    rt.build(progs + progs, workers=3)
    import concurrent.futures as cf
    with cf.ThreadPoolExecutor(4) as pool:
        got = list(pool.map(lambda p: rt.program(*p), progs * 4))
    for i, p in enumerate(progs * 4):
        assert got[i] is rt.program(*p)
    bins = sorted(tmp_path.iterdir())
    assert len(bins) == 3 and all(b.suffix == ".bin" and b.stat().st_size > 0 for b in bins)
    fresh = Runtime()                      # reads the three binaries back
    for p in progs:
        assert fresh.program(*p) is not None


def test_prebuild_builds_in_the_background_and_says_how_many(tmp_path, monkeypatch, capsys):
    """Runtime.prebuild returns at once, says "compiling N OpenCL programs" once (N those
    not in the binary cache), and program() afterwards gets the very objects it built; a
    second prebuild of cached programs says nothing, and cancel() drops what has not
    started."""
    from cltex import runtime as R
    from cltex.noise import Noise, build_options

    monkeypatch.setenv("CLTEX_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(R, "ANNOUNCE", True)
    progs = [("noise.cl", build_options(Noise(octaves=k), 2) + ("-DCLTEX_PREBUILD_TEST",))
             for k in (1, 2)]
    rt = Runtime()
    handle = rt.prebuild(progs + progs[:1])
    handle.wait()
    err = capsys.readouterr().err
    assert err.count("compiling 2 OpenCL programs") == 1 and "first run only" in err
    built = [rt.program(*p) for p in progs]
    assert all(b is not None for b in built) and rt.program(*progs[0]) is built[0]
    fresh = Runtime()
    fresh.prebuild(progs).wait()                  # cached binaries: nothing to say
    assert capsys.readouterr().err == ""
    assert rt.prebuild(progs).futures == []       # already built here: nothing to do
    later = fresh.prebuild([("noise.cl", build_options(Noise(octaves=3), 2))] * 1)
    later.cancel()
    later.wait()                                  # cancelled or done, never an error


def test_default_device_puts_mesa_last(monkeypatch):
    # rusticl listed first (as when its ICD sorts first) loses to any other CPU device
    import pyopencl as cl

    from cltex import runtime

    class Platform:
        def __init__(self, name, vendor):
            self.name, self.vendor, self.version = name, vendor, "OpenCL 3.0"

    class Device:
        def __init__(self, platform, name):
            self.platform, self.name, self.type = platform, name, cl.device_type.CPU

    mesa = Platform("rusticl", "Mesa/X.org")
    pocl = Platform("Portable Computing Language", "The pocl project")
    devices = {mesa: [Device(mesa, "llvmpipe")], pocl: [Device(pocl, "pthread-cpu")]}
    monkeypatch.setattr(runtime, "_platforms", lambda: [mesa, pocl])
    monkeypatch.setattr(runtime, "_safe_devices", lambda p: devices[p])
    assert runtime._pick_device(None).name == "pthread-cpu"
    monkeypatch.setattr(runtime, "_platforms", lambda: [mesa])
    assert runtime._pick_device(None).name == "llvmpipe", "Mesa alone is still chosen"


def test_finish_all_drains_the_queues_it_knows_and_makes_none(monkeypatch):
    """runtime.finish_all waits on every runtime this process made (the CLI calls it on the
    way out, so no kernel outlives the host arrays it writes) and creates none itself."""
    from cltex import runtime as R

    calls = []

    class Q:
        def finish(self):
            calls.append(1)

    class Fake:
        queue = Q()

    class Broken:
        class queue:                    # noqa: N801 - a lost device
            @staticmethod
            def finish():
                raise RuntimeError("lost")

    monkeypatch.setattr(R, "_default", None)
    monkeypatch.setattr(R, "_by_spec", {})
    R.finish_all()
    assert R._default is None and calls == []
    monkeypatch.setattr(R, "_default", Fake())
    monkeypatch.setattr(R, "_by_spec", {"x": Broken(), "y": Fake()})
    R.finish_all()
    assert len(calls) == 2


def test_read_back_all_makes_every_written_host_array_current(runtime):
    """device.read_back_all (one wait for a resolve's channels): after kernels (here fills)
    that write buffers over host arrays, every array holds what was written, an empty
    array among them is skipped, and the queue is drained."""
    import pyopencl as cl

    from cltex import device

    arrays = [device.aligned_empty(n, np.float32) for n in (1000, 0, 37)]
    for a in arrays:
        a[...] = -1
    bufs = [device.host_buffer(runtime, a, write=True) for a in arrays]
    for k, (b, a) in enumerate(zip(bufs, arrays)):
        if a.size:
            cl.enqueue_fill_buffer(runtime.queue, b, np.float32(k + 0.5), 0, a.nbytes)
    device.read_back_all(runtime, list(zip(bufs, arrays)))
    assert np.all(arrays[0] == 0.5) and np.all(arrays[2] == 2.5) and arrays[1].size == 0


def test_entry_options_keep_only_their_kernels(runtime):
    """A program built with ``entry_options(group)`` holds that group's kernels only (a
    first run then compiles no kernel it does not launch); without, the file's every kernel."""
    from cltex.envmap import EnvMap
    from cltex.envmap_device import kernel_options
    from cltex.noise import ENTRIES, Noise, build_options, noise_lanes
    from cltex.runtime import entry_options

    assert entry_options("sample", "remap") == ("-DCLTEX_ENTRY", "-DCLTEX_ENTRY_SAMPLE",
                                                "-DCLTEX_ENTRY_REMAP")

    def names(filename, options):
        return sorted(k.function_name for k in runtime.program(filename, options).all_kernels())

    hashed = Noise(octaves=2, lattice="hash")
    # noise_height: gradient builds of 16-lane devices only (else the host path)
    every = [k for k in sorted(ENTRIES)
             if k != "noise_height" or noise_lanes(hashed, np.float32, runtime) > 1]
    assert names("noise.cl", build_options(hashed, 3, gradient=True, runtime=runtime)) == every
    assert "noise_height" not in names("noise.cl", build_options(hashed, 3, runtime=runtime))
    for name in every:
        assert names("noise.cl", build_options(hashed, 3, gradient=True, runtime=runtime,
                                               entry=name)) == [name]
    cube = EnvMap.unchecked("cube", np.zeros((3, 6, 1, 1), np.float32))
    look = kernel_options(cube, "seamless", np.float32)
    assert names("envmap.cl", look + entry_options("sample")) == ["envmap_sample", "envmap_sample_lod"]
    assert names("envmap.cl", look + entry_options("remap")) == [
        "envmap_remap", "envmap_remap_edges", "envmap_remap_planar"]
    assert len(names("envmap.cl", look)) == 8
