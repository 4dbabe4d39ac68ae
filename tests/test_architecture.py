"""The architecture, checked as ament's linters check a package: ruff, the import contracts, package.xml.

* ``ruff check`` with the repository's ``ruff.toml`` is clean.
* The import contracts of ``.importlinter`` are kept: the core (model, laws, analysis, loop, cell,
  report) never imports rclpy, ROS message packages or the ROS shell; the layers only import downwards;
  ``msg_tools`` never imports ``silc_ros``. A copy of the tree with ``import rclpy`` planted in the
  core breaks them (so the contract has teeth).
* ``package.xml`` declares every third-party module the package imports.
* The nodes of a simulated cell start without the heavy modules only the exchange backend or a picture needs.
"""
from __future__ import annotations

import ast
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent

#: Top-level module → package.xml key (rosdep style) of every third-party import.
DEPENDENCY_KEYS = {
    "numpy": "python3-numpy", "scipy": "python3-scipy", "matplotlib": "python3-matplotlib",
    "yaml": "python3-yaml", "mcap": "python3-mcap", "mcap_ros2": "python3-mcap-ros2-support",
    "hypothesis": "python3-hypothesis", "pytest": "python3-pytest", "rosbags": "python3-rosbags",
    "websockets": "python3-websockets", "foxglove": "python3-foxglove-sdk", "numba": "python3-numba",
    "google": "python3-protobuf", "skimage": "python3-skimage", "tifffile": "python3-tifffile",
    "gwyfile": "python3-gwyfile", "igor2": "python3-igor2", "PIL": "python3-pil",
}
LOCAL_TEST_MODULES = {"conftest", "doc_commands", "fault_helpers", "lifted_cost", "msg_tools_helpers",
                      "picture_helpers", "cell_processes", "cell_probe", "cell_bags", "memory_cell", "timing"}


def _run(cmd: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=300)


@pytest.mark.process
def test_ruff_is_clean():
    out = _run([sys.executable, "-m", "ruff", "check", "--no-cache", "."], REPO)
    assert out.returncode == 0, out.stdout + out.stderr


def _lint_imports(cwd: Path) -> subprocess.CompletedProcess:
    return _run([str(BIN / "lint-imports"), "--no-cache"], cwd)


@pytest.mark.process
def test_import_contracts_are_kept():
    out = _lint_imports(REPO)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "3 kept, 0 broken" in out.stdout


@pytest.mark.process
def test_import_contract_breaks_when_the_core_imports_rclpy(tmp_path):
    for name in ("silc_ros", "msg_tools"):
        shutil.copytree(REPO / name, tmp_path / name, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(REPO / ".importlinter", tmp_path / ".importlinter")
    kernels = tmp_path / "silc_ros" / "model" / "kernels.py"
    kernels.write_text(kernels.read_text() + "\nimport rclpy  # planted by the test\n")
    out = _lint_imports(tmp_path)
    assert out.returncode != 0
    assert "the core never imports rclpy" in out.stdout and "BROKEN" in out.stdout
    assert "silc_ros.model.kernels -> rclpy" in out.stdout


def _imported_top_level(folders: tuple[str, ...]) -> set[str]:
    found = set()
    for folder in folders:
        for path in (REPO / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.Import):
                    found.update(alias.name.split(".")[0] for alias in node.names)
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    found.add(node.module.split(".")[0])
    return found - set(sys.stdlib_module_names) - {"silc_ros", "msg_tools"} - LOCAL_TEST_MODULES


@pytest.mark.parametrize("folders,tags", [(("silc_ros", "msg_tools"), ("exec_depend", "depend")),
                                          (("tests",), ("exec_depend", "depend", "test_depend"))])
def test_package_xml_declares_every_import(folders, tags):
    root = ET.parse(REPO / "package.xml").getroot()
    declared = {element.text.strip() for tag in tags for element in root.iter(tag)}
    missing = {module: DEPENDENCY_KEYS.get(module, module) for module in _imported_top_level(folders)
               if DEPENDENCY_KEYS.get(module, module) not in declared}
    assert not missing, f"package.xml lacks {sorted(missing.values())} (imported as {sorted(missing)})"


#: What the nodes of a simulated cell must start without (the exchange backend's scan pipeline, the pictures;
#: the supervisor computes no transform and no compiled kernel): each of these costs a node start tenths of a
#: second of CPU, and a cell starts its nodes again on every restart.
HEAVY_FOR_A_NODE = ("matplotlib", "skimage", "scipy.ndimage", "scipy.optimize", "msg_tools.afm")
NOT_IN_THE_SUPERVISOR = HEAVY_FOR_A_NODE + ("scipy", "numba")


@pytest.mark.process
@pytest.mark.parametrize("module,heavy", [("silc_ros.ros.printer_node", HEAVY_FOR_A_NODE),
                                          ("silc_ros.ros.controller_node", HEAVY_FOR_A_NODE),
                                          ("silc_ros.ros.supervisor_node", NOT_IN_THE_SUPERVISOR)])
def test_a_node_imports_only_what_a_simulated_cell_needs(module, heavy):
    probe = (f"import sys, {module}; heavy = {heavy!r}; "
             "print(' '.join(m for m in heavy if m in sys.modules))")
    loaded = _run([sys.executable, "-c", probe], cwd=REPO)
    assert loaded.returncode == 0, loaded.stderr
    assert loaded.stdout.split() == [], f"{module} imports {loaded.stdout.strip()} at start"


@pytest.mark.process
def test_checking_a_jobs_options_designs_its_law_without_numba(tmp_path):
    """``silc-cell`` designs the job's law to check its options (``validate_job``) but runs no update: the
    compiled loops (numba, about a second of CPU per process) are loaded by the controller that runs them."""
    probe = ("import sys; from silc_ros.cli.cell import apply_run_defaults, build_parser, validate_job; "
             f"args = build_parser().parse_args(['--test', '4', '--grid', '24x24', '--bag', {str(tmp_path / 'b')!r}]); "
             "apply_run_defaults(args); validate_job(args, None, False); print('numba' in sys.modules)")
    loaded = _run([sys.executable, "-c", probe], cwd=REPO)
    assert loaded.returncode == 0, loaded.stderr
    assert loaded.stdout.strip() == "False", "checking a job's options loaded numba"
