"""The peers on the study's charts: what a user could pick instead of cltex, timed on the
same work as cltex's variants (same points, G-buffers, cube faces; host arrays in and
out; the repeated case: one warm-up call, then the median of the timed rounds) and
measured against a float64 reference.

  noise   FastNoiseLite (pyfastnoiselite: 2D Perlin fBm, one thread) and FastNoiseSIMD
          (pyfastnoisesimd: 3D Perlin fBm at z = 0, its worker threads), frequency 1,
          lacunarity 2, gain 0.5, integer octave counts, on the float32 points of the
          noise window. Each is a different noise function from cltex's, so each is
          measured against the float64 reference of ITS OWN algorithm
          (``cltex.study_peer_refs``), with the same protocol as cltex's variants: RMS
          against the 16-octave pixel means over s x s subsamples. Their output is
          multiplied by sum(gain^i) (both normalise fBm; cltex's study does not).
  bump    NumPy: central differences of bilinear height samples a texel either side of
          the G-buffer's uv (repeat wrap; as cltex, so the cost does not grow with the
          height array), Blinn's perturbation with n = p_u x p_v
          (oriented like the G-buffer normal) n' = n + s (d_u (n x p_v) - d_v (n x p_u))
          / |n|, normalised, all in float32 (no degenerate-frame fallback): the formula
          and scheme of ``bump.perturb_normals(scheme="central")``, against the same
          exact displaced-sphere normals.
  envmap  OpenGL on Mesa llvmpipe (moderngl, headless EGL): the cube map as a GL cube
          texture (uploaded once, as cltex keeps its cube on the device), per call the
          normal and view-direction planes uploaded as textures, a full-screen fragment
          shader that samples texture(cube, reflect(-v, n)), glFinish and read back:
          nearest, bilinear (GL_TEXTURE_CUBE_MAP_SEAMLESS off), seamless, trilinear
          (mipmaps, seamless), against the same supersampled room.
  envmap_latlong  py360convert.c2e and GL (``latlong_tasks``): cube -> H x 2H lat-long
          from host faces, against the room's float64 pixel means.

A peer whose module is not installed (or whose context cannot be made) is left off the
chart with a note in ``notes``; cltex never needs these modules (they live in the
benchmark venv, /work/shared/peers/setup.sh).
"""

from __future__ import annotations

import importlib

import numpy as np

from . import study_peer_refs as PR
from .study_results import PEER_SERIES, Task

__all__ = ["GLLatLong", "GLReflect", "NOISE_PEERS", "bump_numpy", "bump_tasks", "envmap_tasks",
           "gl_context", "latlong_tasks", "noise_coordinate", "noise_tasks", "peer_module"]


def peer_module(name: str):
    """(module, version) or (None, reason): an optional import that never fails."""
    try:
        mod = importlib.import_module(name)
    except Exception as exc:                     # noqa: BLE001 (any import failure)
        return None, f"{name} not installed ({type(exc).__name__})"
    top = name.split(".")[0]
    try:
        from importlib.metadata import version
        return mod, version(top)
    except Exception:                            # noqa: BLE001 (no metadata)
        return mod, str(getattr(importlib.import_module(top), "__version__", "?"))


# Noise ---------------------------------------------------------------------------------
def _fnl(octaves: int):
    mod, ver = peer_module("pyfastnoiselite.pyfastnoiselite")
    if mod is None:
        return None, ver
    f = mod.FastNoiseLite(PR.FNL_SEED)
    f.noise_type = mod.NoiseType.NoiseType_Perlin
    f.frequency = 1.0
    f.fractal_type = (mod.FractalType.FractalType_FBm if octaves > 1
                      else mod.FractalType.FractalType_None)
    f.fractal_octaves = int(octaves)
    f.fractal_gain = 0.5
    f.fractal_lacunarity = 2.0
    amp = PR.fbm_amplitude(octaves)
    return (lambda c: f.gen_from_coords(c) * np.float32(amp)), f"pyfastnoiselite {ver}"


