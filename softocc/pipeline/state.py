"""The one description of GL fragment state that both backends share.

State is kept as a small Python object with validated setters; ``pack()`` turns it into
the int32 vector the compiled kernels read (its layout is the kernels' ABI,
``softocc.raster.abi``), so a draw carries a snapshot of exactly the state it ran under.
Names are GL's, spelled as plain strings (moderngl style).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# The kernels' ABI: the codes packed here, and the packed layout, which the adapters read
# through these names (they do not import the kernels' package).
from ..raster.abi import (  # noqa: F401
    CULL_MODES,
    FRONT_FACES,
    FUNCS,
    NSTATE,
    S_BACK,
    S_COLOR_MASK,
    S_CULL,
    S_DEPTH_FUNC,
    S_DEPTH_MASK,
    S_DEPTH_TEST,
    S_FRONT,
    S_FRONT_FACE,
    S_SAMPLES,
    S_SC,
    S_SCISSOR_ON,
    S_STENCIL_TEST,
    S_VP,
    SAMPLE_COUNTS,
    SAMPLE_X16,
    SAMPLE_Y16,
    ST_DPFAIL,
    ST_DPPASS,
    ST_FUNC,
    ST_MASK,
    ST_REF,
    ST_SFAIL,
    ST_WMASK,
    STENCIL_OPS,
)

FUNC_ALIASES: dict[str, str] = {
    "less": "<",
    "equal": "==",
    "lequal": "<=",
    "greater": ">",
    "notequal": "!=",
    "gequal": ">=",
}
FACES = ("front", "back", "front_and_back")


def check_samples(samples: object) -> int:
    """Validate a framebuffer's sample count (1, 2, 4 or 8) and return it as an int."""
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) \
            or int(samples) not in SAMPLE_COUNTS:
        raise ValueError(f"samples must be one of {SAMPLE_COUNTS}, got {samples!r}")
    return int(samples)


def sample_positions(samples: int) -> np.ndarray:
    """The (samples, 2) float64 positions (x, y) in the pixel, from its lower left corner
    (x right, y up), of a ``samples``-sample framebuffer: sample i is row i (and bit i of
    GL's sample mask).  1: the centre; 2, 4, 8: the standard D3D / GL positions (4: Mesa
    llvmpipe's, as glGetMultisamplefv(GL_SAMPLE_POSITION) reports them)."""
    n = check_samples(samples)
    return np.array([(SAMPLE_X16[n - 1 + i] / 16, SAMPLE_Y16[n - 1 + i] / 16)
                     for i in range(n)])

# Largest framebuffer side: GL_MAX_VIEWPORT_DIMS / GL_MAX_RENDERBUFFER_SIZE on llvmpipe.
MAX_SIZE = 16384
# GL_VIEWPORT_BOUNDS_RANGE on llvmpipe.
VIEWPORT_MIN, VIEWPORT_MAX = -32768, 32767

# Packed vectors by value, shared by every context (never written after creation), and
# remembered transitions between them: (id of the vector, field, new value) -> vector.
_PACKED: dict[tuple, np.ndarray] = {}
_CACHED_IDS: set[int] = set()
_TRANSITIONS: dict[tuple, np.ndarray] = {}


def func_code(name: str, what: str) -> int:
    """Return the kernel code of a comparison function name; ValueError if unknown."""
    if not isinstance(name, str):
        raise ValueError(f"{what} must be a string such as '<' or 'always', not {name!r}")
    key = FUNC_ALIASES.get(name.lower(), name.lower())
    if key not in FUNCS:
        raise ValueError(f"unknown {what} {name!r}; expected one of {sorted(FUNCS)}")
    return FUNCS[key]


def op_code(name: str) -> int:
    """Return the kernel code of a stencil operation name; ValueError if unknown."""
    if not isinstance(name, str) or name.lower() not in STENCIL_OPS:
        raise ValueError(f"unknown stencil op {name!r}; expected one of {list(STENCIL_OPS)}")
    return STENCIL_OPS[name.lower()]


