"""The kernels' ABI: the integer layouts the compiled kernels read, and what their codes
mean.  The API side (``softocc.pipeline``) packs into these layouts; nothing here knows
about the API.

- the **packed state** vector (int32, ``NSTATE`` long): ``S_*`` indices, ``ST_*``
  offsets inside a face's stencil block, and the codes of comparison functions, stencil
  operations, cull modes and front faces;
- the **command table** of a batch (int64 rows of ``CMD_WIDTH``): ``OP_*`` opcodes in
  column ``CMD_OP`` and the columns of each opcode's fields, the **mesh table** (a row
  per mesh: its spans of the batch's vertices and triangles) and a clear's ``WHICH_*``
  bits;
- the **workspace** tuple of a draw (``WS_*`` slots, ``NWS`` arrays);
- the **bound-array vector** ``fb`` of ``draw_bound`` (int64, ``NFB`` long: ``FB_*``).

Module constants, not structures: numba folds them into the kernels as literals, so a
named index compiles to the same code as the number it names.
"""

from __future__ import annotations

# ---------------------------------------------------------------------------------------
# The packed state vector (int32 indices).

S_VP = 0  # viewport x, y, w, h: 0..3
S_SCISSOR_ON = 4
S_SC = 5  # scissor x, y, w, h: 5..8
S_COLOR_MASK = 9  # bit 0 = r, 1 = g, 2 = b, 3 = a
S_DEPTH_TEST = 10
S_DEPTH_FUNC = 11
S_DEPTH_MASK = 12
S_STENCIL_TEST = 13
S_FRONT = 14  # func, ref, value mask, write mask, sfail, dpfail, dppass: 14..20
S_BACK = 21  # same for back faces: 21..27
S_CULL = 28
S_FRONT_FACE = 29
S_SAMPLES = 30  # samples per pixel: 1, 2, 4 or 8 (the context's, constant)
NSTATE = 31
# Offsets inside a face's stencil block.
ST_FUNC, ST_REF, ST_MASK, ST_WMASK, ST_SFAIL, ST_DPFAIL, ST_DPPASS = range(7)

# Comparison functions, shared by depth and stencil (GL's glDepthFunc / glStencilFunc).
FUNCS: dict[str, int] = {
    "never": 0,
    "<": 1,
    "==": 2,
    "<=": 3,
    ">": 4,
    "!=": 5,
    ">=": 6,
    "always": 7,
}
STENCIL_OPS: dict[str, int] = {
    "keep": 0,
    "zero": 1,
    "replace": 2,
    "incr": 3,
    "incr_wrap": 4,
    "decr": 5,
    "decr_wrap": 6,
    "invert": 7,
}
CULL_MODES: dict[str | None, int] = {None: 0, "back": 1, "front": 2, "front_and_back": 3}
FRONT_FACES: dict[str, int] = {"ccw": 0, "cw": 1}

# ---------------------------------------------------------------------------------------
# The command table of a batch (int64 rows; raster.execute.run_job reads them).

CMD_OP = 0  # the opcode; the other columns depend on it
OP_DRAW = 0
DRAW_MESH = 1  # row of the mesh table
DRAW_STATE = 2  # row of the packed states
DRAW_MVP = 3  # first matrix
DRAW_MVP_STRIDE = 4  # 0: one matrix shared by the jobs, 1: one per job
DRAW_HAS_MVP = 5  # 0: positions are clip coordinates
DRAW_RGBA = 6  # row of the RGBA8 colors
DRAW_COLORS = 7  # row of the vertex-color spans, -1 none
DRAW_ENABLE = 8  # first job's enable flag, -1 always drawn
OP_CLEAR = 1
CLEAR_STATE = 1  # row of the packed states
CLEAR_WHICH = 2  # WHICH_COLOR | WHICH_DEPTH | WHICH_STENCIL
CLEAR_RGBA = 3  # row of the RGBA8 colors
CLEAR_DEPTH_VALUE = 4  # row of the depth values
CLEAR_STENCIL_VALUE = 5  # the stencil value itself
OP_BEGIN = 2
BEGIN_SLOT = 1  # query slot
BEGIN_RECORD = 2  # record slot, -1 none
BEGIN_WEIGHTS = 3  # first weight image, -1 none
BEGIN_WEIGHT_STRIDE = 4  # 0: one image shared by the jobs, 1: one per job
BEGIN_FORM = 5  # first job's row of form-factor constants (weights in-kernel), -1 none
OP_END = 3
END_SLOT = 1
OP_COND_BEGIN = 4
COND_SLOT = 1
OP_COND_END = 5
OP_ITEMS = 6
ITEMS_SLOT = 1  # item slot
ITEMS_WEIGHTS = 2  # first weight image, -1: weight 1
ITEMS_WEIGHT_STRIDE = 3  # 0: one image shared by the jobs, 1: one per job
CMD_WIDTH = 9