def _fns(octaves: int):
    mod, ver = peer_module("pyfastnoisesimd")
    if mod is None:
        return None, ver
    n = mod.Noise(seed=PR.FNS_SEED)
    n.noiseType = mod.NoiseType.PerlinFractal
    n.frequency = 1.0
    n.fractal.fractalType = mod.FractalType.FBM
    n.fractal.octaves = int(octaves)
    n.fractal.gain = 0.5
    n.fractal.lacunarity = 2.0
    amp = PR.fbm_amplitude(octaves)
    return (lambda c: n.genFromCoords(c) * np.float32(amp)), \
        f"pyfastnoisesimd {ver}, {n.numWorkers} workers"


def _fnl_coords(points32):
    return np.ascontiguousarray(np.asarray(points32, np.float32).T)


def _fns_coords(points32):
    mod, _ = peer_module("pyfastnoisesimd")
    p = np.asarray(points32, np.float32)
    c = mod.empty_coords(len(p))                 # aligned (3, N') float32, N' padded
    c[:] = 0
    c[0, :len(p)], c[1, :len(p)] = p[:, 0], p[:, 1]
    return c


# the noise peers: (name, algorithm, generator factory (octaves) -> (gen or None, version or
# reason), coords layout (N, 2) float32 -> the peer's input, float64 reference (points, octaves))
NOISE_PEERS = (
    ("FastNoiseLite", "2D Perlin", _fnl, _fnl_coords, PR.fnl_perlin_fbm),
    ("FastNoiseSIMD", "3D Perlin at z = 0", _fns, _fns_coords, PR.fns_perlin_fbm),
)


def noise_tasks(points32, octaves, pixel_means, n: int, ref_octaves: int):
    """(tasks, notes): a ``Task`` per peer and integer octave count on the (N, 2) float32
    points; ``pixel_means(f)`` gives the (N,) float64 pixel means of f(points64) over the
    study's subsamples (each peer's error is against its own 16-octave means)."""
    tasks, notes = [], []
    ints = sorted({int(o) for o in octaves if float(o).is_integer()})
    for name, algo, factory, layout, ref in NOISE_PEERS:
        gen, ver = factory(1)
        if gen is None:
            notes.append(f"{name}: left off, {ver}")
            continue
        coords = layout(points32)
        means = pixel_means(lambda p, ref=ref: ref(p, ref_octaves))
        err = (lambda out, means=means:
               float(np.sqrt(np.mean((np.asarray(out[:n * n], np.float64) - means) ** 2))))
        for k in ints:
            gen, ver = factory(k)
            tasks.append(Task(f"{name} {k} oct", (f"{name} ({algo})", PEER_SERIES),
                              {"peer": ver, "octaves": k, "points": "float32",
                               "ref": f"own {ref_octaves} oct f64 pixel mean"},
                              lambda gen=gen, coords=coords: gen(coords), err))
        sig = float(np.sqrt(np.mean(means ** 2)))
        notes.append(f"{name} ({ver}): {algo} fBm, error vs its own float64 reference "
                     f"(RMS of its pixel means {sig:.3g})")
    return tasks, notes


def noise_coordinate(xs32, ys32, exact_points, octaves: int = 8) -> dict:
    """{label: max |error|} of each installed peer's fBm at the float32 grid positions
    (xs32, ys32 1D float32; the grid meshgrid(xs32, ys32[::-1])) against its own float64
    reference at the exact (N, 2) float64 points."""
    X, Y = np.meshgrid(xs32, ys32[::-1])
    p32 = np.stack([X.ravel(), Y.ravel()], 1).astype(np.float32)
    out = {}
    for name, _, factory, layout, ref in NOISE_PEERS:
        gen, _ = factory(octaves)
        if gen is None:
            continue
        v = np.asarray(gen(layout(p32))[:len(p32)], np.float64)
        out[f"{name} (float32 positions, own reference)"] = float(
            np.abs(v - ref(exact_points, octaves)).max())
    return out


