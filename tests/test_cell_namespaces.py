"""Two namespaced cells on one ROS domain run concurrently without interfering.

Their data topics are under their namespaces; diagnostics go to the one absolute ``/diagnostics`` topic
(as ROS diagnostic aggregators expect) with the cell's namespace as ``hardware_id``, so each supervisor
and each bag reader keeps its own cell's statuses.
"""
from __future__ import annotations

import subprocess

import numpy as np

from cell_bags import read_with_rosbags
from cell_processes import REPO, cell_cmd
from silc_ros.laws.presets import preset
from silc_ros.loop.simulator import simulate
from silc_ros.model.plant import PrinterConfig
from silc_ros.ros.bag_record import read_cell_bag

LAYERS = 8
CELLS = {"cell1": ("2", 1), "cell2": ("4", 2)}


def test_two_namespaced_cells_side_by_side(ros_env, tmp_path):
    procs = {}
    try:
        for ns, (test, seed) in CELLS.items():
            cmd = cell_cmd("--test", test, "--seed", str(seed), "--layers", str(LAYERS), "--grid", "24x24",
                           "--namespace", ns, "--bag", str(tmp_path / ns), "--no-report")
            procs[ns] = subprocess.Popen(cmd, cwd=REPO, env=ros_env, stdout=subprocess.PIPE,
                                         stderr=subprocess.PIPE, text=True, start_new_session=True)
        outputs = {ns: p.communicate(timeout=150) for ns, p in procs.items()}
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    for ns, p in procs.items():
        assert p.returncode == 0, f"{ns}: {outputs[ns]}"
    assert ros_env["ROS_DOMAIN_ID"]
    for ns, (test, seed) in CELLS.items():
        record = read_cell_bag(tmp_path / ns, namespace=ns)
        assert record.namespace == f"/{ns}"
        from msg_tools.bag_reader import open_bag_summary
        topics = {t.name for t in open_bag_summary(tmp_path / ns).topics}
        assert "/diagnostics" in topics and all(t.startswith(f"/{ns}/") for t in topics - {"/diagnostics"}), topics
        hardware = {s.hardware_id for t, _, m in read_with_rosbags(tmp_path / ns) if t == "/diagnostics"
                    for s in m.status}
        assert f"/{ns}" in hardware and hardware <= {"/cell1", "/cell2"}, hardware
        assert sorted(record.scans) == list(range(LAYERS + 1)) and record.duplicates == 0
        sim = simulate(preset(test), PrinterConfig(rows=24, cols=24, seed=seed), LAYERS)
        for field in ("layer_error", "total_error", "roughness_nm", "model_uncertainty"):
            np.testing.assert_allclose([getattr(m, field) for m in record.metrics()], sim.series(field),
                                       rtol=1e-5, err_msg=f"{ns} {field}")
