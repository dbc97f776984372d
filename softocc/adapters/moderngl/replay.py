"""Batches on real GL: the command list compiled once into one Python function per batch.

A batch's jobs differ only in their per-job matrices, enables and weights, so everything
else is worked out once per batch, not once per command per job (which had cost several
times the driver's own work on llvmpipe): ``_compile`` writes straight-line Python for the
command list (each draw's vertex array, program and per-job matrix bytes bound as names),
tracks GL state at run time as an id among the batch's few distinct states and changes it
only before a draw or clear that runs and needs another, issues only the GL queries that
some draw of the job can reach (``live_slots``: the others count 0), and restores the
framebuffer before a job only when it could see what the job before it wrote
(``restore_needs``): a job starts from the context's framebuffer, so a buffer that jobs
write must be restored, by a blit from a saved copy, unless every job wholly clears it
before anything reads it (the per-vertex queries' depth clear); then the framebuffer is
saved before the batch and restored after it only.  Query results are read once, after
the last job (llvmpipe then rasterizes the jobs in as few flushes as its scenes allow).
"""


from __future__ import annotations

import contextlib
import ctypes
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import numpy as np

from ...pipeline.context import to_unorm8
from ...pipeline.items import histogram
from ...pipeline.state import (
    S_COLOR_MASK,
    S_DEPTH_MASK,
    S_DEPTH_TEST,
    S_FRONT,
    S_SC,
    S_SCISSOR_ON,
    S_STENCIL_TEST,
    ST_WMASK,
)

if TYPE_CHECKING:
    from ...pipeline.batch import Batch

# The packed fields a glClear reads (the front stencil write mask is the one it uses).
CLEAR_FIELDS_UNSCISSORED = (S_SCISSOR_ON, S_COLOR_MASK, S_DEPTH_MASK, S_FRONT + ST_WMASK)
CLEAR_FIELDS = (*CLEAR_FIELDS_UNSCISSORED, S_SC, S_SC + 1, S_SC + 2, S_SC + 3)


def restore_needs(commands: list) -> tuple[bool, bool]:
    """(whether any command may write the color, depth or stencil buffer; whether a job
    can see what an earlier job wrote): the second is False when every buffer that is
    written is first touched, in the command list, by a clear of the whole buffer (no
    scissor, full write mask, no conditional render), so each job overwrites it before
    reading it.  Conservative: a draw with depth or stencil testing on reads that buffer,
    a draw with any color channel on writes color, an items command reads it."""
    written = {"color": False, "depth": False, "stencil": False}
    first: dict[str, bool] = {}  # buffer -> its first access is a whole clear
    cond = False

    def touch(buf: str, write: bool, whole: bool = False) -> None:
        written[buf] |= write
        first.setdefault(buf, whole)

    for cmd in commands:
        kind = cmd[0]
        if kind == "condition":
            cond = cmd[1] is not None
        elif kind == "items":
            touch("color", False)
        elif kind == "clear":
            _, s, rgba, depth, stencil = cmd
            whole = not s[S_SCISSOR_ON] and not cond
            if rgba is not None and s[S_COLOR_MASK]:
                touch("color", True, whole and s[S_COLOR_MASK] == 0xF)
            if depth is not None and s[S_DEPTH_MASK]:
                touch("depth", True, whole)
            if stencil is not None and s[S_FRONT + ST_WMASK] & 0xFF:
                touch("stencil", True, whole and s[S_FRONT + ST_WMASK] & 0xFF == 0xFF)
        elif kind == "draw" and cmd[1].n_triangles:
            s = cmd[5]
            if s[S_COLOR_MASK]:
                touch("color", True)
            if s[S_DEPTH_TEST]:
                touch("depth", bool(s[S_DEPTH_MASK]))
            if s[S_STENCIL_TEST]:
                touch("stencil", True)
    writes = any(written.values())
    return writes, any(w and not first.get(b, False) for b, w in written.items())


