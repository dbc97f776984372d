"""Mesh files: .3ds (our reader) and whatever trimesh loads.

``load_mesh_file(path)`` gives a file's meshes as scene ``Object``s (materials, uvs and
textures included) in the z-up world: a y-up file (glTF by specification, OBJ and PLY by
convention: ``FORMAT_UP``; overridable by ``up``) is rotated +y -> +z.  Textures are read
with ``skimage.io.imread`` relative to the file that names them; a missing one is an
error.  A truncated OBJ or PLY is reported as such, with the line or byte where it ends.
Making a whole scene of a model file is ``softocc.scene.model_scene``.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from .model import (
    UP_AXES,
    Material,
    Object,
    SceneError,
    unique_names,
)
from .primitives import Geometry, apply_transform
from .tds import TdsCamera, mesh_objects, read_3ds

# map_Kd options and how many arguments each takes (-o/-s/-t take one to three).
_MTL_MAP_OPTIONS = {"-blendu": 1, "-blendv": 1, "-bm": 1, "-boost": 1, "-cc": 1,
                    "-clamp": 1, "-imfchan": 1, "-mm": 2, "-texres": 1, "-type": 1,
                    "-o": 3, "-s": 3, "-t": 3}


# ---------------------------------------------------------------------------------------
# Textures.


def resolve_asset(name: str, base_dir: Path) -> Path | None:
    """The file ``name`` (relative to ``base_dir`` unless absolute; ``\\`` read as ``/``)
    if it exists, trying a case-insensitive match of the file name (3DS names are often
    upper-case 8.3), else None."""
    cand = Path(name.replace("\\", "/"))
    if not cand.is_absolute():
        cand = base_dir / cand
    if cand.is_file():
        return cand
    if cand.parent.is_dir():
        low = cand.name.lower()
        for f in sorted(cand.parent.iterdir()):
            if f.name.lower() == low and f.is_file():
                return f
    return None


def as_texture(image: object) -> np.ndarray:
    """An image array as an (H, W, 3|4) uint8 texture: gray expands to RGB, 16-bit and
    float images scale to 8 bits."""
    a = np.asarray(image)
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3 or a.shape[2] not in (1, 2, 3, 4) or a.shape[0] < 1 or a.shape[1] < 1:
        raise SceneError(f"a texture must be a 2D gray, RGB or RGBA image, got shape {a.shape}")
    if a.shape[2] in (1, 2):  # gray (+ alpha)
        a = np.concatenate([np.repeat(a[:, :, :1], 3, axis=2), a[:, :, 1:]], axis=2)
    if a.dtype == np.uint8:
        return np.ascontiguousarray(a)
    if a.dtype == bool:
        return a.astype(np.uint8) * 255
    if a.dtype.kind == "f":
        return np.round(np.clip(np.nan_to_num(a), 0.0, 1.0) * 255).astype(np.uint8)
    if a.dtype.kind in "iu":
        hi = 65535 if a.dtype.itemsize >= 2 else 255
        return np.round(np.clip(a, 0, hi) * (255 / hi)).astype(np.uint8)
    raise SceneError(f"unsupported texture pixel type {a.dtype}")


def load_texture(name: str, base_dir: Path, *, path: Path | None = None,
                 key: str | None = None, line: int | None = None) -> tuple[np.ndarray, Path]:
    """Read the texture ``name`` (relative to ``base_dir``) with ``skimage.io.imread``;
    returns (the (H, W, 3|4) uint8 image, the file).  SceneError (placed at ``path`` /
    ``key`` / ``line``, the file that refers to it) when missing or unreadable."""
    f = resolve_asset(name, base_dir)
    if f is None:
        raise SceneError(f"texture file {name!r} not found (relative to {base_dir})",
                         path=path, key=key, line=line)
    import skimage.io

    try:
        img = skimage.io.imread(f)
    except Exception as e:  # image decoders raise many types on bad data
        raise SceneError(f"cannot read texture {str(f)!r}: {type(e).__name__}: {e}",
                         path=path, key=key, line=line) from None
    try:
        return as_texture(img), f
    except SceneError as e:
        raise SceneError(f"texture {str(f)!r}: {e.detail}", path=path, key=key,
                         line=line) from None


# ---------------------------------------------------------------------------------------
# OBJ materials (parsed here: trimesh drops missing textures and emission silently).


def _mtl_numbers(tokens: list[str], n: int) -> list[float] | None:
    try:
        v = [float(x) for x in tokens]
    except ValueError:
        return None
    if len(v) == 1 and n == 3:
        v = v * 3
    return v if len(v) == n and all(math.isfinite(x) for x in v) else None


def _map_file(tokens: list[str]) -> str:
    """The file name of a ``map_Kd`` line after its options."""
    i = 0
    while i < len(tokens) and tokens[i].lower() in _MTL_MAP_OPTIONS:
        n = _MTL_MAP_OPTIONS[tokens[i].lower()]
        i += 1
        taken = 0
        while taken < n and i < len(tokens):
            if n == 3 and taken >= 1 and _mtl_numbers([tokens[i]], 1) is None:
                break  # -o/-s/-t take one to three numbers
            i += 1
            taken += 1
    return " ".join(tokens[i:])


def parse_mtl(path: Path) -> dict[str, Material]:
    """The materials of an MTL file: ``Kd`` -> color, ``Ks`` -> specular, ``Ns`` ->
    shininess (Phong exponent as is), ``Ke`` -> emission, ``map_Kd`` -> texture (read
    relative to the MTL file).  SceneError names the file, line and material."""
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise SceneError(f"cannot read the material file: {e.strerror or e}",
                         path=path) from None
    text = raw.decode("utf-8", errors="replace")
    out: dict[str, Material] = {}
    cur: dict | None = None

    def flush() -> None:
        if cur is None:
            return
        try:
            out[cur["name"]] = Material(**{k: v for k, v in cur.items() if k != "line"})
        except SceneError as e:
            raise SceneError(e.detail, path=path, line=cur["line"],
                             key=f"newmtl {cur['name']}") from None

    for n, line in enumerate(text.splitlines(), 1):
        tok = line.split("#", 1)[0].split()
        if not tok:
            continue
        k = tok[0].lower()
        if k == "newmtl":
            flush()
            name = " ".join(tok[1:]) or f"material{len(out)}"
            cur = {"name": name, "line": n}
            continue
        if cur is None:
            continue
        field = {"kd": "color", "ks": "specular", "ke": "emission"}.get(k)
        if field is not None:
            v = _mtl_numbers(tok[1:], 3)
            if v is None:
                raise SceneError(f"{tok[0]} needs 1 or 3 numbers, got {' '.join(tok[1:])!r}",
                                 path=path, line=n, key=f"newmtl {cur['name']}")
            cur[field] = np.array(v)
        elif k == "ns":
            v = _mtl_numbers(tok[1:], 1)
            if v is None or v[0] < 0:
                raise SceneError(f"Ns needs a number >= 0, got {' '.join(tok[1:])!r}",
                                 path=path, line=n, key=f"newmtl {cur['name']}")
            cur["shininess"] = v[0]
        elif k == "map_kd":
            name = _map_file(tok[1:])
            if not name:
                raise SceneError("map_Kd names no file", path=path, line=n,
                                 key=f"newmtl {cur['name']}")
            cur["texture"], cur["texture_file"] = load_texture(
                name, path.parent, path=path, line=n, key=f"newmtl {cur['name']}")
    flush()
    return out


def _obj_materials(path: Path) -> dict[str, Material]:
    out: dict[str, Material] = {}
    text = path.read_bytes().decode("utf-8", errors="replace")
    for n, line in enumerate(text.splitlines(), 1):
        tok = line.split("#", 1)[0].split(maxsplit=1)
        if len(tok) == 2 and tok[0] == "mtllib":
            f = resolve_asset(tok[1].strip(), path.parent)
            if f is None:
                raise SceneError(f"material library {tok[1].strip()!r} not found", path=path,
                                 line=n, key="mtllib")
            out.update(parse_mtl(f))
    return out


# ---------------------------------------------------------------------------------------
# trimesh formats.


def _rgb(value: object, default: tuple[float, float, float]) -> np.ndarray:
    """An RGB(A) color as trimesh stores it (uint8 or float) as float RGB in [0, 1]."""
    if value is None:
        return np.array(default)
    a = np.asarray(value).reshape(-1)[:3]
    if a.size < 3:
        a = np.resize(a, 3)
    a = a / 255.0 if a.dtype.kind in "iu" else a.astype(np.float64)
    return np.clip(np.nan_to_num(a), 0.0, 1.0)


def _trimesh_material(geom: object, obj_mats: dict[str, Material], fallback: str
                      ) -> Material:
    """The scene Material of a trimesh geometry's visual."""
    visual = getattr(geom, "visual", None)
    mat = getattr(visual, "material", None)
    if mat is not None and getattr(mat, "name", None) in obj_mats:
        return obj_mats[mat.name]
    name = getattr(mat, "name", None) or fallback
    if mat is not None and hasattr(mat, "baseColorFactor"):  # PBRMaterial (glTF)
        tex = getattr(mat, "baseColorTexture", None)
        emission = getattr(mat, "emissiveFactor", None)
        return Material(name=name, color=_rgb(mat.baseColorFactor, (1.0, 1.0, 1.0)),
                        texture=None if tex is None else as_texture(tex),
                        emission=np.zeros(3) if emission is None
                        else np.maximum(np.nan_to_num(np.asarray(emission, float)[:3]), 0))
    if mat is not None and hasattr(mat, "diffuse"):  # SimpleMaterial
        img = getattr(mat, "image", None)
        gloss = getattr(mat, "glossiness", None)
        return Material(name=name, color=_rgb(mat.diffuse, (0.8, 0.8, 0.8)),
                        specular=_rgb(getattr(mat, "specular", None), (0.0, 0.0, 0.0)),
                        shininess=float(gloss) if gloss is not None and gloss >= 0 else 0.0,
                        texture=None if img is None else as_texture(img))
    kind = getattr(visual, "kind", None)
    if kind in ("face", "vertex"):  # per-face / per-vertex colors: their mean
        colors = visual.face_colors if kind == "face" else visual.vertex_colors
        return Material(name=name, color=_rgb(np.asarray(colors)[:, :3].mean(axis=0) / 255.0,
                                              (0.8, 0.8, 0.8)))
    return Material(name=name)