# Bump ----------------------------------------------------------------------------------
def bump_numpy(gb, height, strength: float = 1.0) -> np.ndarray:
    """(H, W, 3) float32 perturbed unit normals, plain NumPy in float32 (see the module
    docstring): central differences of bilinear samples a texel either side of uv (texel
    centres at u = (c + 1/2)/W, v = 1 - (r + 1/2)/H, repeat wrap), Blinn's formula,
    normalised; 0 where mask is 0."""
    f4 = np.float32
    h = np.asarray(height, f4)
    Hh, Wh = h.shape
    u, v = gb.uv[..., 0], gb.uv[..., 1]

    def bilinear(du, dv):                   # the height at (u + du / W, v + dv / H)
        x = (u + f4(du / Wh)) * f4(Wh) - f4(0.5)
        y = (f4(1) - v - f4(dv / Hh)) * f4(Hh) - f4(0.5)
        x0, y0 = np.floor(x), np.floor(y)
        fx, fy = x - x0, y - y0
        c0, r0 = x0.astype(np.int64) % Wh, y0.astype(np.int64) % Hh
        c1, r1 = (c0 + 1) % Wh, (r0 + 1) % Hh
        top = h[r0, c0] + (h[r0, c1] - h[r0, c0]) * fx
        bot = h[r1, c0] + (h[r1, c1] - h[r1, c0]) * fx
        return top + (bot - top) * fy

    d = np.stack([(bilinear(1, 0) - bilinear(-1, 0)) * f4(Wh / 2),
                  (bilinear(0, 1) - bilinear(0, -1)) * f4(Hh / 2)], -1)
    N, pu, pv = gb.normal, gb.p_u, gb.p_v
    n = np.cross(pu, pv)                                    # Blinn's n, oriented like N
    n *= np.where(np.sum(n * N, -1, keepdims=True) < 0, f4(-1), f4(1))
    inv = f4(strength) / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), f4(1e-30))
    out = n + inv * (d[..., :1] * np.cross(n, pv) - d[..., 1:] * np.cross(n, pu))
    out /= np.maximum(np.linalg.norm(out, axis=-1, keepdims=True), f4(1e-30))
    out *= (gb.mask > 0.5)[..., None]
    return out.astype(f4, copy=False)


def bump_tasks(gb, textures: dict, err):
    """(tasks, notes): the NumPy peer on each height array of the study."""
    tasks = [Task(f"NumPy central {w}x{w // 2}", ("NumPy (float32, central)", PEER_SERIES),
                  {"peer": f"numpy {np.__version__}", "scheme": "central",
                   "height": f"{w}x{w // 2}", "filter": "bilinear", "dtype": "float32"},
                  lambda tex=tex: bump_numpy(gb, tex), err)
             for w, tex in textures.items()]
    return tasks, [f"NumPy {np.__version__}: float32 central differences + Blinn, bilinear"]


# Environment: OpenGL on llvmpipe ---------------------------------------------------------
_GL_FS = """
#version 430
uniform sampler2D nrm;
uniform sampler2D view;
uniform samplerCube env;
out vec4 colour;
void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    vec4 n = texelFetch(nrm, p, 0);
    vec3 v = texelFetch(view, p, 0).xyz;
    vec3 r = reflect(-v, n.xyz);
    // every fragment samples (derivatives stay defined across the quad); misses are 0
    vec3 c = texture(env, r).rgb;
    colour = vec4(n.w > 0.5 ? c : vec3(0.0), 1.0);
}
"""
_GL_VS = """
#version 430
void main() {
    vec2 p = vec2(float((gl_VertexID & 1) << 2) - 1.0, float((gl_VertexID & 2) << 1) - 1.0);
    gl_Position = vec4(p, 0.0, 1.0);
}
"""
_SEAMLESS = 0x884F                    # GL_TEXTURE_CUBE_MAP_SEAMLESS
_GL = {}                              # one context per process, made on first use


def gl_context() -> dict:
    """The process's GL peer state: {"ctx": moderngl context or None, "note": why/what}."""
    if "ctx" not in _GL:
        mod, ver = peer_module("moderngl")
        if mod is None:
            _GL["ctx"], _GL["note"] = None, ver
            return _GL
        try:
            ctx = mod.create_standalone_context(backend="egl", require=430)
        except Exception as exc:                 # noqa: BLE001 (no EGL / no Mesa)
            _GL["ctx"], _GL["note"] = None, f"no EGL context ({exc})"
            return _GL
        _GL.update(ctx=ctx, mgl=mod, prog=ctx.program(vertex_shader=_GL_VS,
                                                     fragment_shader=_GL_FS),
                   note=f"moderngl {ver}, {ctx.info.get('GL_RENDERER')}")
    return _GL


