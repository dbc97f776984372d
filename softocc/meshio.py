"""Writers of baked meshes with float vertex attributes: binary PLY and glTF 2.0.

trimesh writes glTF vertex colors as 8-bit only, so both formats are written here, from
the specifications (PLY: Greg Turk's format, binary little endian; glTF 2.0 with a
custom ``_IRRADIANCE`` attribute, which trimesh reads back into ``vertex_attributes``).
"""

from __future__ import annotations

import base64
import json
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

MESH_SUFFIXES = (".ply", ".glb", ".gltf")


@dataclass(frozen=True)
class BakedPart:
    """One object's baked mesh: N vertices, M triangles.

    ``positions`` / ``normals`` (N, 3) world units and unit vectors; ``faces`` (M, 3)
    vertex indices, counter-clockwise from the front; ``srgb8`` (N, 3) uint8 tone-mapped
    sRGB color; ``color`` (N, 3) the same tone-mapped color in linear light, float (what
    glTF's COLOR_0 holds: viewers encode it to sRGB themselves); ``irradiance`` (N, 3) the
    linear irradiance, summed over the lights (radiance units x steradians); ``extra``:
    more named (N, 3) linear quantities in the same units (e.g. ``direct`` and
    ``indirect`` after global illumination), written as PLY ``<name>_r/g/b`` and glTF
    ``_<NAME>``."""

    name: str
    positions: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    srgb8: np.ndarray
    color: np.ndarray
    irradiance: np.ndarray
    extra: dict[str, np.ndarray] = field(default_factory=dict)


def write_mesh(path: str | Path, parts: list[BakedPart]) -> Path:
    """Write ``parts`` to ``path`` by its suffix (``MESH_SUFFIXES``): .ply (one mesh, the
    parts concatenated) or .glb / .gltf (one node and mesh per part); returns the path."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise ValueError(f"{path}: a lit mesh is written as {', '.join(MESH_SUFFIXES)}, "
                         f"not {suffix or 'a file without a suffix'}")
    if suffix == ".ply":
        path.write_bytes(ply_bytes(parts))
    else:
        path.write_bytes(gltf_bytes(parts, binary=suffix == ".glb"))
    return path


PLY_FACE = np.dtype([("n", "u1"), ("vertex_indices", "<i4", (3,))])
_PLY_TYPES = {"<f4": "float", "|u1": "uchar"}


def ply_vertex(extra: list[str]) -> np.dtype:
    """The PLY vertex record: x y z, nx ny nz, red green blue alpha, irradiance_r/g/b and
    ``<name>_r/g/b`` for each ``extra`` quantity."""
    floats = [(c, "<f4") for c in ("x", "y", "z", "nx", "ny", "nz")]
    colors = [(c, "u1") for c in ("red", "green", "blue", "alpha")]
    linear = [(f"{q}_{c}", "<f4") for q in ("irradiance", *extra) for c in "rgb"]
    return np.dtype(floats + colors + linear)


def ply_bytes(parts: list[BakedPart]) -> bytes:
    """A binary little-endian PLY of the parts concatenated: per vertex x y z, nx ny nz
    (float), red green blue alpha (uchar, tone-mapped sRGB), irradiance_r/g/b and each
    extra quantity's _r/g/b (float, linear); faces as lists of 3 int indices."""
    names = list(parts[0].extra) if parts else []
    if any(list(p.extra) != names for p in parts):
        raise ValueError("every baked part must carry the same extra quantities")
    vertex = ply_vertex(names)
    v = np.zeros(sum(len(p.positions) for p in parts), vertex)
    f = np.zeros(sum(len(p.faces) for p in parts), PLY_FACE)
    nv = nf = 0
    for p in parts:
        sl, fl = slice(nv, nv + len(p.positions)), slice(nf, nf + len(p.faces))
        for i, c in enumerate("xyz"):
            v[c][sl], v["n" + c][sl] = p.positions[:, i], p.normals[:, i]
        for i, c in enumerate(("red", "green", "blue")):
            v[c][sl] = p.srgb8[:, i]
            for q, values in (("irradiance", p.irradiance), *p.extra.items()):
                v[f"{q}_{'rgb'[i]}"][sl] = values[:, i]
        v["alpha"][sl] = 255
        f["vertex_indices"][fl] = p.faces + nv
        nv, nf = nv + len(p.positions), nf + len(p.faces)
    f["n"] = 3
    props = "".join(f"property {_PLY_TYPES[vertex[k].str]} {k}\n" for k in vertex.names or ())
    header = ("ply\nformat binary_little_endian 1.0\n"
              "comment softocc bake: red/green/blue tone-mapped sRGB, irradiance_r/g/b "
              "linear (summed over the lights)\n"
              f"element vertex {nv}\n{props}element face {nf}\n"
              "property list uchar int vertex_indices\nend_header\n")
    return header.encode("ascii") + v.tobytes() + f.tobytes()