def trimesh_objects(loaded: object, name: str, up: str = "z",
                    obj_mats: dict[str, Material] | None = None,
                    file_name: str | None = None) -> list[Object]:
    """The triangle meshes of a ``trimesh.Scene`` as ``Object``s in world coordinates:
    each geometry node with its node transform applied, then rotated +y -> +z when
    ``up`` is "y"; unnamed nodes and nodes named ``file_name`` are named ``name``;
    materials from the visuals (``obj_mats``: an OBJ's own MTL parse, by name).
    SceneError when there is no triangle mesh."""
    import trimesh

    world = Y_UP if up == "y" else np.eye(4)
    parts = []
    for node in loaded.graph.nodes_geometry:  # type: ignore[attr-defined]
        transform, gname = loaded.graph[node]  # type: ignore[attr-defined]
        geom = loaded.geometry[gname]  # type: ignore[attr-defined]
        if not isinstance(geom, trimesh.Trimesh) or len(geom.faces) == 0:
            continue  # point clouds, paths: nothing to render
        label = str(node)
        if label in (name, file_name) or not label:
            label = name
        parts.append((label, geom, world @ np.asarray(transform, dtype=np.float64)))
    if not parts:
        raise SceneError("no triangle meshes in it (point clouds and lines are not drawn)")
    names = unique_names(p[0] for p in parts)
    objects = []
    for (_, geom, transform), label in zip(parts, names, strict=True):
        material = _trimesh_material(geom, obj_mats or {}, label)
        pos = np.asarray(geom.vertices, dtype=np.float64)
        tri = np.asarray(geom.faces)
        uv = getattr(geom.visual, "uv", None)
        uv = None if uv is None or np.shape(uv) != (len(pos), 2) \
            else np.asarray(uv, dtype=np.float64)
        if material.texture is not None and uv is None:
            material = material.replace(texture=None, texture_file=None)
        obj = Object(label, pos, tri, None, uv, material)
        if not np.allclose(transform, np.eye(4)):
            # Normals are recomputed from the moved triangles (area-weighted, as loaded).
            g = apply_transform(Geometry(obj.positions, obj.triangles, obj.normals,
                                         obj.uvs), transform)
            obj = Object(label, g.positions, g.triangles, None, g.uvs, material)
        objects.append(obj)
    return objects


