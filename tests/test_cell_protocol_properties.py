"""Stateful property test of the job protocol: printer, controller, supervisor through an adversarial channel.

No DDS: the three protocols of ``silc_ros.cell`` are wired in memory
(:class:`cell_protocol_helpers.MemoryCell`). Hypothesis drops, duplicates,
delays (past the timeouts) and reorders messages, advances time, and kills any
role at any step (rebuilt from its durable state, as a restarted process).
After every step: no layer printed twice, none skipped, and a job that is not
progressing ends within the configured timeouts. When the adversary stops, the
job ends: done with the scans of an uninterrupted ``simulate()`` bit for bit and
every layer's scan, image, map and printer diagnostic in the (memory) recorder's
bag, or aborted with a reason.

Liveness (:class:`TransientFaultCell`): with only transient faults (a bounded number of drops,
delays shorter than the retry budget and kills that are restored; duplicates and reordering
free) the job must end ``done``; an abort, even with a reason, is a failure.

Campaigns (:class:`AdversarialCampaign`): the same adversary on a campaign of
:data:`BUILDS` builds (a new ``CampaignLaw`` in every restarted controller). After every
step no layer of any build is printed twice or skipped and no build prints before the
previous one is complete; a campaign that ends done has printed every build with the scans
of an uninterrupted ``run_campaign`` bit for bit, and every build's layers are in the bag.
"""
from __future__ import annotations

import functools

import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from memory_cell import MemoryCell

LAYERS, TIMEOUT, RETRIES, DISCOVERY = 4, 2.0, 2, 6.0
BUILDS, BUILD_LAYERS = 3, 3
#: The longest a job may go without progress before it must have ended (``bound_s``): a supervisor
#: restart's discovery (ready announcements come after 1 s idle), every retry of one layer, tick granularity.


@functools.lru_cache(maxsize=None)
def reference_scans() -> tuple[np.ndarray, ...]:
    return tuple(MemoryCell(layers=LAYERS).simulation().scans_nm)


@functools.lru_cache(maxsize=None)
def campaign_scans() -> tuple[tuple[np.ndarray, ...], ...]:
    """Per build, the scans of layers 1..L of the uninterrupted headless campaign."""
    run = MemoryCell(layers=BUILD_LAYERS, builds=BUILDS).campaign_run()
    return tuple(tuple(build.scans_nm) for build in run.builds)


class AdversarialCell(RuleBasedStateMachine):
    retries = RETRIES
    faults = float("inf")          # drops, delays and kills the adversary may make in one example
    pace_s = 0.0                   # time between grants (a longer job gives the adversary more to hit)
    layers, builds = LAYERS, 0     # builds > 0: a campaign

    @initialize()
    def start(self) -> None:
        self.cell = MemoryCell(layers=self.layers, layer_timeout_s=TIMEOUT, max_retries=self.retries,
                               discovery_timeout_s=DISCOVERY, pace_s=self.pace_s, builds=self.builds)
        self.disturbed = 0.0
        self.faults_left = self.faults
        self.bound_s = DISCOVERY + (self.retries + 1) * TIMEOUT + self.pace_s + 2.0

    def _fault(self) -> bool:
        """Spend one fault of the budget; False once it is spent."""
        if self.faults_left <= 0:
            return False
        self.faults_left -= 1
        return True

    def _pick(self, index: int):
        return self.cell.queue[index % len(self.cell.queue)]

    @precondition(lambda self: self.cell.queue)
    @rule(index=st.integers(0, 1000))
    def deliver_out_of_order(self, index: int) -> None:
        envelope = self._pick(index)
        self.cell.queue.remove(envelope)
        self.cell.deliver(envelope)

    @precondition(lambda self: self.cell.queue and self.faults_left > 0)
    @rule(index=st.integers(0, 1000))
    def drop(self, index: int) -> None:
        self._fault()
        self.cell.queue.remove(self._pick(index))

    @precondition(lambda self: self.cell.queue)
    @rule(index=st.integers(0, 1000))
    def duplicate(self, index: int) -> None:
        envelope = self._pick(index)
        self.cell.post(envelope.dest, envelope.payload, key=envelope.key)

    @precondition(lambda self: self.cell.queue and self.faults_left > 0)
    @rule(index=st.integers(0, 1000), delay=st.sampled_from([0.5, TIMEOUT * 1.5, TIMEOUT * 4]))
    def delay(self, index: int, delay: float) -> None:
        self._fault()
        envelope = self._pick(index)
        envelope.at += delay

    @rule(dt=st.sampled_from([0.05, 0.3, 1.0, TIMEOUT + 0.1]))
    def advance(self, dt: float) -> None:
        self.cell.advance(dt)

    @rule(dt=st.sampled_from([0.05, 0.3, 1.0, TIMEOUT + 0.1]), data=st.data())
    def advance_through_a_faulty_channel(self, dt: float, data) -> None:
        fates = st.sampled_from(["deliver", "deliver", "deliver", "drop", "duplicate", "delay"])

        def fate(envelope) -> str:
            chosen = data.draw(fates)
            return chosen if chosen in ("deliver", "duplicate") or self._fault() else "deliver"
        self.cell.advance(dt, adversary=fate)

    @precondition(lambda self: self.faults_left > 0)
    @rule(role=st.sampled_from(["printer", "controller", "supervisor"]))
    def kill(self, role: str) -> None:
        self._fault()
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
            assert since <= self.bound_s, f"no progress and no end for {since:.1f} s"

    def teardown(self) -> None:
        cell = self.cell
        cell.run(cell.now + 10 * self.bound_s)       # the adversary is gone: the job must end
        assert cell.finished is not None, "the job never ended"
        log = cell.print_log()
        assert log == list(range(1, len(log) + 1))
        if cell.finished.exit_code == 0:
            assert log == list(range(1, LAYERS + 1))
            for layer, scan in enumerate(reference_scans(), start=1):
                for sent in cell.scans_out[layer]:
                    np.testing.assert_array_equal(sent, scan, err_msg=f"scan of layer {layer}")
            assert cell.summaries[-1].outcome == "done"
            needs = {need for n in range(LAYERS + 1) for need in cell.supervisor.bag_needs(n)}
            assert needs <= cell.bag_identities(), f"done, but the bag lacks {sorted(needs - cell.bag_identities())}"
        else:
            assert cell.supervisor.failure, "aborted without a reason"
            assert cell.summaries[-1].outcome == "failed"


