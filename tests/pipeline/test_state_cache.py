"""The packed-state cache (vectors by value, remembered transitions) never hands a kernel a
vector that differs from packing the current state afresh."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

import softocc

SETTERS = [
    ("depth_mask", st.booleans()),
    ("depth_test", st.booleans()),
    ("stencil_test", st.booleans()),
    ("depth_func", st.sampled_from(["<", "<=", "==", "always"])),
    ("cull_face", st.sampled_from([None, "back", "front"])),
    ("scissor", st.sampled_from([None, (0, 0, 4, 4), (1, 2, 3, 4)])),
    ("color_mask", st.sampled_from([(True,) * 4, (False,) * 4, (True, False, True, False)])),
    ("stencil", st.tuples(st.sampled_from(["always", "<", "=="]), st.integers(0, 300),
                          st.sampled_from(["front", "back", "front_and_back"]))),
    ("pack", st.none()),
]
step = st.one_of([st.tuples(st.just(name), s) for name, s in SETTERS])


@given(st.lists(step, min_size=1, max_size=60))
def test_packed_state_matches_a_fresh_pack(steps):
    ctx = softocc.create_context(16, 16)
    for name, value in steps:
        if name == "pack":
            ctx._state.pack()
        elif name == "stencil":
            ctx.stencil_func(value[0], value[1], 0xFF, face=value[2])
        else:
            setattr(ctx, name, value)
        fresh = ctx._state.copy()._pack()
        assert np.array_equal(ctx._state.pack(), fresh)