def live_slots(batch: Any) -> np.ndarray:
    """(J, slots) bool: the GL queries a batch must issue.  A plain (not recording, not
    weighted) query that no conditional render reads counts 0 in every job that enables
    none of the draws between its begin and its end, with no GL query at all."""
    J, S = batch.jobs, len(batch.slots)
    live = np.ones((J, S), dtype=bool)
    conditions = {cmd[2] for cmd in batch.commands if cmd[0] == "condition" and cmd[1]}
    inside: dict[int, np.ndarray] = {}  # open slot -> jobs that draw in it so far
    for cmd in batch.commands:
        kind = cmd[0]
        if kind == "begin":
            q, k = cmd[1], cmd[2]
            if not (q.record or q.weights is not None or k in conditions):
                inside[k] = np.zeros(J, dtype=bool)
        elif kind == "end" and cmd[2] in inside:
            live[:, cmd[2]] = inside.pop(cmd[2])
        elif kind == "draw" and cmd[1].n_triangles:
            for on in inside.values():
                on |= True if cmd[6] is None else cmd[6]
    return live


def _values(args: tuple) -> tuple:
    """A clear setter's arguments as plain numbers (ctypes floats compare by identity)."""
    return tuple(getattr(a, "value", a) for a in args)


class BatchReplay:
    """ModernGLContext's batches (a mixin)."""

    def batch(self, jobs: int) -> Batch:
        """Start a batch of ``jobs`` independent jobs; see ``softocc.pipeline.batch.Batch``."""
        from ...pipeline.batch import Batch

        return Batch(self, jobs)

    def _blit(self, src: Any, dst: Any) -> None:
        GL = self._GL
        W, H = self.width, self.height
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, src.glo)
        GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, dst.glo)
        GL.glBlitFramebuffer(0, 0, W, H, 0, 0, W, H, GL.GL_COLOR_BUFFER_BIT
                             | GL.GL_DEPTH_BUFFER_BIT | GL.GL_STENCIL_BUFFER_BIT, GL.GL_NEAREST)
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, self._fbo.glo)

    @contextlib.contextmanager
    def _suspended(self) -> Iterator[None]:
        """Pause this context's active query, recording and conditional render around a
        batch (which needs the binding point); the query continues in a new segment."""
        GL = self._GL
        q = self._active
        st = self._qstate(q) if q is not None else None
        if st is not None and not self.log_queries:
            GL.glEndQuery(st.target)
        if self._recording is not None:
            self._end_recording(self._qstate(self._recording))
        cond = self._cond_mode, self._cond_id
        if self._cond_mode == "gl":
            GL.glEndConditionalRender()
        self._cond_mode = None
        try:
            yield
        finally:
            self._cond_mode, self._cond_id = cond
            if self._cond_mode == "gl":
                GL.glBeginConditionalRender(self._cond_id, GL.GL_QUERY_WAIT)
            if st is not None and not self.log_queries:
                st.ids.append(self._new_query_id())
                GL.glBeginQuery(st.target, st.ids[-1])
            if self._recording is not None:
                self._begin_recording(self._recording.weights)

    def _run_batch(self, batch: Any) -> tuple[np.ndarray, dict, np.ndarray, list]:
        """Replay a batch's commands once per job on a copy of the framebuffer; returns
        (counts (J, slots) int64, {slot: (J, H, W) uint32 fragments}, weighted sums (J,
        slots) float64, one ItemHistogram per items command), one slot per begin.  For the
        any-samples targets a count is 0 or 1.  An items command reads the RGBA8 color
        attachment back (glReadPixels), reduced in numpy as the compiled pass reduces it.
        The framebuffer is unchanged."""
        self._enter()
        GL = self._GL
        J = batch.jobs
        slots = list(batch.slots)
        S = len(slots)
        counts = np.zeros((J, max(1, S)), dtype=np.int64)
        frame = self.width * self.height * 4
        writes, per_job = restore_needs(batch.commands)
        with self._suspended():
            live = live_slots(batch)
            n = int(live.sum())
            ids = np.zeros((J, S), dtype=np.int64)
            if n:
                ids[live] = np.atleast_1d(GL.glGenQueries(n)).astype(np.int64)
            pbos = {k: self._mgl.buffer(reserve=J * frame) for k, q in enumerate(slots)
                    if q.record or q.weights is not None}
            if writes:
                self._scissor_off()
                self._blit(self._fbo, self._save_fbo)
            colors = [np.empty((J, self.height, self.width, 4), np.uint8)
                      for _ in batch.item_slots]
            try:
                id_rows = ids.tolist()
                run, states = self._compile(batch, per_job, live, pbos, frame, colors)
                try:
                    st = run(id_rows)
                except BaseException:
                    self.invalidate_gl_state(rebind=False)
                    raise
                self._issued, self._last_packed = list(states[st]), None
                if writes:
                    self._scissor_off()
                    self._blit(self._save_fbo, self._fbo)
                get, res = self._fgl.glGetQueryObjectui64v, ctypes.c_uint64(0)
                where, done = ctypes.byref(res), int(GL.GL_QUERY_RESULT)
                for j, k in zip(*np.nonzero(live), strict=True):
                    get(id_rows[j][k], done, where)
                    counts[j, k] = res.value
                images = {k: np.frombuffer(buf.read(), dtype=np.float32)
                          .reshape(J, self.height, self.width) for k, buf in pbos.items()}
                # Multisampled, a resolved count is the mean over the pixel's samples.
                frags = {k: (images[k] if self.samples == 1 else np.rint(
                    images[k] * self.samples)).astype(np.uint32)
                    for k in images if slots[k].record}
                wsums = np.zeros(counts.shape, dtype=np.float64)
                for k in images:
                    if slots[k].weights is not None:
                        wsums[:, k] = images[k].astype(np.float64).sum(axis=(1, 2))
            finally:
                if n:
                    GL.glDeleteQueries(n, ids[live].astype(np.uint32))
                for buf in pbos.values():
                    buf.release()
                for prog in self._shared.programs.values():
                    prog.last_mvp = None  # drops the batch's matrices (uploaded again)
        items = [histogram(c, h.weights) for c, h in zip(colors, batch.item_slots, strict=True)]
        return counts, frags, wsums, items

    def _compile(self, batch: Any, restore: bool, live: np.ndarray, pbos: dict,
                 frame: int, colors: list) -> tuple[Any, list]:
        """The batch's commands as a compiled Python function ``run(ids)`` that issues
        every job (``ids[j]``: job j's GL query per slot) and returns the id of the GL
        state it leaves; and the table of states (lists in the packed layout) those ids
        name.  Straight-line code per command, its constants bound as names: interpreting
        a list of steps had cost as much as the GL calls themselves.

        GL state is tracked at run time by an id (``st``) among the batch's few distinct
        states, and a draw or clear changes it only when it runs and needs another: a
        job's disabled draws cost nothing, and a clear only needs the fields a clear
        reads (scissor, color, depth and front stencil write masks).  The calls between
        two states are worked out once (``go``).  ``restore``: jobs after the first
        start by restoring the framebuffer (a blit, with the scissor test off)."""
        J = batch.jobs
        ns: dict[str, Any] = {}
        states: list[list] = [list(self._issued)]
        index: dict[tuple, int] = {}
        F = self._fgl
        wait = int(self._GL.GL_QUERY_WAIT)
        triangles = int(self._moderngl.TRIANGLES)
        mats: dict[int, list[bytes]] = {}  # id of a (J, 4, 4) mvp -> per job column bytes
        weighting = counting = False

        def name(obj: Any) -> str:
            key = f"v{len(ns)}"
            ns[key] = obj
            return key

        def state(packed: list) -> int:
            """The id of a state (the scissor box is unknown while the test is off)."""
            s = list(packed)
            if s[S_SCISSOR_ON] == 0:
                s[S_SC:S_SC + 4] = [None] * 4
            key = tuple(s)
            if key not in index:
                index[key] = len(states)
                states.append(s)
            return index[key]

        body: list[str] = []

        def emit(lines: list[str], guard: str | None = None) -> None:
            body.extend(lines if guard is None else
                        [f"if {guard}:", *("    " + line for line in lines)])

        scissor_off = ["if SC[st]:", f"    {name(F.glDisable)}({self._scissor})",
                       "    st = OFF[st]"]
        if restore:
            emit([*scissor_off, f"{name(self._blit)}({name(self._save_fbo)}, "
                                f"{name(self._fbo)})"], "j")
        clears: dict[int, str] = {}  # clear state id -> name of its ok-list
        # Clear values (glClearDepth, ...) are set once before the jobs and then only where
        # one clear's value differs from the one before it (cyclically: a job starts with
        # the last clear's), not before every clear of every job.
        setters = {id(fn): fn for fn in (F.glClearColor, F.glClearDepth, F.glClearStencil)}
        values: dict[int, list] = {}  # id of a setter -> its arguments at each clear
        for cmd in batch.commands:
            if cmd[0] == "clear":
                for fn, args in self._clear_calls(*cmd[2:], False):
                    if id(fn) in setters:
                        values.setdefault(id(fn), []).append(_values(args))
        last_args: dict[int, tuple] = {}
        for cmd in batch.commands:
            if cmd[0] == "clear":
                for fn, args in self._clear_calls(*cmd[2:], False):
                    if id(fn) in setters:
                        last_args[id(fn)] = args
        pre = [f"{name(setters[f])}({', '.join(name(a) for a in args)})"
               for f, args in last_args.items()]
        seen = {f: len(seq) - 1 for f, seq in values.items()}  # index of the value set
        conds = False
        for cmd in batch.commands:
            kind = cmd[0]
            if kind == "draw":
                _, mesh, mvp, rgba, vcol, packed, enabled = cmd
                if not mesh.n_triangles:
                    continue
                guard = None if enabled is None else f"{name(enabled.tolist())}[j]"
                sid = state(packed.tolist())
                lines = [f"if st != {sid}:", f"    st = go(st, {sid})"]
                per_job = mvp is not None and mvp.ndim == 3
                if vcol is not None:
                    m = "None" if mvp is None else f"{name(mvp)}[j]" if per_job else name(mvp)
                    emit([*lines, f"{name(self._draw_now)}({name(mesh)}, {m}, {name(rgba)},"
                                  f" {name(vcol)})"], guard)
                    continue
                self._weighting = weighting
                vao, prog = self._vao(mesh, mvp is not None, None)
                p = name(prog)
                if per_job:
                    cols = mats.get(id(mvp))
                    if cols is None:
                        # GLSL matrices are column-major: one bytes object per job.
                        big = np.ascontiguousarray(mvp.transpose(0, 2, 1)).tobytes()
                        cols = mats[id(mvp)] = [big[64 * i:64 * i + 64] for i in range(J)]
                    lines.append(f"m = {name(cols)}[j]")
                elif mvp is not None:
                    lines.append(f"m = {name(mvp.tobytes(order='F'))}")
                if mvp is not None:
                    lines += [f"if m is not {p}.last_mvp:", f"    {p}.mvp.write(m)",
                              f"    {p}.last_mvp = m"]
                if prog.color is not None:
                    value = tuple((to_unorm8(rgba).astype(np.float32)
                                   / np.float32(255)).tolist())
                    c = name(rgba.tobytes())
                    lines += [f"if {p}.last_color != {c}:",
                              f"    {p}.color.value = {name(value)}", f"    {p}.last_color = {c}"]
                emit([*lines, f"{name(vao.mglo.render)}({triangles}, -1, 0, -1)"], guard)
            elif kind == "clear":
                _, packed, rgba, depth, stencil = cmd
                calls = self._clear_calls(rgba, depth, stencil, counting)
                if not calls:
                    continue
                sid = state(packed.tolist())
                ok = clears.setdefault(sid, f"OK{sid}")
                lines = [f"if not {ok}[st]:", f"    st = go(st, {sid})"]
                for fn, args in calls:
                    if id(fn) in setters:
                        f = id(fn)
                        seq = values[f]
                        last, seen[f] = seq[seen[f]], (seen[f] + 1) % len(seq)
                        if _values(args) == last:
                            continue
                    lines.append(f"{name(fn)}({', '.join(name(a) for a in args)})")
                emit(lines)
            elif kind in ("begin", "end"):
                _, q, k = cmd
                recording = q.record or q.weights is not None
                col = live[:, k]
                guard = None if col.all() else f"{name(col.tolist())}[j]"
                target = int(self._targets[q.target])
                if kind == "begin":
                    lines = [f"{name(F.glBeginQuery)}({target}, ids[{k}])"]
                    if recording:
                        w = q.weights
                        wj = ("None" if w is None else f"{name(w)}[j]" if w.ndim == 3
                              else name(w))
                        # the recording clears attachment 1, which the scissor would cut
                        lines += [*scissor_off, f"{name(self._begin_recording)}({wj}, False)"]
                        weighting, counting = q.weights is not None, True
                else:
                    lines = [f"{name(F.glEndQuery)}({target})"]
                    if recording:
                        lines += [f"{name(self._read_counts_into)}({name(pbos[k])}, "
                                  f"j * {frame})", f"{name(self._stop_recording)}()"]
                        weighting = counting = False
                emit(lines, guard)
            elif kind == "items":
                emit([f"{name(colors[cmd[2]])}[j] = {name(self.read_color)}()"])
            else:
                conds = True
                qid = "None" if cmd[2] is None else f"ids[{cmd[2]}]"
                emit([f"{name(self._batch_condition)}({qid}, {wait})"])
        self._weighting = False
        if conds:
            emit([f"{name(self._batch_condition)}(None, 0)"])
        # Every state's scissor-off variant, so that SC/OFF cover every id st can take.
        for i in range(len(states)):
            if states[i][S_SCISSOR_ON] != 0:
                state([*states[i][:S_SCISSOR_ON], 0, *states[i][S_SCISSOR_ON + 1:]])
        ns["SC"] = [s[S_SCISSOR_ON] != 0 for s in states]
        ns["OFF"] = [state([*s[:S_SCISSOR_ON], 0, *s[S_SCISSOR_ON + 1:]]) for s in states]
        for sid, ok in clears.items():
            want = states[sid]
            fields = CLEAR_FIELDS if want[S_SCISSOR_ON] else CLEAR_FIELDS_UNSCISSORED
            ns[ok] = [all(s[f] == want[f] for f in fields) for s in states]
        ns["go"] = self._transitions(states)
        src = "\n".join(["def run(rows):", "    st = 0", *("    " + line for line in pre),
                         f"    for j in range({J}):",
                         "        ids = rows[j]", *("        " + line for line in body),
                         "    return st"])
        exec(compile(src, "<softocc batch>", "exec"), ns)  # noqa: S102 - our own source
        return ns["run"], states

    def _transitions(self, states: list[list]) -> Any:
        """``go(a, b)``: issue the GL calls from state id a to b (``states``), worked out
        at their first use; returns b."""
        cache: dict[tuple[int, int], list[tuple]] = {}

        def go(a: int, b: int) -> int:
            calls = cache.get((a, b))
            if calls is None:
                calls = cache[a, b] = self._transition(states[a], states[b])[0]
            for fn, args in calls:
                fn(*args)
            return b

        return go

    def _batch_condition(self, qid: int | None, wait: int) -> None:
        """A batch's conditional render: end the active one, begin one on ``qid``."""
        F = self._fgl
        if self._cond_mode == "gl":
            F.glEndConditionalRender()
            self._cond_mode = None
        if qid is not None:
            self._cond_mode, self._cond_id = "gl", qid
            F.glBeginConditionalRender(qid, wait)