class TransientFaults:
    """Liveness: at most ``faults`` drops / delays / kills, each costing at most one retry of a generous budget;
    the job (every build of a campaign) must end done."""

    retries = 8
    faults = 4
    pace_s = 1.0

    def teardown(self) -> None:
        super().teardown()
        outcome, failure = self.cell.summaries[-1].outcome, self.cell.supervisor.failure
        assert self.cell.finished.exit_code == 0, f"only transient faults, yet the job ended {outcome}: {failure}"


class TransientFaultCell(TransientFaults, AdversarialCell):
    """Liveness of one job."""


AdversarialCell.TestCase.settings = settings(max_examples=60, stateful_step_count=40, deadline=None,
                                             suppress_health_check=[HealthCheck.too_slow])
TransientFaultCell.TestCase.settings = settings(max_examples=40, stateful_step_count=40, deadline=None,
                                                suppress_health_check=[HealthCheck.too_slow])
test_adversarial_cell = AdversarialCell.TestCase
test_transient_faults_end_done = TransientFaultCell.TestCase


class AdversarialCampaign(AdversarialCell):
    """The adversary on a campaign: builds in order, each printed exactly once, ``run_campaign``'s part."""

    layers, builds = BUILD_LAYERS, BUILDS

    @invariant()
    def printed_once_in_order(self) -> None:
        complete = True
        for job in self.cell.jobs():
            log = self.cell.print_log(job)
            assert log == list(range(1, len(log) + 1)), f"print log of {job}: {log}"
            assert complete or not log, f"{job} printed {log} before the previous build was complete"
            complete = log == list(range(1, self.layers + 1))

    def teardown(self) -> None:
        cell = self.cell
        cell.run(cell.now + 10 * self.builds * self.bound_s)
        assert cell.finished is not None, "the campaign never ended"
        self.printed_once_in_order()
        if cell.finished.exit_code != 0:
            assert cell.supervisor.failure, "aborted without a reason"
            assert cell.summaries[-1].outcome == "failed"
            return
        summary = cell.summaries[-1].summary
        assert (cell.summaries[-1].outcome, summary["completed_builds"]) == ("done", self.builds), summary
        for build, (job, scans) in enumerate(zip(cell.jobs(), campaign_scans())):
            assert cell.print_log(job) == list(range(1, self.layers + 1)), job
            for layer, scan in enumerate(scans, start=1):
                for sent in cell.job_scans[(job, layer)]:
                    np.testing.assert_array_equal(sent, scan, err_msg=f"scan of build {build} layer {layer}")
            needs = {need for n in range(self.layers + 1) for need in cell.supervisor.bag_needs(n)}
            missing = needs - cell.bag_identities(job)
            assert not missing, f"done, but the bag lacks {sorted(missing)} of {job}"


AdversarialCampaign.TestCase.settings = settings(max_examples=25, stateful_step_count=40, deadline=None,
                                                 suppress_health_check=[HealthCheck.too_slow])
test_adversarial_campaign = AdversarialCampaign.TestCase


class TransientFaultCampaign(TransientFaults, AdversarialCampaign):
    """Liveness of a campaign: with only transient faults every build ends done (the campaign too)."""


TransientFaultCampaign.TestCase.settings = settings(max_examples=20, stateful_step_count=40, deadline=None,
                                                    suppress_health_check=[HealthCheck.too_slow])
test_transient_faults_end_campaign_done = TransientFaultCampaign.TestCase
