"""Print campaigns in the cell: K builds of the same part as one campaign (no ROS, no clock).

A campaign ``c`` of ``K`` builds is ``K`` jobs, one per build, each with the whole
exactly-once machinery of a lone job (its own durable state, print log, bag gate):

* **identity**: build index ``b`` (``b = 0..K-1``, the printer's ``PrinterConfig.build``),
  build ``b + 1`` of ``K`` as logs, tables and reports number them, is the job
  :func:`build_job_id` ``c-b<b+1>``; its job commands carry ``campaign``,
  ``build`` and ``builds`` (signed with the rest), so every map and scan names its
  build through its job id and the bag's commands say which build a job is;
* **the printer** prints the job of build ``b`` on ``config.with_(build=b)``: a fresh
  substrate and fresh noise every build (build 0 draws what a lone job draws);
* **the supervisor** (:class:`CampaignSupervisor`) runs one
  :class:`~silc_ros.cell.supervisor_job.SupervisorJob` per build and starts build
  ``b + 1`` when build ``b`` is done; a restarted supervisor finds the build to
  continue from the builds' durable states (every build before it done);
* **the controller** holds the build-to-build memory (:class:`BuildMemory`: the
  learner of a :class:`~silc_ros.loop.campaign.CampaignLaw`, plain arrays of a size
  independent of ``K``) and checkpoints it with every layer of every build; a build
  starts from the memory in the checkpoint of the previous build's last layer, so a
  controller killed at any layer of any build, or a campaign resumed, prints with the
  inputs of an uninterrupted campaign, which are those of
  :func:`~silc_ros.loop.campaign.run_campaign`.

Job state machine of a campaign (each build is a lone job's machine)::

    build 0: discovery -> running -> done --(stop c-b1, start c-b2)--> build 1: discovery -> ... -> done
    any build: failed / aborted / interrupted ends the campaign (resumable: the next start continues that build)
"""
from __future__ import annotations

import dataclasses
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import ExitCode
from ..model.plant import PrinterConfig
from ..model.references import Reference
from .auth import CellKey
from .events import Finished, Output, Say, StateStore, SummaryOut
from .messages import GridMessage, Status, check_job_id
from .supervisor_job import GraphView, SupervisorJob, SupervisorOptions

#: Build ``b`` of campaign ``c`` is the job ``c`` + this + ``b``.
BUILD_SUFFIX = "-b"


def build_job_id(campaign: str, build: int) -> str:
    """The job id of build ``build`` (0-based index) of ``campaign``: ``<campaign>-b<build + 1>``.

    Job ids number the builds from 1, as logs, tables and reports do: build index 0 is ``<campaign>-b1``.
    """
    if isinstance(build, bool) or not isinstance(build, (int, np.integer)) or build < 0:
        raise ValueError(f"a build index is an integer >= 0, got {build!r}")
    return check_job_id(f"{check_job_id(campaign)}{BUILD_SUFFIX}{int(build) + 1}")


def check_campaign(campaign: str, builds: int) -> str:
    """``campaign`` if it names ``builds`` builds with valid job ids, else ``ValueError`` with the reason."""
    if isinstance(builds, bool) or not isinstance(builds, (int, np.integer)) or builds < 1:
        raise ValueError(f"a campaign has at least one build, got {builds!r}")
    check_job_id(campaign)
    try:
        build_job_id(campaign, builds - 1)
    except ValueError:
        raise ValueError(f"campaign id {campaign!r} is too long for the job id of its build {builds} "
                         f"('{campaign}{BUILD_SUFFIX}{builds}' must have at most 64 characters)") from None
    return campaign


# -- the controller's side -------------------------------------------------------------------------
class BuildMemory:
    """The controller's build-to-build memory in a campaign: the learner of a ``CampaignLaw``.

    Parameters
    ----------
    campaign : CampaignLaw
        The wrapped law the controller calls (:class:`~silc_ros.loop.campaign.CampaignLaw`).
    config : PrinterConfig
        Grid, nominal kernel and calibration (the pre-print of build 0).
    reference : Reference
        The part of every build.

    Notes
    -----
    :meth:`state` / :meth:`restore` are the learner's (``b2b_*`` plain arrays, the same
    size after any number of builds), checkpointed with the controller's state after
    every update. :meth:`begin_build` starts a build from the memory the previous build
    left (``None``: the memory before any build) and returns layer 1's pulse widths.
    """

    def __init__(self, campaign: Any, config: PrinterConfig, reference: Reference) -> None:
        self.campaign, self.config, self.reference = campaign, config, reference
        self.layers = int(campaign.learner.layers)
        self.blank = campaign.learner.state()            # before any build

    @property
    def builds_done(self) -> int:
        """Builds the memory has learned from."""
        return int(self.campaign.learner.builds_done)

    def state(self) -> dict[str, np.ndarray]:
        return self.campaign.learner.state()

    def restore(self, state: Mapping[str, Any]) -> None:
        """Continue from :meth:`state` (``KeyError``/``ValueError`` if it is not a state of this learner)."""
        self.campaign.learner.restore(dict(state))

    def begin_build(self, previous: Mapping[str, Any] | None) -> np.ndarray:
        """Layer 1's pulse widths (µm → µs map) of a build that starts from ``previous`` (the memory after the
        previous build; ``None`` for build 0)."""
        self.restore(self.blank if previous is None else previous)
        return self.campaign.first_pulse_width_us(self.config, self.reference)