def _trimesh_objects(path: Path, up: str) -> list[Object]:
    import trimesh

    obj_mats = _obj_materials(path) if path.suffix.lower() == ".obj" else {}
    kwargs = {"split_objects": True} if path.suffix.lower() == ".obj" else {}
    try:
        loaded = trimesh.load(str(path), force="scene", process=False, **kwargs)
    except Exception as e:  # trimesh raises many types on malformed or unknown input
        raise truncation(path, loaded=False) or SceneError(
            f"cannot load the mesh file: {type(e).__name__}: {e}", path=path) from None
    # trimesh's text readers stop quietly where a file ends early.
    cut = truncation(path, loaded=True)
    if cut is not None:
        raise cut
    try:
        return trimesh_objects(loaded, path.stem, up, obj_mats, path.name)
    except SceneError as e:
        raise SceneError(e.detail, path=path) from None  # the detail names the object


# ---------------------------------------------------------------------------------------
# Truncated files: trimesh's OBJ and ASCII PLY readers return what they read so far, its
# binary PLY reader only says "unexpected length".

# PLY property types and their numpy codes.
_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
              "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
              "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4",
              "double": "f8", "float64": "f8"}
# OBJ statements and the fewest values a complete one has.
_OBJ_MIN_VALUES = {"v": 3, "vn": 3, "vt": 1, "f": 3, "l": 2}
_OBJ_REF = re.compile(r"-?\d+(?:/-?\d*(?:/-?\d+)?)?")
# Bytes read to judge whether a file is complete: an OBJ's last line, a PLY's header.
_PEEK = 1 << 16


