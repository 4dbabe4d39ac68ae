"""Regenerate the reference bags of ``bags/`` with ``silc-cell`` and check them against ``simulate``.

    python bags/regenerate.py            # writes bags/test2_seed0 and bags/test4_seed0

Each bag is one 25-layer job on the default 100x100 grid, seed 0, recorded with
zstd chunk compression (about 1.6 MB each): every scan (layers 0..25), map
(layers 1..25), image, job command, diagnostic and the job's reference
(``job_reference``), and the job metadata in ``metadata.yaml``'s ``custom_data``.
The job directory's ``cell/`` (node state, summary, job file) is removed: a bag
knows its job by itself. Job ids are fixed (``ref-test2-seed0``,
``ref-test4-seed0``) so the bags differ between regenerations only in
timestamps and the measured ``update_ms``. ``tests/test_replay_bags.py`` reads
them with rosbags and replays them (``silc-cell replay``). The bags of the
previous version (no job metadata, no ``job_reference``) are kept as fixtures in
``tests/data/old_bags/``.
"""
from __future__ import annotations

import os
import random
import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
JOBS = {"test2_seed0": ("2", "ref-test2-seed0"), "test4_seed0": ("4", "ref-test4-seed0")}
LAYERS, SEED, GRID = 25, 0, "100x100"


def main() -> int:
    sys.path.insert(0, str(REPO))
    import numpy as np

    from silc_ros.laws.presets import preset
    from silc_ros.loop.simulator import simulate
    from silc_ros.model.plant import PrinterConfig
    from silc_ros.ros.bag_record import read_cell_bag

    env = dict(os.environ)
    env.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randrange(100, 200)))
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH", "")) if p)
    for name, (test, job_id) in JOBS.items():
        bag = HERE / name
        cmd = [sys.executable, "-m", "silc_ros.cli.cell", "--test", test, "--layers", str(LAYERS), "--seed", str(SEED),
               "--grid", GRID, "--bag", str(bag), "--force", "--no-report", "--job-id", job_id]
        for attempt in range(1, 4):
            print("+", " ".join(cmd), flush=True)
            subprocess.run(cmd, cwd=REPO, env=env, check=True)
            shutil.rmtree(bag / "cell")
            copies = copies_per_layer(bag)
            if copies == {1}:
                break
            # a loaded machine made the supervisor ask for a layer again: a correct bag, not a reference one
            print(f"{name}: a layer was published {max(copies)} times (attempt {attempt}); recording again",
                  flush=True)
        else:
            raise SystemExit(f"{name}: no bag with every layer once in 3 attempts (is the machine overloaded?)")
        record = read_cell_bag(bag)
        rows, cols = (int(v) for v in GRID.split("x"))
        sim = simulate(preset(f"test{test}"), PrinterConfig(rows=rows, cols=cols, seed=SEED), LAYERS)
        for field in ("layer_error", "total_error", "roughness_nm", "model_uncertainty"):
            np.testing.assert_allclose([getattr(m, field) for m in record.metrics()], sim.series(field), rtol=1e-5)
        size = sum(f.stat().st_size for f in bag.iterdir())
        print(f"{bag.relative_to(REPO)}: {len(record.scans)} scans, {len(record.maps)} maps, "
              f"{size / 1e6:.2f} MB, metrics equal simulate", flush=True)
    return 0


def copies_per_layer(bag: Path) -> set[int]:
    """How many copies of each scan and map the bag holds (``{1}`` for a reference bag)."""
    from collections import Counter

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    counts: Counter = Counter()
    for path in sorted(bag.glob("*.mcap")):
        with path.open("rb") as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            for _schema, channel, _message, msg in reader.iter_decoded_messages(
                    topics=["/topography_scan", "/pulse_width_map"]):
                counts[channel.topic, msg.layout.dim[0].label.split("layer=")[1].split(";")[0]] += 1
    return set(counts.values())


if __name__ == "__main__":
    sys.exit(main())