def _draw(ctx, fbo, vao, shape):
    """Draw the full-screen triangle into ``fbo``, finish, and read it back as (H, W, 3)
    float32 with row 0 on top (GL's rows go bottom-up)."""
    fbo.use()
    vao.render(vertices=3)
    ctx.finish()
    H, W = shape
    raw = np.frombuffer(fbo.read(components=4, dtype="f4"), np.float32)
    return raw.reshape(H, W, 4)[::-1, :, :3]


class GLReflect:
    """A mirror-reflection lookup in GL: ``__call__()`` uploads the G-buffer's normal (mask
    in w) and view planes, draws, finishes and returns (H, W, 3) float32 (row 0 on top)."""

    def __init__(self, gb, cube_faces, filter: str):
        g = gl_context()
        ctx, mgl = g["ctx"], g["mgl"]
        self.ctx, self.prog, self.filter = ctx, g["prog"], filter
        self.gb = gb
        H, W = gb.shape
        N = cube_faces.shape[1]
        faces = np.ascontiguousarray(cube_faces, np.float32)          # (6, N, N, 3)
        self.cube = ctx.texture_cube((N, N), 3, faces.tobytes(), dtype="f4")
        if filter == "trilinear":
            self.cube.build_mipmaps()
            self.cube.filter = (mgl.LINEAR_MIPMAP_LINEAR, mgl.LINEAR)
        elif filter == "nearest":
            self.cube.filter = (mgl.NEAREST, mgl.NEAREST)
        else:
            self.cube.filter = (mgl.LINEAR, mgl.LINEAR)
        self.nrm = ctx.texture((W, H), 4, dtype="f4")
        self.view = ctx.texture((W, H), 3, dtype="f4")
        for t in (self.nrm, self.view):
            t.filter = (mgl.NEAREST, mgl.NEAREST)
        self.fbo = ctx.simple_framebuffer((W, H), components=4, dtype="f4")
        self.vao = ctx.vertex_array(self.prog, [])
        self.shape = (H, W)

    def __call__(self):
        ctx, gb = self.ctx, self.gb
        # GL's rows go bottom-up: flip the planes in and the image out
        n4 = np.concatenate([gb.normal, gb.mask[..., None]], -1)[::-1]
        self.nrm.write(np.ascontiguousarray(n4).tobytes())
        self.view.write(np.ascontiguousarray(gb.view_dir[::-1]).tobytes())
        (ctx.disable_direct if self.filter == "bilinear" else ctx.enable_direct)(_SEAMLESS)
        self.nrm.use(0)
        self.view.use(1)
        self.cube.use(2)
        self.prog["nrm"].value, self.prog["view"].value, self.prog["env"].value = 0, 1, 2
        return _draw(ctx, self.fbo, self.vao, self.shape)

    def release(self):
        for obj in (self.cube, self.nrm, self.view, self.fbo, self.vao):
            obj.release()


_GL_FILTERS = ("nearest", "bilinear", "seamless", "trilinear")


def envmap_tasks(gb, cubes: dict, err):
    """(tasks, notes): the GL peer's filters on each cube (``cubes``: N -> (6, N, N, 3)
    float32 faces), one block per cube as cltex's variants."""
    g = gl_context()
    if g["ctx"] is None:
        return [], [f"OpenGL (llvmpipe): left off, {g['note']}"]
    tasks = []
    for N, faces in cubes.items():
        for f in _GL_FILTERS:
            run = GLReflect(gb, faces, f)
            tasks.append(Task(f"GL {f} {N}", (f"OpenGL llvmpipe {f}", PEER_SERIES),
                              {"peer": g["note"], "method": f, "cube": N}, run, err,
                              block=N))
    return tasks, [f"OpenGL: {g['note']}, texture(samplerCube, reflect(-v, n)) "
                   "in a fragment shader"]