def truncation(path: Path, loaded: bool) -> SceneError | None:
    """A SceneError saying where the OBJ or PLY file ``path`` ends early (line, or byte
    offset for binary PLY), or None when it looks complete (or is another format).
    ``loaded``: trimesh read the file, so a binary PLY (whose length trimesh checks)
    need not be walked."""
    suffix = path.suffix.lower()
    if suffix not in (".obj", ".ply"):
        return None
    try:
        with path.open("rb") as f:
            if suffix == ".obj":
                f.seek(max(0, path.stat().st_size - _PEEK))
            peek = f.read(_PEEK)
        found = _obj_end(path, peek) if suffix == ".obj" else _ply_end(path, peek, loaded)
    except OSError:
        return None  # the loader reports unreadable files
    if found is None:
        return None
    detail, line, offset = found
    return SceneError(f"the file is truncated: {detail}", path=path, line=line, offset=offset)


def _obj_end(path: Path, tail: bytes) -> tuple[str, int, None] | None:
    """(what is cut, line, None) when the last statement of the OBJ file ``path``, whose
    last bytes are ``tail``, is incomplete."""
    body = tail.rstrip()
    start = body.rfind(b"\n") + 1
    text = body[start:].decode("utf-8", errors="replace")
    tok = text.split("#", 1)[0].split()
    if not tok or tok[0] not in _OBJ_MIN_VALUES:
        return None
    values = tok[1:]
    if tok[0] in ("f", "l"):
        ok = all(_OBJ_REF.fullmatch(v) and not v.endswith("/") for v in values)
    else:
        ok = all(_is_number(v) for v in values)
    if ok and len(values) >= _OBJ_MIN_VALUES[tok[0]]:
        return None
    line = path.read_bytes().rstrip().count(b"\n") + 1  # only a cut file counts its lines
    return f"it ends in the incomplete statement {text.strip()!r}", line, None


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _ply_header(raw: bytes) -> tuple[str, list[tuple[str, int, list]], int] | None:
    """(format, [(element, count, [(list count type or None, value type)])], offset of the
    data) of a PLY file, or None when the header is not one (trimesh says what is wrong)."""
    end = raw.find(b"end_header")
    nl = raw.find(b"\n", end)
    if end < 0 or nl < 0:
        return None
    fmt, elements = None, []
    try:
        for line in raw[:nl].decode("ascii", errors="replace").splitlines():
            tok = line.split()
            if tok[:1] == ["format"]:
                fmt = tok[1]
            elif tok[:1] == ["element"]:
                elements.append((tok[1], int(tok[2]), []))
            elif tok[:1] == ["property"] and elements:
                count, value = (tok[2], tok[3]) if tok[1] == "list" else (None, tok[1])
                if value not in _PLY_TYPES or (count is not None and count not in _PLY_TYPES):
                    return None
                elements[-1][2].append((count, value))
    except (IndexError, ValueError):
        return None
    return (fmt, elements, nl + 1) if fmt else None


