"""Unit meshes (OBJ files) from which scene geometry is assembled by scaling.

pybullet keeps every mesh made from vertex lists, and every distinct mesh file, for the life of the
process, so building a scene per episode from fresh meshes leaks memory. Scenes are therefore made
of a bounded family of unit meshes, one file per (shape, texture repeats) combination, each
instanced with a `meshScale`: a box [0, 1]^3 (four sides and the top) and a horizontal quad
[0, 1]^2 at z = 0, facing up or down. Texture coordinates run from 0 to the number of repeats along
each axis and every face is split into one sub-quad per repeat, which also keeps triangles small.
Files live in a per-process temporary directory, removed at exit.
"""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile

from vo_model.files import atomic_write

_MAX_REPEATS = 32
_state: dict[str, object] = {}


def _directory() -> str:
    pid = os.getpid()
    if _state.get("pid") != pid:
        # a forked child gets its own directory: the parent may remove its copy on exit
        path = tempfile.mkdtemp(prefix="sims_meshes_")
        _state.update(pid=pid, dir=path)
        atexit.register(_cleanup, pid, path)
    return str(_state["dir"])


def _cleanup(pid: int, path: str) -> None:
    if os.getpid() == pid:
        shutil.rmtree(path, ignore_errors=True)


def _clamp(n: int) -> int:
    return max(1, min(int(n), _MAX_REPEATS))


class _Obj:
    def __init__(self) -> None:
        self.v: list[str] = []
        self.vt: list[str] = []
        self.vn: list[str] = []
        self.f: list[str] = []

    def face(self, origin, du, dv, normal, nu: int, nv: int) -> None:
        """Parallelogram origin + a du + b dv (a, b in [0, 1]), counter-clockwise seen from the side
        `normal` points to, split into nu x nv sub-quads with UVs (a nu, b nv)."""
        self.vn.append("vn %g %g %g" % normal)
        n_idx = len(self.vn)
        for i in range(nu):
            for j in range(nv):
                corners = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)]
                base = len(self.v) + 1
                for a, b in corners:
                    p = [origin[k] + du[k] * a / nu + dv[k] * b / nv for k in range(3)]
                    self.v.append("v %.6f %.6f %.6f" % tuple(p))
                    self.vt.append("vt %d %d" % (a, b))
                ids = [f"{base + k}/{base + k}/{n_idx}" for k in range(4)]
                self.f.append(f"f {ids[0]} {ids[1]} {ids[2]}")
                self.f.append(f"f {ids[0]} {ids[2]} {ids[3]}")

    def text(self) -> str:
        return "\n".join(self.v + self.vt + self.vn + self.f) + "\n"


def _write(name: str, obj: _Obj) -> str:
    path = os.path.join(_directory(), name)
    if not os.path.exists(path):
        atomic_write(path, obj.text(), encoding="ascii")  # worker processes may race on one cache
    return path


def unit_box(nx: int, ny: int, nz: int) -> str:
    """Path of the box [0, 1]^3 without its bottom; the texture repeats nx times along x, ny along
    y and nz along z on each face that spans those axes."""
    nx, ny, nz = _clamp(nx), _clamp(ny), _clamp(nz)
    name = f"box_{nx}_{ny}_{nz}.obj"
    path = os.path.join(_directory(), name)
    if os.path.exists(path):
        return path
    obj = _Obj()
    obj.face((0, 0, 0), (1, 0, 0), (0, 0, 1), (0, -1, 0), nx, nz)
    obj.face((1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 0, 0), ny, nz)
    obj.face((1, 1, 0), (-1, 0, 0), (0, 0, 1), (0, 1, 0), nx, nz)
    obj.face((0, 1, 0), (0, -1, 0), (0, 0, 1), (-1, 0, 0), ny, nz)
    obj.face((0, 0, 1), (1, 0, 0), (0, 1, 0), (0, 0, 1), nx, ny)
    return _write(name, obj)


def unit_quad(nx: int, ny: int, up: bool = True) -> str:
    """Path of the horizontal square [0, 1]^2 at z = 0, facing +z (`up`) or -z; the texture
    repeats nx times along x and ny times along y."""
    nx, ny = _clamp(nx), _clamp(ny)
    name = f"quad_{'up' if up else 'down'}_{nx}_{ny}.obj"
    path = os.path.join(_directory(), name)
    if os.path.exists(path):
        return path
    obj = _Obj()
    if up:
        obj.face((0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1), nx, ny)
    else:
        obj.face((0, 0, 0), (0, 1, 0), (1, 0, 0), (0, 0, -1), ny, nx)
    return _write(name, obj)


def repeats(length: float, tile: float) -> int:
    """Texture repeats that make one repeat cover about `tile` metres of `length` metres."""
    return _clamp(round(length / tile))