def check_rect(value: object, what: str) -> tuple[int, int, int, int]:
    """Validate an (x, y, w, h) rectangle of integers; w, h >= 0 (GL: INVALID_VALUE otherwise)."""
    try:
        items = tuple(value)  # type: ignore[arg-type]
    except TypeError:
        raise ValueError(f"{what} must be (x, y, w, h), not {value!r}") from None
    if len(items) != 4:
        raise ValueError(f"{what} must have 4 integers (x, y, w, h), got {len(items)}")
    out = []
    for v in items:
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise ValueError(f"{what} must hold integers, got {v!r}")
        out.append(int(v))
    x, y, w, h = out
    if w < 0 or h < 0:
        raise ValueError(f"{what} width and height must be >= 0, got {w}x{h}")
    if max(abs(x), abs(y), w, h) > 4 * MAX_SIZE:
        raise ValueError(f"{what} {tuple(out)} is out of range (|values| <= {4 * MAX_SIZE})")
    return x, y, w, h


def set_field(state: GLState, name: str, value: object) -> None:
    """``state.name = value`` (GLState.__setattr__): store, and find the packed vector of
    the new state among the remembered transitions from the current one."""
    d = state.__dict__
    old = d.get("_packed")
    d[name] = value  # a plain dataclass: the same as object.__setattr__, quicker
    if name[0] == "_":  # _packed, _pending: the cache itself
        return
    if old is None:
        d["_pending"] = None
        return
    # Transitions are recorded only from cached vectors, which live for the whole
    # process; ``old`` is alive, so a transition keyed by its id starts from it.
    pending = (id(old), name, value)
    try:
        nxt = _TRANSITIONS.get(pending)
    except TypeError:  # an unhashable value: no shortcut
        nxt = pending = None
    d["_packed"] = nxt
    d["_pending"] = pending if nxt is None and id(old) in _CACHED_IDS else None


def flag_setter(name: str):
    """The setter of a context's boolean state property ``name`` (depth_test, depth_mask,
    stencil_test): ``ctx._state.name = bool(value)``, with set_field's work inline (one
    Python call per set, not two: the plain API toggles depth writes twice per query)."""

    def setter(ctx, value: bool) -> None:
        v = value if value is True or value is False else bool(value)
        d = ctx._state.__dict__
        old = d["_packed"]
        d[name] = v
        if old is None:
            d["_pending"] = None
            return
        pending = (id(old), name, v)
        nxt = _TRANSITIONS.get(pending)
        d["_packed"] = nxt
        d["_pending"] = pending if nxt is None and id(old) in _CACHED_IDS else None

    setter.__name__ = name
    return setter


@dataclass
class StencilFace:
    """Stencil state of one face (glStencilFuncSeparate / glStencilOpSeparate / mask)."""

    func: str = "always"
    ref: int = 0
    mask: int = 0xFF
    write_mask: int = 0xFF
    sfail: str = "keep"
    dpfail: str = "keep"
    dppass: str = "keep"

    def __setattr__(self, name: str, value: object) -> None:
        object.__setattr__(self, name, value)
        parent = self.__dict__.get("_parent")
        if parent is not None:
            object.__setattr__(parent, "_packed", None)
            object.__setattr__(parent, "_pending", None)

    def describe(self) -> dict:
        """Return this face's state as plain values."""
        return {k: v for k, v in vars(self).items() if not k.startswith("_")}

    def pack(self) -> list[int]:
        """Return the 7 ints of this face's block in the packed state vector."""
        # GL clamps the reference to [0, 2^bits - 1] when it is used.
        ref = min(max(self.ref, 0), 0xFF)
        return [
            func_code(self.func, "stencil func"),
            ref,
            self.mask & 0xFF,
            self.write_mask & 0xFF,
            op_code(self.sfail),
            op_code(self.dpfail),
            op_code(self.dppass),
        ]