def _ply_end(path: Path, head: bytes, loaded: bool
             ) -> tuple[str, int | None, int | None] | None:
    """(where the data of the PLY file ``path``, whose first bytes are ``head``, ends
    early, line, byte offset), or None."""
    header = _ply_header(head)
    if header is None:
        return None
    fmt, elements, start = header
    binary = fmt in ("binary_little_endian", "binary_big_endian")
    if fmt != "ascii" and (loaded or not binary):
        return None
    raw = path.read_bytes()
    declared = ", ".join(f"{n} {name}" for name, n, _ in elements)
    if fmt == "ascii":
        rows = [r for r in raw[start:].split(b"\n") if r.strip()]
        k = 0  # rows before the current element
        for name, count, props in elements:
            have = min(max(len(rows) - k, 0), count)
            last = k + have == len(rows)
            whole = have == 0 or not last or _ply_row_complete(rows[k + have - 1].split(),
                                                                props)
            if have < count or not whole:
                at = have + 1 if whole else have  # 1-based: the first row missing or cut
                return (f"the header declares {declared} rows, the data ends in {name} row "
                        f"{at} of {count}", raw.rstrip().count(b"\n") + 1, None)
            k += count
        return None
    order = "<" if fmt == "binary_little_endian" else ">"
    pos = start
    for name, count, props in elements:
        i = _ply_binary_rows(raw, pos, count, props, order)
        if isinstance(i, tuple):
            at, where = i
            return (f"the header declares {declared} rows, the data ends in {name} row "
                    f"{at + 1} of {count} (the file has {len(raw)} bytes)", None, where)
        pos = i
    return None


def _ply_row_complete(tokens: list[bytes], props: list) -> bool:
    k = 0
    for count, _ in props:
        if count is None:
            k += 1
        else:
            try:
                k += 1 + int(tokens[k])
            except (IndexError, ValueError):
                return False
    return len(tokens) >= k


