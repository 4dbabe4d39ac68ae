"""Bag replay tests for your own pytest suite: replay a recorded job into a fresh node, assert it agrees.

    from silc_ros.testing import assert_bag_replays

    def test_my_controller_still_computes_the_recorded_maps():
        assert_bag_replays("bags/my_job", node="controller")            # bit for bit

    def test_the_printer_model_did_not_change():
        assert_bag_replays("bags/my_job", node="printer", tol=1e-3)     # nm

It is the comparison of ``silc-cell replay`` (:func:`silc_ros.ros.replay.replay_bag`): the node
is started as a process with the bag's recorded configuration in a namespace of its own, fed
the recorded inputs in lock step, and every output layer is compared with the recorded one.
The test process and the node use ``ROS_DOMAIN_ID`` of the environment (give each test graph a
domain of its own when tests run in parallel) and the loopback DDS profile.
"""
from __future__ import annotations

import os
from typing import Mapping, Sequence

from .cell.replay import ReplayComparison


def assert_bag_replays(bag: str | os.PathLike[str], node: str = "controller", *, tol: float = 0.0,
                       namespace: str | None = None, law: Sequence[str] = (), timeout_s: float = 30.0,
                       env: Mapping[str, str] | None = None) -> ReplayComparison:
    """Replay ``node`` of the job in ``bag``; ``AssertionError`` with the per-layer table unless all agree.

    Parameters
    ----------
    bag : path
        A bag or a ``silc-cell`` job directory.
    node : str
        ``"controller"`` (maps compared, µs) or ``"printer"`` (scans compared, nm).
    tol : float
        Largest absolute difference that agrees, in the outputs' unit (0: bit for bit).
    namespace : str, optional
        The cell's namespace in the bag (default: the only one).
    law : sequence of str
        ``NAME:=VALUE`` controller parameters replacing the recorded law (bags that do not record it).
    timeout_s : float
        Wait for each answer of the node (s).
    env : mapping, optional
        Environment of the node process (default ``os.environ``).

    Returns
    -------
    ReplayComparison
        The comparison (``.layers``, ``.first_diverging``, ``.table()``), when every layer agrees.
    """
    from .ros.replay import ReplayError, replay_bag
    try:
        comparison = replay_bag(bag, node, tol=tol, namespace=namespace, law=law, timeout_s=timeout_s, env=env)
    except ReplayError as exc:
        raise AssertionError(f"the replay of {bag} could not start: {exc}") from None
    if not comparison.ok:
        raise AssertionError(f"replay of {node} from {bag}:\n{comparison.table()}")
    return comparison


__all__ = ["ReplayComparison", "assert_bag_replays"]