def previous_build_state(memory: BuildMemory, store: StateStore | None, campaign: str, build: int,
                         fingerprint: str) -> Mapping[str, Any] | None:
    """The memory build ``build`` of ``campaign`` starts from: the checkpoint of the previous build's last layer.

    ``None`` for build 0. Without a store, the memory in this process (it must have learned
    from exactly ``build`` builds). ``ValueError`` with the reason when it is missing or not that.
    """
    if build == 0:
        return None
    previous = build_job_id(campaign, build - 1)
    if store is None:
        if memory.builds_done != build:
            raise ValueError(f"campaign {campaign}: build {build + 1} needs the memory of builds 1..{build}; this "
                             f"controller holds {memory.builds_done} build(s) and keeps no checkpoints (state_dir)")
        return memory.state()
    state = store.load(previous)
    if state is None:
        raise ValueError(f"campaign {campaign}: build {build + 1} starts from the memory of build {build}, but there "
                         f"is no checkpoint of job {previous} ({store.where(previous)})")
    config = state.get("config_json")
    if config is None or str(config.item() if np.ndim(config) == 0 else config) != fingerprint:
        raise ValueError(f"campaign {campaign}: the checkpoint {store.where(previous)} of build {build} was "
                         "written with another configuration")
    done = state.get("b2b_builds_done")
    if done is None or int(done) != build:
        raise ValueError(f"campaign {campaign}: the checkpoint {store.where(previous)} of build {build} holds "
                         f"the memory of {'no' if done is None else int(done)} finished build(s), not {build}")
    return state


# -- the supervisor's side -------------------------------------------------------------------------
def for_build(options: SupervisorOptions, build: int) -> SupervisorOptions:
    """The options of build ``build`` of the campaign ``options.campaign`` (its job id, its index)."""
    return dataclasses.replace(options, job_id=build_job_id(options.campaign, build), build=build)


