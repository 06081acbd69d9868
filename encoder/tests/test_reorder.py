"""The reorder buffer against a trivial model (hypothesis state machine), plus the cases that matter."""

from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule

from instantxr.encoder.reorder import ReorderBuffer


class ReorderMachine(RuleBasedStateMachine):
    def __init__(self):
        super().__init__()
        self.buf = ReorderBuffer()
        self.now = 0.0
        self.issued = 0
        self.out: list[int] = []
        self.deadlines: dict[int, float] = {}

    @rule(late_by=st.floats(0.0, 5.0))
    def issue(self, late_by):
        self.deadlines[self.issued] = self.now + late_by
        self.buf.expect(self.issued, self.now + late_by)
        self.issued += 1

    @precondition(lambda self: self.issued > 0)
    @rule(data=st.data())
    def arrive(self, data):
        i = data.draw(st.integers(0, self.issued - 1))
        self.out += [j for j, frame in self.buf.push(i, f"frame {i}", self.now)]

    @rule(dt=st.floats(0.0, 2.0))
    def tick(self, dt):
        self.now += dt
        self.out += [j for j, _ in self.buf.poll(self.now)]

    @invariant()
    def strictly_increasing_and_never_early_skips(self):
        assert all(a < b for a, b in zip(self.out, self.out[1:], strict=False))
        # Every index below next_index was released or skipped, and a skip only happened past its deadline
        # (the model: an index not in the output and below next_index must have had its deadline pass).
        for i in range(self.buf.next_index):
            if i not in self.out:
                assert self.deadlines[i] < self.now
        s = self.buf.stats
        assert s.released == len(self.out) and s.released + s.skipped == self.buf.next_index


TestReorderMachine = ReorderMachine.TestCase


def test_waits_for_a_missing_frame_until_its_deadline():
    b = ReorderBuffer()
    for i in range(3):
        b.expect(i, deadline=10.0 + i)
    assert b.push(1, "f1", now=0.0) == []  # 0 is missing: hold 1 back
    assert b.push(0, "f0", now=1.0) == [(0, "f0"), (1, "f1")]
    assert b.push(2, "f2", now=2.0) == [(2, "f2")]


def test_skips_a_lost_frame_and_drops_it_when_it_comes_late():
    b = ReorderBuffer()
    for i in range(3):
        b.expect(i, deadline=1.0)
    assert b.push(2, "f2", now=0.5) == []
    assert b.poll(now=1.5) == [(2, "f2")]  # 0 and 1 skipped
    assert b.push(0, "f0", now=1.6) == []  # late: never shown out of order
    assert (b.stats.skipped, b.stats.late, b.stats.released) == (2, 1, 1)


def test_cancel_stops_waiting_at_once():
    b = ReorderBuffer()
    b.expect(0, 100.0)
    b.expect(1, 100.0)
    assert b.push(1, "f1", now=0.0) == []
    b.cancel(0)  # its renderer died
    assert b.poll(now=0.0) == [(1, "f1")]


def test_duplicates_and_unknown_indices_are_late():
    b = ReorderBuffer()
    b.expect(0, 1.0)
    b.expect(1, 1.0)
    assert b.push(1, "a", 0.0) == [] and b.push(1, "b", 0.0) == [] and b.push(7, "x", 0.0) == []
    assert b.stats.late == 2 and b.push(0, "f0", 0.0) == [(0, "f0"), (1, "a")]