@dataclass
class GLState:
    """GL fragment state as an occlusion-query user touches it (not a shader VM)."""

    width: int
    height: int
    viewport: tuple[int, int, int, int] = (0, 0, 0, 0)
    scissor: tuple[int, int, int, int] | None = None
    color_mask: tuple[bool, bool, bool, bool] = (True, True, True, True)
    depth_test: bool = False
    depth_func: str = "<"
    depth_mask: bool = True
    stencil_test: bool = False
    front: StencilFace = field(default_factory=StencilFace)
    back: StencilFace = field(default_factory=StencilFace)
    cull_face: str | None = None
    front_face: str = "ccw"
    samples: int = 1  # samples per pixel, the framebuffer's (fixed for a context)

    def __post_init__(self) -> None:
        if self.viewport == (0, 0, 0, 0):
            self.viewport = (0, 0, self.width, self.height)
        self.front._parent = self
        self.back._parent = self
        d = self.__dict__
        d["_packed"] = d["_pending"] = None

    # A change invalidates the packed vector; toggling between states already seen (depth
    # writes on for occluders, off for the light, per query) follows a remembered
    # transition between cached vectors instead of packing again.
    __setattr__ = set_field

    def copy(self) -> GLState:
        """Return an independent copy (the packed-vector cache is shared, never written)."""
        fields = {k: v for k, v in vars(self).items() if not k.startswith("_")}
        fields["front"] = StencilFace(**self.front.describe())
        fields["back"] = StencilFace(**self.back.describe())
        return GLState(**fields)

    def faces(self, face: str) -> list[StencilFace]:
        """Return the stencil face blocks that ``face`` names."""
        if face == "front":
            return [self.front]
        if face == "back":
            return [self.back]
        if face == "front_and_back":
            return [self.front, self.back]
        raise ValueError(f"unknown face {face!r}; expected one of {FACES}")

    def pack(self) -> np.ndarray:
        """Return the (NSTATE,) int32 vector the kernels read (cached until a change; do
        not modify it)."""
        packed = self.__dict__.get("_packed")
        if packed is None:
            packed = self._pack()
            self._packed = packed
            pending = self.__dict__.get("_pending")
            if pending is not None and id(packed) in _CACHED_IDS and len(_TRANSITIONS) < 65536:
                _TRANSITIONS[pending] = packed
            self._pending = None
        return packed

    def _pack(self) -> np.ndarray:
        f, b = self.front, self.back
        key = (self.viewport, self.scissor, self.color_mask, self.depth_test, self.depth_func,
               self.depth_mask, self.stencil_test, f.func, f.ref, f.mask, f.write_mask, f.sfail,
               f.dpfail, f.dppass, b.func, b.ref, b.mask, b.write_mask, b.sfail, b.dpfail,
               b.dppass, self.cull_face, self.front_face, self.samples)
        # Toggling state back and forth (depth writes on for occluders, off for the light)
        # reuses the vectors already made; nothing writes to them, so commands keep them.
        packed = _PACKED.get(key)
        if packed is None:
            sc = self.scissor
            vx, vy, vw, vh = self.viewport
            packed = np.array([
                # glViewport clamps x, y to GL_VIEWPORT_BOUNDS_RANGE and w, h to
                # GL_MAX_VIEWPORT_DIMS (llvmpipe's values).
                min(max(vx, VIEWPORT_MIN), VIEWPORT_MAX),
                min(max(vy, VIEWPORT_MIN), VIEWPORT_MAX),
                min(vw, MAX_SIZE),
                min(vh, MAX_SIZE),
                0 if sc is None else 1,
                *((0, 0, 0, 0) if sc is None else sc),
                sum(1 << i for i, on in enumerate(self.color_mask) if on),
                int(self.depth_test),
                func_code(self.depth_func, "depth func"),
                int(self.depth_mask),
                int(self.stencil_test),
                *f.pack(),
                *b.pack(),
                CULL_MODES[self.cull_face],
                FRONT_FACES[self.front_face],
                self.samples,
            ], dtype=np.int32)
            if len(_PACKED) < 4096:
                _PACKED[key] = packed  # cached vectors live for the whole process
                _CACHED_IDS.add(id(packed))
        return packed

    def describe(self) -> dict:
        """Return the state as plain JSON-able values (for the query log)."""
        return {
            "viewport": list(self.viewport),
            "scissor": None if self.scissor is None else list(self.scissor),
            "color_mask": list(self.color_mask),
            "depth_test": self.depth_test,
            "depth_func": self.depth_func,
            "depth_mask": self.depth_mask,
            "stencil_test": self.stencil_test,
            "stencil_front": self.front.describe(),
            "stencil_back": self.back.describe(),
            "cull_face": self.cull_face,
            "front_face": self.front_face,
        }