class CampaignSupervisor:
    """Supervisor protocol of a campaign: one :class:`SupervisorJob` per build, in order.

    Parameters
    ----------
    options : SupervisorOptions
        Of every build (``campaign`` and ``builds`` set; ``job_id`` and ``build`` are each build's).
    now : float
        Current time.
    store, namespace, key
        As :class:`SupervisorJob`; each build keeps its own durable state (``<campaign>-b<b+1>``).

    Notes
    -----
    The methods are those of :class:`SupervisorJob` (the node calls either). Outputs pass
    through, except that a build's ``done`` starts the next build (the last one's ends the
    campaign), and every job summary becomes the campaign's (:meth:`summary`). The next
    build's job takes over the lifecycle states and ready reports of the nodes, the pace
    and a pause; it sends ``start`` once the nodes are idle (the previous job's ``stop``).
    """

    def __init__(self, options: SupervisorOptions, now: float, *, store: StateStore | None = None,
                 namespace: str = "/", key: CellKey | None = None) -> None:
        if not options.campaign:
            raise ValueError("a campaign supervisor needs options with a campaign")
        check_campaign(options.campaign, options.builds)
        self.o = options
        self.store, self.namespace, self.key = store, namespace, key
        self.campaign, self.builds = options.campaign, options.builds
        self.job_id = options.campaign
        self.started_at = now
        self.summaries: dict[int, dict] = {}           # build -> its latest job summary
        self.build = 0
        self.current = self._job(0, now)
        while self.current.already_done and self.build + 1 < self.builds:
            self.summaries[self.build] = self.current.summary("done", now)
            self.build += 1
            self.current = self._job(self.build, now)

    def _job(self, build: int, now: float) -> SupervisorJob:
        return SupervisorJob(for_build(self.o, build), now, store=self.store, namespace=self.namespace, key=self.key)

    # -- what passes through -----------------------------------------------------------------
    def _pass(self, outputs: list[Output], now: float) -> list[Output]:
        out: list[Output] = []
        for item in outputs:
            if isinstance(item, SummaryOut):
                self.summaries[self.build] = dict(item.summary)
                last = self.build + 1 == self.builds
                outcome = "running" if item.outcome == "done" and not last else item.outcome
                out.append(SummaryOut(outcome, self.summary(outcome, now)))
            elif isinstance(item, Finished) and item.exit_code == ExitCode.OK and self.build + 1 < self.builds:
                out += self._next_build(now)
            else:
                out.append(item)
        return out

    def _next_build(self, now: float) -> list[Output]:
        done, self.build = self.current, self.build + 1
        job = self._job(self.build, now)
        job.pace_s, job.paused = done.pace_s, done.paused
        for name, managed in done.nodes.items():       # the same nodes, still configured and active
            job.nodes[name] = dataclasses.replace(managed, requested="")
        job.ready, job.last_heard = dict(done.ready), dict(done.last_heard)
        self.current = job
        return [Say(f"campaign {self.campaign}: build {self.build}/{self.builds} done (job {done.job_id}); "
                    f"starting build {self.build + 1}/{self.builds} (job {job.job_id})")] \
            + self._pass(job.begin(now), now)

    def summary(self, outcome: str, now: float) -> dict:
        """The campaign's summary: outcome, builds and layers completed, every build's job summary."""
        builds = [self.summaries[b] for b in sorted(self.summaries)]
        done = sum(1 for s in builds if s.get("outcome") == "done")
        return {"job_id": self.campaign, "campaign": self.campaign, "outcome": outcome, "builds": self.builds,
                "completed_builds": done, "layers": self.o.layers,
                "completed_layers": sum(int(s.get("completed_layers", 0)) for s in builds),
                "jobs": [build_job_id(self.campaign, b) for b in range(self.builds)],
                "wall_s": now - self.started_at, "retries": sum(int(s.get("retries", 0)) for s in builds),
                "error_reports": [r for s in builds for r in s.get("error_reports", [])],
                "failure": self.current.failure, "build_summaries": builds}

    # -- the job's interface, delegated to the build in progress -------------------------------
    @property
    def pace_s(self) -> float:
        return self.current.pace_s

    @pace_s.setter
    def pace_s(self, value: float) -> None:
        self.current.pace_s = value

    @property
    def phase(self) -> str:
        return self.current.phase

    @property
    def failure(self) -> str:
        return self.current.failure

    @property
    def metrics(self) -> list:
        """The per-layer metrics of the build in progress."""
        return self.current.metrics

    def bag_needs(self, n: int) -> list[tuple[str, int]]:
        return self.current.bag_needs(n)

    def begin(self, now: float) -> list[Output]:
        done = f" (resumed: builds 1..{self.build} done)" if self.build else ""
        return [Say(f"campaign {self.campaign}: {self.builds} builds of {self.o.layers} layers{done}")] \
            + self._pass(self.current.begin(now), now)

    def status(self, now: float) -> dict[str, Any]:
        return {**self.current.status(now), "completed_builds": sum(
            1 for s in self.summaries.values() if s.get("outcome") == "done")}

    def on_scan(self, grid: GridMessage, now: float, key: Any = None) -> list[Output]:
        return self._pass(self.current.on_scan(grid, now, key), now)

    def on_map(self, grid: GridMessage, now: float, key: Any = None) -> list[Output]:
        return self._pass(self.current.on_map(grid, now, key), now)

    def on_image(self, digest: str, now: float, key: Any = None) -> list[Output]:
        return self._pass(self.current.on_image(digest, now, key), now)

    def on_recorded(self, recorded: Mapping[str, Sequence[Any]], now: float) -> list[Output]:
        return self._pass(self.current.on_recorded(recorded, now), now)

    def on_statuses(self, statuses: list[Status], now: float, key: Any = None) -> list[Output]:
        return self._pass(self.current.on_statuses(statuses, now, key), now)

    def on_bad_scan(self, reason: str, now: float) -> list[Output]:
        return self._pass(self.current.on_bad_scan(reason, now), now)

    def on_bad_input(self, what: str, reason: str, now: float) -> list[Output]:
        return self._pass(self.current.on_bad_input(what, reason, now), now)

    def on_node_state(self, node: str, state: str, now: float) -> list[Output]:
        return self._pass(self.current.on_node_state(node, state, now), now)

    def on_transition_result(self, node: str, transition: str, success: bool, now: float,
                             detail: str = "") -> list[Output]:
        return self._pass(self.current.on_transition_result(node, transition, success, now, detail), now)

    def tick(self, now: float, graph: GraphView | None = None) -> list[Output]:
        return self._pass(self.current.tick(now, graph or GraphView()), now)

    def pause(self, now: float) -> tuple[bool, str, list[Output]]:
        ok, text, out = self.current.pause(now)
        return ok, text, self._pass(out, now)

    def resume(self, now: float) -> tuple[bool, str, list[Output]]:
        ok, text, out = self.current.resume(now)
        return ok, text, self._pass(out, now)

    def abort(self, now: float, reason: str = "aborted by the operator") -> tuple[bool, str, list[Output]]:
        ok, text, out = self.current.abort(now, reason)
        return ok, text, self._pass(out, now)

    def interrupt(self, signal_name: str, now: float) -> list[Output]:
        return self._pass(self.current.interrupt(signal_name, now), now)


__all__ = ["BUILD_SUFFIX", "BuildMemory", "CampaignSupervisor", "build_job_id", "check_campaign", "for_build",
           "previous_build_state"]
