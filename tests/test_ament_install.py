"""After installing into a prefix as colcon does (setup.py install), ament_index_python resolves
silc_ros, its share files and its scripts."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from cell_processes import REPO

pytestmark = pytest.mark.process

DEPENDENCIES = {"rclpy", "std_msgs", "sensor_msgs", "diagnostic_msgs", "python3-numpy", "python3-scipy"}
SCRIPTS = ("printer_node", "controller_node", "supervisor_node", "silc-cell")


def test_pip_install_prefix_resolves_with_ament_index(tmp_path):
    source = tmp_path / "src"
    # a clean copy of the package sources, so the build leaves nothing in the work tree
    shutil.copytree(REPO, source, ignore=shutil.ignore_patterns(".venv", ".git", "bags", "out", "tests",
                                                                "*.egg-info", "build", "__pycache__",
                                                                ".hypothesis", ".pytest_cache"))
    prefix = tmp_path / "install"
    # what colcon's ament_python build does; offline, no wheel or build isolation needed
    result = subprocess.run([sys.executable, "setup.py", "--quiet", "egg_info", "--egg-base", str(tmp_path),
                             "build", "--build-base", str(tmp_path / "build"), "install", "--prefix", str(prefix),
                             "--record", str(tmp_path / "record.txt"), "--single-version-externally-managed"],
                            cwd=source, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    share = prefix / "share" / "silc_ros"
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / "silc_ros").is_file()
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix))
    probe = ("from ament_index_python.packages import get_package_share_directory\n"
             "from ament_index_python.resources import get_resource\n"
             "print(get_package_share_directory('silc_ros'))\n"
             "content, path = get_resource('packages', 'silc_ros')\n"
             "print(path)\n")
    out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    share_dir, resource_prefix = out.stdout.split()
    assert Path(share_dir) == share and Path(resource_prefix) == prefix
    package = ET.parse(share / "package.xml").getroot()
    assert package.findtext("name") == "silc_ros"
    assert package.find("export/build_type").text == "ament_python"
    depends = {e.text for tag in ("depend", "exec_depend", "build_depend") for e in package.findall(tag)}
    assert DEPENDENCIES <= depends, DEPENDENCIES - depends
    # console scripts where `ros2 run silc_ros <exe>` looks (setup.cfg install_scripts = lib/silc_ros)
    for script in SCRIPTS:
        exe = prefix / "lib" / "silc_ros" / script
        assert exe.is_file() and os.access(exe, os.X_OK), f"{script} not in {exe.parent}"
    # and the installed node runs from the prefix alone
    site = next(prefix.glob("lib/python3*/site-packages"))
    out = subprocess.run([sys.executable, str(prefix / "lib" / "silc_ros" / "printer_node"), "--help"],
                         env=dict(env, PYTHONPATH=str(site)), capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert out.returncode == 0 and "noise_variance" in out.stdout, out.stderr
    # the example parameter files, installed where `ros2 run ... --params-file` users look for them; every
    # name in them is a parameter of that node with a valid value (tests/test_ros_lifecycle.py runs one)
    import importlib

    import yaml

    from silc_ros.ros.params import coerce
    for node in ("printer_node", "controller_node", "supervisor_node"):
        yaml_file = share / "config" / f"{node}.yaml"
        params = yaml.safe_load(yaml_file.read_text())[node]["ros__parameters"]
        specs = {spec.name: spec for spec in importlib.import_module(f"silc_ros.ros.{node}").SPECS}
        assert params and set(params) <= set(specs), set(params) - set(specs)
        for name, value in params.items():
            coerce(specs[name], value)
