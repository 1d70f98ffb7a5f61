"""Property-based tests of the public API (Hypothesis).

Each public call gets generated inputs of every NumPy dtype, 0-d to 4-d shapes, empty and
one-element arrays, non-contiguous and negative-stride views, read-only arrays, NaN and
+-inf, subnormals, values near float32 overflow, and scalars of the wrong type. The
property: the call either returns a finite result of the documented shape and dtype, or
raises ``cltex.InputError`` whose message starts with the name of the argument (or field)
at fault. Any other exception, a crash, or a NaN in the output fails.

Budget: the "ci" profile (default) runs about a minute in all; ``CLTEX_HYPOTHESIS=nightly``
runs many more examples; tests/test_oclgrind.py (marked slow) runs the corpus on the
Oclgrind simulator, which reports any out-of-bounds access a kernel makes. Failing examples found so far are kept below as regular tests
(``test_found_*``).
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import cltex
from cltex import bump, envmap
from cltex.errors import InputError
from cltex.gbuffer import sphere_gbuffer
from cltex.mesh import Mesh, uv_sphere
from cltex.raster import rasterize, uv_gbuffer

settings.register_profile("ci", max_examples=20, deadline=None, derandomize=True,
                          suppress_health_check=list(HealthCheck))
settings.register_profile("nightly", max_examples=400, deadline=None,
                          suppress_health_check=list(HealthCheck))
settings.register_profile("oclgrind", max_examples=6, deadline=None, derandomize=True,
                          suppress_health_check=list(HealthCheck))    # tests/test_oclgrind.py
settings.load_profile(os.environ.get("CLTEX_HYPOTHESIS", "ci"))

F32_MAX = float(np.finfo(np.float32).max)
SPECIAL = [0.0, -0.0, 1.0, -1.0, 0.5, np.nan, np.inf, -np.inf, 1e-40, -1e-42, 1e-45,
           1.2e-38, F32_MAX, -F32_MAX, 3e38, 1e30, -1e30, 1e300, 5e-324, 2.0 ** 31, 1e7]
DTYPES = ["bool", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64",
          "float16", "float32", "float64", "longdouble", "complex64", "complex128",
          "U4", "S4", "object", "datetime64[s]", "timedelta64[s]"]


def _values(n: int):
    """n float64 values: ordinary ones mixed with the special values."""
    ordinary = st.floats(-100, 100, allow_nan=False, allow_infinity=False)
    return st.lists(st.one_of(ordinary, ordinary, st.sampled_from(SPECIAL)),
                    min_size=n, max_size=n)


@st.composite
def arrays(draw, shapes=None, dtypes=DTYPES, max_side: int = 6):
    """An array of a generated dtype and shape (or one of ``shapes``), possibly a
    transposed, negative-stride or read-only view."""
    if shapes is None:
        ndim = draw(st.integers(0, 4))
        shape = tuple(draw(st.integers(0, max_side)) for _ in range(ndim))
    else:
        shape = draw(st.sampled_from(shapes))
        shape = tuple(draw(st.integers(0, max_side)) if s is None else s for s in shape)
    n = int(np.prod(shape, dtype=np.int64))
    base = np.array(draw(_values(n)), np.float64).reshape(shape)
    with np.errstate(over="ignore", invalid="ignore"):
        base = base * draw(st.sampled_from([1.0, 1.0, 1.0, 1e-44, 1e-40, 1e-30, 1e30, 1e38]))
    dtype = np.dtype(draw(st.sampled_from(dtypes)))
    with np.errstate(all="ignore"):
        if dtype.kind in "US":
            arr = base.astype(dtype)
        elif dtype.kind == "O":
            arr = base.astype(object)
        elif dtype.kind in "mM":
            arr = np.nan_to_num(base, posinf=0, neginf=0).astype(np.int64).astype(dtype)
        elif dtype.kind in "iub":
            arr = np.nan_to_num(np.clip(base, -1e18, 1e18)).astype(dtype)
        else:
            arr = base.astype(dtype)
    view = draw(st.sampled_from(["plain", "reversed", "fortran", "readonly", "strided"]))
    if view == "reversed" and arr.ndim:
        arr = arr[::-1]
    elif view == "fortran":
        arr = np.asfortranarray(arr)
    elif view == "readonly":
        arr = arr.copy()
        arr.setflags(write=False)
    elif view == "strided" and arr.ndim:
        arr = np.repeat(arr, 2, axis=0)[::2]
    return arr


SCALARS = st.one_of(st.sampled_from(SPECIAL), st.integers(-3, 40),
                    st.sampled_from(["8", None, True, (), [1], 10 ** 9, 2 ** 31, -2 ** 31]))


def outcome(call, names):
    """Run ``call``: its result, or None when it raised an InputError naming one of
    ``names`` (the message's text before the first colon)."""
    try:
        return call()
    except InputError as exc:
        head = str(exc).split(":")[0]
        assert any(n in head for n in names), f"InputError does not name {names}: {exc}"
        return None


def finite(*arrays):
    for a in arrays:
        a = np.asarray(a)
        assert a.dtype.kind == "f", a.dtype
        assert np.isfinite(a).all(), "non-finite values in a result"


@given(arrays(shapes=[(None, 3), (None, 2), (None, None), (None,), ()], max_side=8))
def test_noise_at(points):
    out = outcome(lambda: cltex.noise_at(points, cltex.Noise(octaves=3), gradient=True),
                  ["points"])
    if out is not None:
        v, g = out
        assert v.shape == (len(points),) and v.dtype == np.float32
        assert g.shape == (len(points), points.shape[1])
        finite(v, g)


@given(SCALARS, SCALARS, SCALARS, SCALARS)
def test_noise_image(width, height, zoom, extent):
    out = outcome(lambda: cltex.noise_image(cltex.Noise(octaves=2), width, height, zoom=zoom,
                                            extent=extent),
                  ["width", "height", "zoom", "extent"])
    if out is not None:
        assert out.shape == (height if height is not None else width, width)
        finite(out)


@given(arrays(shapes=[(None, None), (None,), (None, None, None)], max_side=7), SCALARS)
def test_normal_map(height, strength):
    out = outcome(lambda: bump.normal_map(height, strength=strength), ["height", "strength"])
    if out is not None:
        assert out.shape == np.shape(height) + (3,) and out.dtype == np.float32
        finite(out)
        assert out.min() >= 0 and out.max() <= 1


GB = sphere_gbuffer(12)


@given(arrays(shapes=[(None, None), (None,)], max_side=7), SCALARS)
def test_perturb_normals(height, strength):
    out = outcome(lambda: bump.perturb_normals(GB, height, strength=strength),
                  ["height", "strength"])
    if out is not None:
        assert out.shape == (12, 12, 3)
        finite(out)
        n = np.linalg.norm(out[GB.mask > 0.5].astype(np.float64), axis=-1)
        np.testing.assert_allclose(n, 1, atol=1e-5)


ENV = envmap.from_faces(np.random.default_rng(1).random((6, 4, 4, 3)).astype(np.float32))
ENVS = {"cube": ENV, **{p: envmap.convert(ENV, p, 16) for p in ("latlong", "sphere", "angular")}}


@given(st.sampled_from(sorted(ENVS)), arrays(shapes=[(None, 3), (None, None), (3,), ()],
                                             max_side=6),
       st.sampled_from(["seamless", "bilinear", "nearest", "bogus", None]))
def test_envmap_sample(projection, directions, filter):
    env = ENVS[projection]
    out = outcome(lambda: envmap.sample(env, directions, filter), ["directions", "filter"])
    if out is not None:
        assert out.shape == np.shape(directions)[:-1] + (3,)
        finite(out)
        assert out.min() >= 0 and out.max() <= 1       # the faces are in [0, 1)


@given(st.sampled_from(sorted(ENVS)), st.sampled_from(["cube", "latlong", "sphere", "angular",
                                                       "mirrorball", "x", 3]),
       st.one_of(st.integers(-3, 24), st.sampled_from([0, 10 ** 9, 2 ** 31, 1.5, np.nan, "8",
                                                       None])))
def test_envmap_convert(projection, to, size):
    out = outcome(lambda: envmap.convert(ENVS[projection], to, size), ["to", "size"])
    if out is not None:
        finite(out.data)


@given(arrays(shapes=[(6, None, None, None), (6, None, None), (None, 4, 4, 3), (None, None)],
              max_side=4))
def test_from_faces(faces):
    env = outcome(lambda: envmap.from_faces(faces), ["faces"])
    if env is not None:
        out = envmap.sample(env, np.eye(3, dtype=np.float32))
        finite(out)


@given(arrays(shapes=[(None, None, None), (None, None)], max_side=12),
       st.sampled_from(["hcross", "vcross", "strip", "vstrip", "faces", "latlong", None]))
def test_from_layout(image, layout):
    env = outcome(lambda: envmap.from_layout(image, layout), ["image", "layout"])
    if env is not None:
        finite(envmap.sample(env, np.eye(3, dtype=np.float32)))


@st.composite
def meshes(draw):
    v = draw(arrays(shapes=[(None, 3), (None, None)], dtypes=["float32", "float64", "int32"],
                    max_side=6))
    f = draw(arrays(shapes=[(None, 3), (None, None)], dtypes=["int32", "int64", "uint8",
                                                            "float64"], max_side=4))
    return v, f


@given(meshes(), SCALARS)
def test_rasterize(mesh_arrays, width):
    v, f = mesh_arrays
    mesh = outcome(lambda: Mesh(v, f, name="m"), ["m"])
    if mesh is None:
        return
    cam = cltex.gbuffer.Camera(eye=(0.0, -4.0, 0.5), target=(0.0, 0.0, 0.0))
    out = outcome(lambda: rasterize(mesh, cam, width, 16), ["width", "height"])
    if out is not None:
        gb, _ = out
        assert gb.shape == (16, width)
        finite(gb.position, gb.normal, gb.p_u, gb.p_v)


@given(SCALARS, SCALARS, SCALARS)
def test_uv_gbuffer(width, height, margin):
    mesh = uv_sphere(segments=8, rings=4)
    out = outcome(lambda: uv_gbuffer(mesh, width, height, margin=margin),
                  ["width", "height", "margin"])
    if out is not None:
        gb, _ = out
        finite(gb.position, gb.p_u, gb.p_v)


TOML_VALUES = ['1', '-1', '0', '1e400', '"x"', 'true', '[1, 2]', '[]', 'nan', 'inf', '-inf',
               '{ a = 1 }', '"/etc/passwd"', '[0.0, 0.0, 0.0]', '1e-45', '2147483648', '""',
               '[[1, 2], [3]]', '"sphere"', '"marble"']
SCENE_KEYS = ["camera.fov", "camera.width", "camera.eye", "environment.kind",
              "environment.size", "output.supersample", "objects.0.kind", "objects.0.scale",
              "objects.0.material.albedo", "objects.0.material.bump_strength", "bogus",
              "lights.0.vector", "objects.0.material.albedo_noise.octaves"]


def _toml(pairs) -> str:
    tables: dict = {}
    for key, value in pairs:
        parts = key.split(".")
        if len(parts) >= 3 and parts[1] == "0":          # an array of tables, one entry
            head = f"[[{parts[0]}]]"
            rest = ".".join(parts[2:])
        elif len(parts) >= 2:
            head, rest = f"[{parts[0]}]", ".".join(parts[1:])
        else:
            head, rest = "", key
        tables.setdefault(head, {})[rest] = value
    lines = []
    for head, kv in tables.items():
        if head:
            lines.append(head)
        lines += [f"{k} = {v}" for k, v in kv.items()]
    return "\n".join(lines) + "\n"


@given(st.lists(st.tuples(st.sampled_from(SCENE_KEYS), st.sampled_from(TOML_VALUES)),
                max_size=5, unique_by=lambda kv: kv[0]))
def test_load_scene(tmp_path_factory, pairs):
    from cltex.scene import load_scene

    path = tmp_path_factory.mktemp("scene") / "s.toml"
    path.write_text(_toml(pairs))
    outcome(lambda: load_scene(path), [str(path)])


BATCH_KEYS = ["kind", "size", "output", "mesh", "noise.octaves", "margin", "bits", "colors",
              "strength", "bogus", "env"]


@given(st.lists(st.tuples(st.sampled_from(BATCH_KEYS), st.sampled_from(TOML_VALUES)),
                max_size=5, unique_by=lambda kv: kv[0]))
def test_load_batch(tmp_path_factory, pairs):
    from cltex.bake import load_batch

    path = tmp_path_factory.mktemp("batch") / "b.toml"
    text = "[[jobs]]\n" + "\n".join(f"{k} = {v}" if "." not in k else
                                    f"{k.split('.')[0]} = {{ {k.split('.')[1]} = {v} }}"
                                    for k, v in pairs) + "\n"
    path.write_text(text)
    outcome(lambda: load_batch(path), [str(path)])


# Failing examples the properties found, kept as regular tests ----------------------------
@pytest.mark.parametrize("projection", sorted(ENVS))
@pytest.mark.parametrize("scale", [1e-40, 1e-44, 1e25, 3e38 / 4])
def test_found_tiny_and_huge_directions(projection, scale):
    """Subnormal directions reached the device flushed to (0, 0, 0) (a cube lookup read
    outside the cube: SIGSEGV); huge ones overflowed the sphere map's squares (NaN). The
    host rescales them by a power of two: the lookup equals that of the unit direction, to
    the precision the float32 input itself keeps (a subnormal has few bits)."""
    env = ENVS[projection]
    d = np.random.default_rng(3).normal(size=(64, 3))
    d /= np.abs(d).max(axis=1, keepdims=True)
    scaled = (d * scale).astype(np.float32)
    want = envmap.sample(env, scaled.astype(np.float64) / scale)  # the direction it holds
    got = envmap.sample(env, scaled)
    assert np.isfinite(got).all()
    np.testing.assert_allclose(got, want, atol=2e-5)


def test_kernel_clamps_a_zero_direction():
    """Defence in depth: a zero direction that reaches the kernel anyway (the host refuses
    it) reads inside the cube: the lookup kernel clamps its addresses."""
    from cltex import device
    from cltex.envmap_device import enqueue_sample
    from cltex.runtime import default_runtime

    rt = default_runtime()
    for filter in ("nearest", "bilinear", "seamless"):
        dirs = device.aligned_empty((3, 16), np.float32)
        dirs[...] = 0
        arr, out, finish = device.host_result(rt, (3, 16), np.float32)
        enqueue_sample(rt, ENV, filter, np.float32, "float32", device.host_buffer(rt, dirs),
                       16, out)
        res = finish()
        assert np.isfinite(res).all() and res.min() >= 0 and res.max() <= 1


@pytest.mark.parametrize("height, strength", [
    (np.array([[0, 0, 1.7e19]]), 1.0),           # uint64-sized heights: the slope overflowed
    (np.array([[0.0, 1.0]]), 1e300),             # strength beyond float32
    (np.array([[1e300, 0.0]]), 1.0),             # a height beyond float32 (inf after the cast)
])
def test_found_overflowing_bumps_are_refused(height, strength):
    with pytest.raises(InputError, match="^(height|strength):"):
        bump.normal_map(height, strength=strength)
    with pytest.raises(InputError, match="^(height|strength):"):
        bump.perturb_normals(GB, height, strength=strength)


def test_found_normal_map_stays_in_unit_range():
    """0.5 + 0.5 x k rounded to -2e-8 for a steep slope: the kernel clamps to [0, 1]."""
    out = bump.normal_map(np.array([[0, 0, 86]], np.int8), strength=31)
    assert out.min() >= 0 and out.max() <= 1


def test_found_tiny_zoom():
    """zoom = 5e-324 raised ValueError (math domain error) from the band limit."""
    with pytest.raises(InputError, match="^zoom:"):
        cltex.noise_image(cltex.Noise(octaves=2), 4, 4, zoom=5e-324)