def gltf_bytes(parts: list[BakedPart], binary: bool = True) -> bytes:
    """A glTF 2.0 asset of the parts: one node and mesh each, attributes POSITION,
    NORMAL, COLOR_0 (float VEC3, the linear tone-mapped color) and _IRRADIANCE (float
    VEC3, linear), uint32 indices, and one unlit material (KHR_materials_unlit: viewers
    show the baked color as it is).  ``binary``: a .glb, else .gltf JSON with the buffer
    embedded as a data URI."""
    blob = bytearray()
    views: list[dict] = []
    accessors: list[dict] = []

    def add(data: np.ndarray, kind: str, target: int, bounds: bool = False) -> int:
        data = np.ascontiguousarray(data)
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": data.nbytes,
                      "target": target})
        blob.extend(data.tobytes())
        blob.extend(b"\0" * (-len(blob) % 4))  # every view starts 4-byte aligned
        acc = {"bufferView": len(views) - 1, "componentType": 5126 if data.dtype.kind == "f"
               else 5125, "count": len(data), "type": kind}
        if bounds:  # POSITION must give its bounds
            acc |= {"min": data.min(axis=0).tolist(), "max": data.max(axis=0).tolist()}
        accessors.append(acc)
        return len(accessors) - 1

    meshes = []
    for p in parts:
        attrs = {"POSITION": add(p.positions.astype("<f4"), "VEC3", 34962, bounds=True),
                 "NORMAL": add(p.normals.astype("<f4"), "VEC3", 34962),
                 "COLOR_0": add(p.color.astype("<f4"), "VEC3", 34962),
                 "_IRRADIANCE": add(p.irradiance.astype("<f4"), "VEC3", 34962)}
        attrs |= {f"_{q.upper()}": add(a.astype("<f4"), "VEC3", 34962)
                  for q, a in p.extra.items()}
        index = add(p.faces.astype("<u4").reshape(-1), "SCALAR", 34963)
        meshes.append({"name": p.name, "primitives": [
            {"attributes": attrs, "indices": index, "material": 0, "mode": 4}]})
    buffer: dict = {"byteLength": len(blob)}
    if not binary:
        buffer["uri"] = ("data:application/octet-stream;base64,"
                         + base64.b64encode(bytes(blob)).decode("ascii"))
    doc = {"asset": {"version": "2.0", "generator": "softocc"}, "scene": 0,
           "scenes": [{"nodes": list(range(len(parts)))}],
           "nodes": [{"name": p.name, "mesh": i} for i, p in enumerate(parts)],
           "meshes": meshes,
           "materials": [{"name": "baked", "pbrMetallicRoughness": {
               "baseColorFactor": [1.0, 1.0, 1.0, 1.0], "metallicFactor": 0.0,
               "roughnessFactor": 1.0}, "extensions": {"KHR_materials_unlit": {}}}],
           "extensionsUsed": ["KHR_materials_unlit"],
           "buffers": [buffer], "bufferViews": views, "accessors": accessors}
    text = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    if not binary:
        return text
    text += b" " * (-len(text) % 4)  # chunks are 4-byte aligned: JSON pads with spaces
    chunks = (struct.pack("<II", len(text), 0x4E4F534A) + text
              + struct.pack("<II", len(blob), 0x004E4942) + bytes(blob))
    return struct.pack("<III", 0x46546C67, 2, 12 + len(chunks)) + chunks