# Cube -> lat-long conversion: py360convert and OpenGL -------------------------------------
def latlong_tasks(cubes: dict, height: int, err):
    """(tasks, notes): py360convert.c2e (nearest, bilinear) on each cube's "dice" image
    (cltex's hcross layout: the image a user of the peer has; made outside the timing)
    and a GL fragment shader per lat-long texel (nearest, bilinear, seamless; the faces
    uploaded per call, as ``envmap.from_faces`` uploads them), H x 2H from host faces."""
    from .envmap_maps import layout_image
    tasks, notes = [], []
    p3, ver = peer_module("py360convert")
    if p3 is None:
        notes.append(f"py360convert: left off, {ver}")
    else:
        cv2, _ = peer_module("cv2")
        notes.append(f"py360convert {ver}" + (" (remap by OpenCV)" if cv2 else "") +
                     ": c2e(dice, H, 2H); its sampler is cached across calls (lru_cache)")
        for N, faces in cubes.items():
            dice = np.ascontiguousarray(layout_image(faces, "hcross"))
            for mode in ("nearest", "bilinear"):
                tasks.append(Task(f"py360 {mode} {N}", (f"py360convert c2e {mode}", PEER_SERIES),
                                  {"peer": f"py360convert {ver}", "mode": mode, "cube": N},
                                  lambda d=dice, m=mode: p3.c2e(d, height, 2 * height, mode=m,
                                                                cube_format="dice"),
                                  err, block=N))
    g = gl_context()
    if g["ctx"] is None:
        notes.append(f"OpenGL (llvmpipe): left off, {g['note']}")
        return tasks, notes
    for N, faces in cubes.items():
        for f in ("nearest", "bilinear", "seamless"):
            tasks.append(Task(f"GL {f} {N}", (f"OpenGL llvmpipe {f}", PEER_SERIES),
                              {"peer": g["note"], "method": f, "cube": N},
                              GLLatLong(faces, height, f), err, block=N))
    notes.append(f"OpenGL: {g['note']}, texture(samplerCube, direction of the texel centre)")
    return tasks, notes


_GL_LL_FS = """
#version 430
uniform samplerCube env;
uniform vec2 size;
out vec4 colour;
void main() {
    // cltex's y_up lat-long (u right, v down from the top row; GL's rows go bottom-up)
    float u = gl_FragCoord.x / size.x, v = 1.0 - gl_FragCoord.y / size.y;
    float phi = 6.283185307179586 * (u - 0.5), lat = 3.141592653589793 * (0.5 - v);
    vec3 d = vec3(cos(lat) * sin(phi), sin(lat), cos(lat) * cos(phi));
    colour = vec4(textureLod(env, d, 0.0).rgb, 1.0);
}
"""


class GLLatLong:
    """Cube -> lat-long in GL: ``__call__()`` uploads the (6, N, N, 3) host faces, draws
    H x 2H, finishes and returns (H, 2H, 3) float32 (row 0 on top)."""

    def __init__(self, faces, height: int, filter: str):
        g = gl_context()
        ctx, mgl = g["ctx"], g["mgl"]
        if "ll_prog" not in g:
            g["ll_prog"] = ctx.program(vertex_shader=_GL_VS, fragment_shader=_GL_LL_FS)
        self.ctx, self.prog, self.filter = ctx, g["ll_prog"], filter
        self.faces = np.ascontiguousarray(faces, np.float32)
        N = self.faces.shape[1]
        self.cube = ctx.texture_cube((N, N), 3, None, dtype="f4")
        near = filter == "nearest"
        self.cube.filter = (mgl.NEAREST, mgl.NEAREST) if near else (mgl.LINEAR, mgl.LINEAR)
        self.shape = (height, 2 * height)
        self.fbo = ctx.simple_framebuffer((2 * height, height), components=4, dtype="f4")
        self.vao = ctx.vertex_array(self.prog, [])

    def __call__(self):
        ctx = self.ctx
        for f in range(6):
            self.cube.write(f, self.faces[f].tobytes())
        (ctx.disable_direct if self.filter == "bilinear" else ctx.enable_direct)(_SEAMLESS)
        self.cube.use(0)
        self.prog["env"].value = 0
        self.prog["size"].value = (float(self.shape[1]), float(self.shape[0]))
        return _draw(ctx, self.fbo, self.vao, self.shape)