# A clear's ``which`` bits (glClear's mask).
WHICH_COLOR, WHICH_DEPTH, WHICH_STENCIL = 1, 2, 4

# The mesh table: per mesh its vertices v0..v1 and triangles t0..t1 in the batch's arrays.
MESH_V0, MESH_V1, MESH_T0, MESH_T1 = range(4)
MESH_WIDTH = 4

# ---------------------------------------------------------------------------------------
# A draw's workspace (raster.draw.workspace): the slots of its tuple.

WS_CODES = 0  # (N,) int8 outcodes of the vertices
WS_WIN = 1  # (NWIN, N + WIN_EXTRA) float32 window records
WS_POLY = 2  # (MAX_POLY, NATTR) float32: the clipper's polygon
WS_TMP = 3  # (MAX_POLY, NATTR) float32: the clipper's second polygon
WS_ISETUP = 4  # int32 setup chunk, field by field
WS_FSETUP = 5  # float64 setup chunk, field by field
WS_SPANS = 6  # (rows, 2) int64 spans of a triangle
WS_COLORS = 7  # (N + WIN_EXTRA, 4) float32 vertex colors
WS_STAGE = 8  # float32 triangles waiting for batched setup
NWS = 9

# ---------------------------------------------------------------------------------------
# The int64 vector ``fb`` of a context's bound arrays that ``draw_bound`` reads: the
# addresses of depth, stencil, color and the workspace's NWS arrays, then the sizes, then
# a draw's arguments beyond its mesh, matrix and state (addresses and flags).

FB_DEPTH, FB_STENCIL, FB_COLOR = 0, 1, 2
FB_WS = 3  # 3..11: FB_WS + WS_*
FB_H, FB_W, FB_WS_N = 12, 13, 14
FB_HAS_MVP, FB_INTERP, FB_VCOL, FB_VCOL_N, FB_RGBA = 15, 16, 17, 18, 19
FB_RECORD, FB_REC_ON, FB_WEIGHTS, FB_W_ON = 20, 21, 22, 23
FB_SAMPLES = 24  # samples per pixel: depth, stencil and color hold that many planes
NFB = 25

# ---------------------------------------------------------------------------------------
# Sample positions of an N-sample framebuffer, in sixteenths of a pixel from its lower
# left corner (x right, y up): sample s of N at index N - 1 + s.  N = 1: the centre;
# N = 2, 4, 8: the standard D3D / GL positions.  The 4x ones are llvmpipe's
# (glGetMultisamplefv(GL_SAMPLE_POSITION): (0.375, 0.125), (0.875, 0.375), (0.125, 0.625),
# (0.625, 0.875)); llvmpipe has no 2x or 8x.  Every offset is a whole number of 1/256
# pixel steps, so a sample's coverage is exact in the 8-bit subpixel grid.
SAMPLE_COUNTS = (1, 2, 4, 8)
SAMPLE_X16 = (8, 12, 4, 6, 14, 2, 10, 9, 7, 13, 5, 3, 1, 11, 15)
SAMPLE_Y16 = (8, 12, 4, 2, 6, 10, 14, 5, 11, 9, 3, 13, 7, 15, 1)
