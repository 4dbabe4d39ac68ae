"""Stateful property test of the job protocol: printer, controller, supervisor through an adversarial channel.

No DDS: the three protocols of ``silc_ros.cell`` are wired in memory
(:class:`cell_protocol_helpers.MemoryCell`). Hypothesis drops, duplicates,
delays (past the timeouts) and reorders messages, advances time, and kills any
role at any step (rebuilt from its durable state, as a restarted process).
After every step: no layer printed twice, none skipped, and a job that is not
progressing ends within the configured timeouts. When the adversary stops, the
job ends: done with the scans of an uninterrupted ``simulate()`` bit for bit, or
aborted with a reason.
"""
from __future__ import annotations

import functools

import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from ros_cell_helpers import MemoryCell

LAYERS, TIMEOUT, RETRIES, DISCOVERY = 4, 2.0, 2, 6.0
#: Longest a job may go without progress before it must have ended: a supervisor restart's discovery
#: (ready announcements come after 1 s idle), then every retry of one layer, plus tick granularity.
BOUND_S = DISCOVERY + (RETRIES + 1) * TIMEOUT + 2.0


@functools.lru_cache(maxsize=None)
def reference_scans() -> tuple[np.ndarray, ...]:
    return tuple(MemoryCell(layers=LAYERS).simulation().scans_nm)


class AdversarialCell(RuleBasedStateMachine):
    @initialize()
    def start(self) -> None:
        self.cell = MemoryCell(layers=LAYERS, layer_timeout_s=TIMEOUT, max_retries=RETRIES,
                               discovery_timeout_s=DISCOVERY)
        self.disturbed = 0.0

    def _pick(self, index: int):
        return self.cell.queue[index % len(self.cell.queue)]

    @precondition(lambda self: self.cell.queue)
    @rule(index=st.integers(0, 1000))
    def deliver_out_of_order(self, index: int) -> None:
        envelope = self._pick(index)
        self.cell.queue.remove(envelope)
        self.cell.deliver(envelope)

    @precondition(lambda self: self.cell.queue)
    @rule(index=st.integers(0, 1000))
    def drop(self, index: int) -> None:
        self.cell.queue.remove(self._pick(index))

    @precondition(lambda self: self.cell.queue)
    @rule(index=st.integers(0, 1000))
    def duplicate(self, index: int) -> None:
        envelope = self._pick(index)
        self.cell.post(envelope.dest, envelope.payload)

    @precondition(lambda self: self.cell.queue)
    @rule(index=st.integers(0, 1000), delay=st.sampled_from([0.5, TIMEOUT * 1.5, TIMEOUT * 4]))
    def delay(self, index: int, delay: float) -> None:
        envelope = self._pick(index)
        envelope.at += delay

    @rule(dt=st.sampled_from([0.05, 0.3, 1.0, TIMEOUT + 0.1]))
    def advance(self, dt: float) -> None:
        self.cell.advance(dt)

    @rule(dt=st.sampled_from([0.05, 0.3, 1.0, TIMEOUT + 0.1]), data=st.data())
    def advance_through_a_faulty_channel(self, dt: float, data) -> None:
        fates = st.sampled_from(["deliver", "deliver", "deliver", "drop", "duplicate", "delay"])
        self.cell.advance(dt, adversary=lambda envelope: data.draw(fates))

    @rule(role=st.sampled_from(["printer", "controller", "supervisor"]))
    def kill(self, role: str) -> None:
        self.cell.kill(role)
        if role == "supervisor":
            self.disturbed = self.cell.now

    @invariant()
    def printed_once_in_order(self) -> None:
        log = self.cell.print_log()
        assert log == list(range(1, len(log) + 1)), f"print log {log}"

    @invariant()
    def ends_within_the_timeouts(self) -> None:
        if self.cell.finished is None:
            since = self.cell.now - max(self.cell.last_progress, self.disturbed)
            assert since <= BOUND_S, f"no progress and no end for {since:.1f} s"

    def teardown(self) -> None:
        cell = self.cell
        cell.run(cell.now + 10 * BOUND_S)       # the adversary is gone: the job must end
        assert cell.finished is not None, "the job never ended"
        log = cell.print_log()
        assert log == list(range(1, len(log) + 1))
        if cell.finished.exit_code == 0:
            assert log == list(range(1, LAYERS + 1))
            for layer, scan in enumerate(reference_scans(), start=1):
                for sent in cell.scans_out[layer]:
                    np.testing.assert_array_equal(sent, scan, err_msg=f"scan of layer {layer}")
            assert cell.summaries[-1].outcome == "done"
        else:
            assert cell.supervisor.failure, "aborted without a reason"
            assert cell.summaries[-1].outcome == "failed"


AdversarialCell.TestCase.settings = settings(max_examples=60, stateful_step_count=40, deadline=None,
                                             suppress_health_check=[HealthCheck.too_slow])
test_adversarial_cell = AdversarialCell.TestCase
