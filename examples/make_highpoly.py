"""The meshes of examples/highpoly.toml: a high-poly "sculpt" and the low-poly mesh it is
baked onto, generated here because the repository ships no model files.

    python examples/make_highpoly.py [--high-segments 320] [--low-segments 48] [--out DIR]

high  a sphere of radius 1 displaced along its normal by the analytic height
      h(d) = A cos(K d_x) cos(K d_y) cos(K d_z) (d the unit direction, A = 0.05, K = 9),
      a uv sphere of 320 x 320 segments (204 160 triangles), with its exact normals
      n ~ d - grad_s h / (1 + h) (grad_s: the gradient on the unit sphere): what a
      sculpt of bumps and dents looks like, and a surface whose every normal is known.
low   cltex's uv sphere of radius 1 with 48 x 24 segments (2 208 triangles) and its
      uvs (the 2:1 layout of ``cltex.mesh_primitives.uv_sphere``).

Both at the origin, written through trimesh: the high one as binary PLY (positions and
normals; 5 MB, read 4x faster than the same mesh as OBJ text), the low one as OBJ
(positions, normals, uvs). ``height(d)``, ``normal(d)`` are the float64 truth tests and the study use.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

AMPLITUDE = 0.05
WAVES = 9.0


def height(d):
    """h(d) for unit directions d (..., 3)."""
    d = np.asarray(d, np.float64)
    return AMPLITUDE * np.prod(np.cos(WAVES * d), axis=-1)


def surface(d):
    """The high surface's point (1 + h(d)) d."""
    d = np.asarray(d, np.float64)
    return (1.0 + height(d))[..., None] * d


def normal(d):
    """The exact unit normal of the displaced sphere at direction d."""
    d = np.asarray(d, np.float64)
    c, s = np.cos(WAVES * d), np.sin(WAVES * d)
    g = -AMPLITUDE * WAVES * np.stack([s[..., 0] * c[..., 1] * c[..., 2],
                                       c[..., 0] * s[..., 1] * c[..., 2],
                                       c[..., 0] * c[..., 1] * s[..., 2]], -1)
    gt = g - np.sum(g * d, -1, keepdims=True) * d
    n = d - gt / (1.0 + height(d))[..., None]
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def meshes(high_segments: int = 320, low_segments: int = 48):
    """(high, low) as trimesh.Trimesh objects."""
    import trimesh
    from trimesh.visual import TextureVisuals

    from cltex.mesh import uv_sphere

    hs = uv_sphere(1.0, high_segments, high_segments)
    d = hs.vertices / np.linalg.norm(hs.vertices, axis=1, keepdims=True)
    high = trimesh.Trimesh(surface(d), hs.faces, vertex_normals=normal(d), process=False)
    ls = uv_sphere(1.0, low_segments, low_segments // 2)
    low = trimesh.Trimesh(ls.vertices, ls.faces, vertex_normals=ls.normals,
                          visual=TextureVisuals(uv=ls.uv), process=False)
    return high, low


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--high-segments", type=int, default=320)
    ap.add_argument("--low-segments", type=int, default=48)
    ap.add_argument("--out", default=str(Path(__file__).parent / "meshes"))
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    high, low = meshes(a.high_segments, a.low_segments)
    for name, m in (("sphere_high.ply", high), ("sphere_low.obj", low)):
        m.export(out / name, **({"include_normals": True} if name.endswith(".obj") else {}))
        print(f"{out / name}: {len(m.faces)} triangles")


if __name__ == "__main__":
    main()
