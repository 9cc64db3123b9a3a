"""The in-memory history of a run: preallocated per-episode arrays, filled in order, laid out by the env's fields.

The run format that writes and reads it is tested in tests/formats/test_run.py.
"""

import numpy as np
import pytest

from imgep.contract import Field, Outcome
from imgep.envs import Arm2Balls
from imgep.history import History

PHASES = ("bootstrap", "explore", "exploit")


def outcome(n: int, start: float = 0.0) -> Outcome:
    values = start + np.arange(n, dtype=float)
    return Outcome({"ball": np.stack([values, -values], 1), "distractor": np.full((n, 2), start),
                    "hand": np.zeros((n, 2)), "grasp_step": np.arange(n, dtype=np.int16)})  # fmt: skip


@pytest.fixture
def history() -> History:
    return History(10, 3, 4, outcome_fields=Arm2Balls.outcome_fields, phases=PHASES)


def test_columns_are_preallocated_from_the_declared_fields(history):
    assert set(history.outcomes) == {"ball", "distractor", "hand", "grasp_step"}
    assert history.outcomes["ball"].shape == (10, 2) and history.outcomes["grasp_step"].dtype == np.int16
    assert history.params.shape == (10, 3) and history.encoding.shape == (10, 4) and history.size == 0
    assert np.isnan(history.encoding).all() and np.isnan(history.goal).all() and (history.module == -1).all()
    assert history.context_encoding is None and history.contexts == {}


def test_record_appends_rows_in_order(history):
    rows = history.record(np.ones((2, 3)), outcome(2), np.zeros((2, 4)), phase="bootstrap")
    assert rows == slice(0, 2) and history.size == 2
    rows = history.record(np.full((3, 3), 2.0), outcome(3, 10.0), None, phase="explore", goal=np.array([0.5, -0.5]),
                          dims=(2, 3), module=1)  # fmt: skip
    assert rows == slice(2, 5) and history.size == 5
    arrays = history.arrays()
    assert list(arrays) == ["params", "ball", "distractor", "hand", "grasp_step", "encoding", "goal", "phase", "module"]
    assert {len(a) for a in arrays.values()} == {5}
    np.testing.assert_array_equal(arrays["params"][:, 0], [1, 1, 2, 2, 2])
    np.testing.assert_array_equal(arrays["ball"][:, 0], [0, 1, 10, 11, 12])
    np.testing.assert_array_equal(arrays["grasp_step"], [0, 1, 0, 1, 2])
    np.testing.assert_array_equal(arrays["phase"], [0, 0, 1, 1, 1])  # indices into the phase names
    np.testing.assert_array_equal(arrays["module"], [-1, -1, 1, 1, 1])
    assert (arrays["encoding"][:2] == 0).all() and np.isnan(arrays["encoding"][2:]).all()  # None: not encoded yet
    # the goal lands in the module's columns, the others stay NaN
    np.testing.assert_array_equal(arrays["goal"][2:, 2:], np.tile([0.5, -0.5], (3, 1)))
    assert np.isnan(arrays["goal"][2:, :2]).all() and np.isnan(arrays["goal"][:2]).all()


def test_memory_does_not_grow_as_it_runs(history):
    buffers = [history.params, *history.outcomes.values(), history.goal, history.phase]
    keys = history.keys
    for i in range(10):
        history.record(np.zeros((1, 3)), outcome(1, i), np.zeros((1, 4)), phase="exploit")
    assert history.size == 10 and history.keys is keys and np.shares_memory(history.encoding, keys)
    arrays = history.arrays()
    assert all(np.shares_memory(a, b) for a, b in zip(
        [arrays["params"], arrays["ball"], arrays["distractor"], arrays["hand"], arrays["grasp_step"],
         arrays["goal"], arrays["phase"]], buffers, strict=True))  # fmt: skip


def test_the_encodings_are_views_of_the_dimension_major_keys_and_leave_as_row_major_copies():
    start = Field("ball_start", (2,))
    history = History(3, 1, 4, outcome_fields=Arm2Balls.outcome_fields, phases=PHASES, context_fields=(start,),
                      context_dim=2)  # fmt: skip
    assert history.keys.shape == (6, 3) and history.keys.flags.c_contiguous
    with_context = Outcome({**outcome(3).arrays, "ball_start": np.zeros((3, 2))})
    history.record(np.zeros((3, 1)), with_context, None, phase="bootstrap", context_code=np.array([7.0, 8.0]))
    history.encoding[:] = np.arange(12.0).reshape(3, 4)
    np.testing.assert_array_equal(history.keys[:2], [[7, 7, 7], [8, 8, 8]])  # context dimensions first
    np.testing.assert_array_equal(history.keys[2:], np.arange(12.0).reshape(3, 4).T)
    arrays = history.arrays()  # full: a dimension-major slice would be Fortran-ordered, and np.save says so
    for name in ("encoding", "context_encoding"):
        assert arrays[name].flags.c_contiguous and not np.shares_memory(arrays[name], history.keys)
    np.testing.assert_array_equal(arrays["encoding"], np.arange(12.0).reshape(3, 4))


def test_outcome_returns_copies_of_the_recorded_rows(history):
    history.record(np.zeros((4, 3)), outcome(4), None, phase="bootstrap")
    got = history.outcome(slice(1, 3))
    assert isinstance(got, Outcome) and len(got) == 2
    np.testing.assert_array_equal(got.ball, [[1, -1], [2, -2]])
    got.ball[:] = 99
    assert history.outcomes["ball"][1, 0] == 1


def test_an_unknown_phase_is_refused(history):
    with pytest.raises(ValueError, match="unknown phase 'dreaming'; its phases are bootstrap, explore, exploit"):
        history.record(np.zeros((1, 3)), outcome(1), None, phase="dreaming")
    assert history.size == 0


def test_context_fields_and_their_encoding_are_columns_too():
    start = Field("ball_start", (2,))
    history = History(4, 3, 2, outcome_fields=Arm2Balls.outcome_fields, phases=PHASES, context_fields=(start,),
                      context_dim=2)  # fmt: skip
    with_context = Outcome({**outcome(2).arrays, "ball_start": np.array([[0.1, 0.2], [0.3, 0.4]])})
    history.record(np.zeros((2, 3)), with_context, np.zeros((2, 2)), phase="bootstrap", context_code=np.array([5, 6]))
    arrays = history.arrays()
    assert list(arrays)[5:7] == ["ball_start", "context_encoding"]
    np.testing.assert_array_equal(arrays["ball_start"], [[0.1, 0.2], [0.3, 0.4]])
    np.testing.assert_array_equal(arrays["context_encoding"], [[5, 6], [5, 6]])  # one code for all k episodes
    assert "ball_start" not in history.outcome(slice(0, 2)).arrays  # the outcomes proper, without the context


def test_recording_past_the_capacity_is_refused():
    history = History(2, 3, 0, outcome_fields=(Field("ball", (2,)),), phases=("bootstrap",))
    outcome = Outcome({"ball": np.zeros((2, 2))})
    history.record(np.zeros((2, 3)), outcome, None, phase="bootstrap")
    with pytest.raises(ValueError, match="3 episodes exceed its capacity of 2"):
        history.record(np.zeros((1, 3)), outcome.take(slice(0, 1)), None, phase="bootstrap")
    assert history.size == 2