def _ply_binary_rows(raw: bytes, pos: int, count: int, props: list, order: str
                     ) -> int | tuple[int, int]:
    """The offset after ``count`` binary rows of ``props`` from ``pos``, or (the row the
    data ends in, its offset) when it ends first."""
    size = {t: np.dtype(order + _PLY_TYPES[t]).itemsize for _, t in props}
    size.update({c: np.dtype(order + _PLY_TYPES[c]).itemsize for c, _ in props if c})
    if all(c is None for c, _ in props):
        row = sum(size[t] for _, t in props)
        if pos + count * row <= len(raw):
            return pos + count * row
        at = (len(raw) - pos) // row
        return at, pos + at * row
    for i in range(count):  # rows with lists: walked one by one (only on a failed load)
        row_start = pos
        for c, t in props:
            if c is not None:
                if pos + size[c] > len(raw):
                    return i, row_start
                n = int(np.frombuffer(raw, order + _PLY_TYPES[c], 1, pos)[0])
                pos += size[c] + n * size[t]
            else:
                pos += size[t]
        if pos > len(raw):
            return i, row_start
    return pos


# ---------------------------------------------------------------------------------------
# Up axes.

# The up axis assumed for a format's files (the world is z-up): glTF is y-up by
# specification; OBJ and PLY are y-up by convention (Blender's and Maya's OBJ export, the
# Stanford scans); .3ds, STL (CAD, 3D printing) and every other format are taken as z-up.
FORMAT_UP = {".glb": "y", ".gltf": "y", ".obj": "y", ".ply": "y"}

# y-up -> z-up: +90 degrees about x, so +y becomes +z and +z (glTF's front) becomes -y.
# A rotation: handedness, windings and normals are kept.
Y_UP = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, 0.0],
                 [0.0, 0.0, 0.0, 1.0]])


def model_up(path: str | Path | None, up: str | None = None) -> str:
    """The up axis ("y" or "z") of the coordinates in model file ``path``: ``up`` when
    given, else its format's (``FORMAT_UP``; "z" for other formats and for no file).
    SceneError for any other value."""
    if up is None:
        return FORMAT_UP.get(Path(path).suffix.lower(), "z") if path is not None else "z"
    if up not in UP_AXES:
        raise SceneError(f"up must be one of {list(UP_AXES)}, got {up!r}", path=path,
                         key="up")
    return up


def _y_up_object(o: Object) -> Object:
    """A y-up object rotated into the world, its own normals (smoothing groups) kept."""
    g = apply_transform(Geometry(o.positions, o.triangles, o.normals, o.uvs), Y_UP)
    return g.to_object(o.name, o.material, o.two_sided)


# ---------------------------------------------------------------------------------------
# Any mesh file; model files as scenes.


def load_mesh_file(path: str | Path, up: str | None = None
                   ) -> tuple[list[Object], TdsCamera | None]:
    """The meshes of a model file as ``Object``s (world coordinates: as stored in the
    file's length unit, rotated +y -> +z when its up axis is y — ``up``, default
    ``model_up(path)``; normals area-weighted or by .3ds smoothing groups, uvs, materials
    with textures loaded), and the first .3ds camera in the file's own coordinates
    (``camera_from_tds`` rotates it; None for other formats).  ``.3ds`` is read by
    ``softocc.scene.tds``, anything else by trimesh (OBJ + MTL, PLY, STL, OFF, GLB/glTF,
    ...).  SceneError names the file and what is wrong (a truncated OBJ or PLY: where it
    ends)."""
    path = Path(path)
    up = model_up(path, up)
    if not path.is_file():
        raise SceneError("file not found", path=path)
    if path.suffix.lower() != ".3ds":
        return _trimesh_objects(path, up), None
    tds = read_3ds(path)
    textures: dict[str, np.ndarray] = {}
    files: dict[str, Path] = {}
    for m in tds.materials.values():
        if m.texture:
            textures[m.name], files[m.name] = load_texture(
                m.texture, path.parent, path=path, key=f"material {m.name!r}")
    objects = mesh_objects(tds, textures, files)
    if not objects:
        raise SceneError("the file holds no triangle meshes", path=path)
    if up == "y":
        objects = [_y_up_object(o) for o in objects]
    return objects, (tds.cameras[0] if tds.cameras else None)
